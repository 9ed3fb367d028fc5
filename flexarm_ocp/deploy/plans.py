"""A plan as C: its torque and angle tables and the plan's own interpolation (§V31 of
docs/validation.md).

``PlanResult.sample`` interpolates a collocation plan by the Lagrange polynomial of each
interval through its start and collocation points (interval k = min(⌊t/h⌋, N − 1),
s = (t − k h)/h, t clipped to [0, T]), and a profile move (``PlanResult.from_profile``, or a
plan read from a CSV file: :class:`PlanTable`) linearly between its samples (numpy.interp).  The
exported ``<name>_plan_sample(t, angles, tau)`` does the same arithmetic on the same tables.
"""
from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Callable

import numpy as np

from ..core.errors import FlexarmError
from ..planning.result import PlanResult
from .cdata import c_array


class PlanTable:
    """A plan given by samples (t, x, τ), e.g. read from a plan CSV: linear between samples.

    It has the attributes :func:`flexarm_ocp.plan_tracker` and :func:`export_c` read from a
    plan (``success``, ``model``, ``duration``, ``t_knots``, ``tau_knots``, ``request.goal``,
    :meth:`sample`).

    Parameters
    ----------
    model : FlexibleArmModel
        The model whose states the samples hold.
    t : array_like (K,)
        Increasing times from 0 (s).
    x : array_like (K, nx)
        States.
    tau : array_like (K, n_joints)
        Torques (N m).
    """

    def __init__(self, model, t, x, tau):
        self.model = model
        self.t = np.asarray(t, dtype=float).ravel()
        self.x = np.asarray(x, dtype=float).reshape(self.t.size, model.nx)
        self.tau = np.asarray(tau, dtype=float).reshape(self.t.size, model.n_joints)
        if self.t.size < 2 or abs(self.t[0]) > 1e-12 or np.any(np.diff(self.t) <= 0):
            raise FlexarmError("a plan table needs at least 2 samples at increasing times "
                               "starting at t = 0")
        self.success = True
        self.duration = float(self.t[-1])
        self.t_knots, self.tau_knots = self.t, self.tau
        self.request = SimpleNamespace(goal=self.x[-1, model.joint_indices].copy())

    def sample(self, times):
        """States and torques at ``times`` (clipped to [0, T]), linear between samples.

        Parameters
        ----------
        times : array_like
            Times (s).

        Returns
        -------
        x : ndarray (len(times), nx)
        tau : ndarray (len(times), n_joints)
        """
        ts = np.clip(np.atleast_1d(np.asarray(times, float)), 0.0, self.duration)
        x = np.column_stack([np.interp(ts, self.t, c) for c in self.x.T])
        tau = np.column_stack([np.interp(ts, self.t, c) for c in self.tau.T])
        return x, tau


@dataclass
class CPlan:
    """A plan as C text plus its Python sampling.

    Attributes
    ----------
    description : str
        The interpolation, for the header.
    data : str
        C tables and the definition of ``PFX_plan_sample``.
    torque : callable
        ``torque(t)``: the plan's own torque at t (Python), for the check.
    x0 : ndarray
        The plan's start state.
    duration : float
        T (s).
    """

    description: str
    data: str
    torque: Callable
    x0: np.ndarray
    duration: float


_LAGRANGE = """\
void PFX_plan_sample(double t, double *angles, double *tau)
{
  int i, j, r, k = 0, hi = PFX_INTERVALS - 1;
  double s, L[PFX_NODES];
  if (t < 0.0) t = 0.0;
  if (t > PFX_DURATION) t = PFX_DURATION;
  while (k < hi) {   /* the last boundary <= t (the mesh may be refined, not uniform) */
    int mid = (k + hi + 1) / 2;
    if (PFX_TB[mid] <= t) k = mid; else hi = mid - 1;
  }
  s = (t - PFX_TB[k]) / (PFX_TB[k + 1] - PFX_TB[k]);
  for (j = 0; j < PFX_NODES; ++j) {   /* Lagrange basis on the interval's points */
    double p = 1.0;
    for (r = 0; r < PFX_NODES; ++r)
      if (r != j) p *= (s - PFX_C[r]) / (PFX_C[j] - PFX_C[r]);
    L[j] = p;
  }
  for (i = 0; i < 2 * PFX_NU; ++i) {
    double v = 0.0;
    for (j = 0; j < PFX_NODES; ++j) v += L[j] * PFX_VALUES[(k * PFX_NODES + j) * 2 * PFX_NU + i];
    if (i < PFX_NU) angles[i] = v; else tau[i - PFX_NU] = v;
  }
}
"""

_LINEAR = """\
void PFX_plan_sample(double t, double *angles, double *tau)
{
  int i;
  if (t < 0.0) t = 0.0;
  if (t > PFX_DURATION) t = PFX_DURATION;
  for (i = 0; i < 2 * PFX_NU; ++i) {
    double v = PFX_interp(t, PFX_T, PFX_VALUES + i, PFX_NSAMPLES, 2 * PFX_NU);
    if (i < PFX_NU) angles[i] = v; else tau[i - PFX_NU] = v;
  }
}
"""


def plan_export(plan, interp_c):
    """The C tables and sampling function of a plan.

    Parameters
    ----------
    plan : PlanResult or PlanTable
        A converged plan.
    interp_c : str
        C text of ``PFX_count_le`` and ``PFX_interp`` (numpy.interp), for a linear table.

    Returns
    -------
    CPlan
    """
    if not getattr(plan, "success", False):
        raise FlexarmError("export_c needs a converged plan "
                           f"({getattr(plan, 'message', 'this plan did not succeed')})")
    model, nu = plan.model, plan.model.n_joints
    x0 = plan.sample([0.0])[0][0]
    table = plan.interpolation_table() if isinstance(plan, PlanResult) else None
    if table is None:   # samples: numpy.interp between them
        vals = np.hstack([plan.x[:, model.joint_indices], plan.tau])
        data = (f"#define PFX_NSAMPLES {plan.t.size}\n#define PFX_DURATION {plan.duration!r}\n"
                + c_array("PFX_T", plan.t) + c_array("PFX_VALUES", vals) + interp_c + _LINEAR)
        how = f"linear between the {plan.t.size} samples (numpy.interp)"
    else:
        # the collocation polynomials, read where PlanResult.sample reads them
        sol, c, to_user = table, table["c"], table["to_user"]
        N, nq = sol["X"].shape[0] - 1, table["nq"]
        rows = to_user[model.joint_indices]
        vals = np.empty((N, c.size, 2 * nu))
        for k in range(N):
            pts = np.vstack([sol["X"][k], sol["Xc"][k]])
            vals[k, :, :nu] = pts[:, :nq] @ rows.T
            vals[k, :, nu:] = pts[:, 2 * nq:]
        data = (f"#define PFX_INTERVALS {N}\n#define PFX_NODES {c.size}\n"
                f"#define PFX_DURATION {plan.duration!r}\n"
                + c_array("PFX_TB", np.asarray(plan.t_knots, float)) + c_array("PFX_C", c)
                + c_array("PFX_VALUES", vals) + _LAGRANGE)
        how = (f"the collocation polynomial of degree {c.size - 1} of each of the {N} "
               "intervals (Lagrange basis through its start and collocation points)")
    return CPlan(description=f"plan of {plan.duration:.6g} s: angles and torques {how}; "
                 "t clipped to [0, PFX_DURATION]", data=data,
                 torque=lambda t: plan.sample([t])[1][0], x0=np.asarray(x0, float),
                 duration=float(plan.duration))
