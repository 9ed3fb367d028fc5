"""Linear MPC as C (docs/architecture.md §A8, docs/validation.md §V36).

The exported step is :meth:`~flexarm_ocp.control.mpc.MPCController.__call__` of a
``kind='linear'`` controller: state error, projection onto the prediction model,
ζ0 = [Π (x − x*); δτ_{k−1}], the bounds of the condensed QP in least-distance form as affine
maps of ζ0, one solve, the first move Δ_0, saturation and the held-torque update; a solve
that fails (iteration cap, dependent working set) applies the clipped torque-rate-weighted
LQR law and is counted.

The QP is solved by the dual active-set method of :mod:`flexarm_ocp.deploy.mpc_solver_c`,
written into ``PFX.c``: C99, static memory sized at generation time (no ``malloc``), hot-started
from the last sample's working set, at most ``PFX_MAX_ITER`` working-set changes per sample.
Its Python twin is the same controller solved by DAQP (the same method family; the QP is
strictly convex, so both give its unique solution to rounding) without a time budget, so a
loaded machine cannot change the Python loop; the check also runs the loop of the controller
solved by qpOASES.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..control.mpc import MPCController
from ..core.errors import FlexarmError
from .cdata import c_array, c_int_array
from .least_distance import least_distance_data
from .mpc_solver_c import MAX_ITER, PRIMAL_TOL, SOLVER_SOURCE
from .spec import CController, start

__all__ = ["mpc_controller", "SOLVER"]

#: the generated QP solver
SOLVER = "dual active set (generated C)"
#: timing-program calls of the MPC step (each is a QP solve: far fewer than for a gain law)
BENCH = {"calls": 2000, "restarts": 1, "samples": 2000}


_AFFINE = """\
/* out[i] = off[i] + sum_j map[j][i] z[j], i < n (map stored by columns: PFX_NA rows of n,
   so the inner loop is independent updates) */
static void PFX_affine(const double *restrict map, const double *restrict off, int n,
                       const double *restrict z, double *restrict out)
{
  int i, j;
  for (i = 0; i < n; ++i) out[i] = off[i];
  for (j = 0; j < PFX_NA; ++j) {
    const double *restrict col = map + j * n;
    double zj = z[j];
    for (i = 0; i < n; ++i) out[i] += col[i] * zj;
  }
}
"""

_STEP = """\
  int i, j, ok;
  double e[PFX_NX], z[PFX_NA], d[PFX_NU];
  (void)t;
  for (i = 0; i < PFX_NX; ++i) e[i] = x[i] - PFX_X_EQ[i];
  for (i = 0; i < PFX_NP; ++i) {
    double v = 0.0;
    for (j = 0; j < PFX_NX; ++j) v += PFX_PI[i * PFX_NX + j] * e[j];
    z[i] = v;
  }
  for (i = 0; i < PFX_NU; ++i) z[PFX_NP + i] = s->prev[i];
  PFX_affine(PFX_LO_MAP, PFX_LO_OFF, PFX_NR, z, PFX_lo);
  PFX_affine(PFX_HI_MAP, PFX_HI_OFF, PFX_NR, z, PFX_hi);
  ok = PFX_das(PFX_lo, PFX_hi, PFX_u) >= 0;
  for (i = 0; ok && i < PFX_NV; ++i) ok = isfinite(PFX_u[i]);
  if (ok) {
    PFX_affine(PFX_D_MAP, PFX_D_OFF, PFX_NU, z, d);
    for (i = 0; i < PFX_NU; ++i)
      for (j = 0; j < PFX_NV; ++j) d[i] += PFX_D_U[i * PFX_NV + j] * PFX_u[j];
  } else {
    s->failures++;
    PFX_clear();
    for (i = 0; i < PFX_NU; ++i) {
      double kt = 0.0, kx = 0.0;
      for (j = 0; j < PFX_NU; ++j) kt += PFX_KTAU[i * PFX_NU + j] * s->prev[j];
      for (j = 0; j < PFX_NP; ++j) kx += PFX_K[i * PFX_NP + j] * z[j];
      d[i] = ((s->prev[i] - kt) - kx) - s->prev[i];
    }
  }
  for (i = 0; i < PFX_NU; ++i) tau[i] = PFX_clip(PFX_TAU_EQ[i] + s->prev[i] + d[i], PFX_LIMIT[i]);
  for (i = 0; i < PFX_NU; ++i) s->prev[i] = tau[i] - PFX_TAU_EQ[i];
  s->k++;
"""

_INIT = """\
  int i;
  for (i = 0; i < PFX_NU; ++i) s->prev[i] = 0.0;
  s->failures = 0;
  PFX_seed();  /* the cold start's working set, factored (independent of the state) */
"""


def mpc_controller(ctrl, model, offset):
    """Exporter of a linear MPC regulator (:func:`flexarm_ocp.mpc`, ``kind='linear'``).

    Parameters
    ----------
    ctrl : MPCController
        The controller (full-state feedback, regulation to its goal).
    model : FlexibleArmModel
        The model whose state it reads (the one it was built on).
    offset : float
        Joint-angle offset (rad) of the test's initial state from x*.

    Returns
    -------
    CController

    Raises
    ------
    FlexarmError
        For ``kind='nmpc'``, a plan-tracking or estimator-fed MPC, or another model.
    """
    if ctrl.kind != "linear":
        raise FlexarmError("export_c cannot export kind='nmpc': the real-time iteration "
                           "relinearizes the nonlinear prediction, its Hessian and its "
                           "constraint matrix at every sample (CasADi calls at run time), so "
                           "there is no fixed QP to generate; export the linear MPC "
                           "(fa.mpc(..., kind='linear'), the default), whose condensed QP "
                           "is fixed")
    qp = ctrl.linear_qp()
    if qp["reference"] or qp["estimator"]:
        raise FlexarmError("export_c exports linear MPC regulation with full-state feedback: "
                           "build the controller without reference= and estimator=")
    if np.asarray(qp["x_eq"]).size != model.nx:
        raise FlexarmError(f"the MPC reads {np.asarray(qp['x_eq']).size} states but the model "
                           f"has {model.nx}: pass the model it was built on")
    nv, npred, nu = qp["H"].shape[0], qp["projection"].shape[0], ctrl.tau_eq.size
    ld = least_distance_data(qp)
    nr = ld["M"].shape[0]
    data = (f"#define PFX_NP {npred}  /* states of the prediction model */\n"
            f"#define PFX_NA {npred + nu}  /* augmented state [dx; dtau_prev] */\n"
            f"#define PFX_NV {nv}  /* QP variables: N increments, N x soft slacks */\n"
            f"#define PFX_NR {nr}  /* QP rows with a finite bound (bounds and constraints) */\n"
            f"#define PFX_NI {ld['ni']}  /* dense columns of the rows (then one entry each) */\n"
            f"#define PFX_MAX_ITER {MAX_ITER}  /* working-set changes per sample */\n"
            f"#define PFX_PRIMAL_TOL {PRIMAL_TOL!r}\n"
            f"#define PFX_NSEED {ld['seed'].size}  /* rows of the cold start */\n"
            + c_int_array("PFX_SEED", ld["seed"]) + c_int_array("PFX_MD", ld["dense_rows"])
            + c_int_array("PFX_TC", ld["tail_col"]) + c_int_array("PFX_SIMPLE", ld["simple"]))
    data += "".join(c_array(n, v) for n, v in [
        ("PFX_X_EQ", qp["x_eq"]), ("PFX_TAU_EQ", qp["tau_eq"]), ("PFX_LIMIT", qp["limits"]),
        ("PFX_PI", qp["projection"]), ("PFX_M", ld["dense"]), ("PFX_TV", ld["tail_val"]),
        ("PFX_LO_MAP", ld["lo_map"].T), ("PFX_LO_OFF", ld["lo_off"]),
        ("PFX_HI_MAP", ld["hi_map"].T), ("PFX_HI_OFF", ld["hi_off"]),
        ("PFX_D_MAP", ld["d_map"].T), ("PFX_D_OFF", ld["d_off"]),
        ("PFX_D_U", ld["d_u"]), ("PFX_K", qp["gain"]), ("PFX_KTAU", qp["torque_gain"])])
    data += ("/* the solver's vectors (static: PFX_step is not reentrant) */\n"
             "static double PFX_lo[PFX_NR], PFX_hi[PFX_NR], PFX_u[PFX_NV];\n\n")
    data = data + _AFFINE + SOLVER_SOURCE
    fields = ("  double prev[PFX_NU];  /* dtau of the previous sample (N m) */\n"
              "  long failures;  /* samples where the QP failed (LQR law applied) */\n")
    law = (f"linear MPC, horizon {ctrl.horizon}, condensed QP ({nv} variables, {nr} bounded "
           "rows) solved by a dual active-set method in least-distance form (generated, "
           f"hot-started, at most {MAX_ITER} working-set changes per sample); tau_k = "
           "sat(tau* + dtau_{k-1} + Delta_0), Delta_0 the first optimal torque increment for "
           "zeta0 = [Pi (x - x*); dtau_{k-1}]; the clipped incremental LQR law when the QP "
           "fails. The working set and the solver's arrays are static in PFX.c: PFX_step is "
           "not reentrant")
    twin = dataclasses.replace(ctrl.problem, solver="daqp", warm_start=True,
                               deadline=float("inf"))
    other = dataclasses.replace(twin, solver="qpoases")
    return CController(
        kind="mpc", description=law, input_name="x", n_in=model.nx,
        input_doc="the measured state x (PFX_NX values, order below)", data=data,
        fields=fields, init=_INIT, step=_STEP,
        python=lambda: MPCController(twin), measurement=None,
        x0=start(qp["x_eq"], model.joint_indices, offset), period=float(ctrl.control_period),
        nx=model.nx,
        bench=dict(BENCH), reference=lambda: MPCController(other))
