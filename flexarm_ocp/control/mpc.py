"""Model predictive control of the flexible arm: :func:`mpc` and :class:`MPCController`.

Linear MPC (docs/formulation.md §F12) predicts with the modally reduced model (default 2
clamped modes per link) linearized about the goal and discretised exactly (zero-order hold)
at the control period, augmented with the held torque as in the torque-rate-weighted sampled
:func:`~flexarm_ocp.control.design.lqr`; its cost is that regulator's (Bryson weights from the
same tolerances, :mod:`flexarm_ocp.control.weights`) with the LQR Riccati solution as terminal
cost, so without active constraints the first move is the LQR move for any horizon.  Torque
and torque-rate limits are hard; joint-angle limits and a tip-deflection bound are soft, with
exact L1 penalties on slack variables, so the QP is feasible from every state.  The QP is
condensed once (:mod:`flexarm_ocp.control.mpc_qp`); each sample only changes its gradient and
constraint bounds, and the solver is warm-started from the last solution.  ``kind='nmpc'``
gives the real-time-iteration variant of :mod:`flexarm_ocp.control.mpc_nmpc`.

Solver choice (measured on lab-rig, N = 50, T = 2 ms, torque limit and deflection bound active,
in the closed loop on the reduced model; docs/formulation.md §F12): qpOASES (dense active set,
warm-started) is the default, 0.7 ms per QP for linear MPC and 2.2 ms per RTI step; DAQP 1.3 /
2.6 ms; OSQP (ADMM) 12.5 ms with failed samples at the 1e-9 tolerances the badly scaled condensed
Hessian needs; PROXQP 40 / 32 ms.  HPIPM needs the sparse multiple-shooting layout, which for
6 states and 1 input is larger than the condensed QP; FATROP is an NLP solver, not one
Gauss–Newton step.  Per-step figures on the full plant: docs/validation.md §V32.
"""
from __future__ import annotations

import copy
import time
import warnings

import casadi as ca
import numpy as np
import scipy.linalg

from ..core.errors import FlexarmWarning, ModelInputError
from ..core.validation import vector
from ..model.lagrangian import FlexibleArmModel
from .controllers import incremental_torque
from .design import lqr
from .linearization import operating_point
from .mpc_nmpc import RTIEngine
from .mpc_qp import QP_SOLVERS, CondensedQP, QPSolver, zoh
from .mpc_support import Observer, plan_reference, projection, spillover_radius
from .weights import link_tip_rows

__all__ = ["mpc", "MPCController"]

KINDS = ("linear", "nmpc")


class MPCController:
    """Digital MPC controller: ``controller(t, x) -> τ``, one QP per call (a sample).

    Use it sampled at its own period, ``simulate(model, T, controller=c,
    control_period=c.control_period)`` (which calls :meth:`reset` first).  Build it with
    :func:`mpc`.

    Parameters
    ----------
    problem : dict
        The prepared problem (built by :func:`mpc`).

    Attributes
    ----------
    control_period : float
        T (s).
    horizon : int
        N.
    design : LQRResult
        The regulator on the prediction model whose cost and terminal weight MPC uses.
    prediction_model : FlexibleArmModel
        The model it predicts with.
    spillover_radius : float
        Spectral radius of the unconstrained law on the controlled model's sampled
        linearization (<= 1: no spillover instability).
    step_times : list of float
        Wall time of each call (s) since the last reset (projection, QP, bookkeeping).
    failures : int
        Samples where the QP solver failed (the LQR law, clipped, was applied instead).
    log_t, log_u, log_slack : list
        Sample times, applied torques and the largest normalised slack of each sample.
    """

    def __init__(self, problem):
        self._p = problem
        self.control_period = problem["T"]
        self.horizon = problem["N"]
        self.design = problem["design"]
        self.kind = problem["kind"]
        self.prediction_model = problem["prediction_model"]
        self.spillover_radius = problem["spillover_radius"]
        self.limits = problem["limits"]
        self.x_eq, self.tau_eq = problem["x_eq"], problem["tau_eq"]
        self.reset()

    def reset(self):
        """Forget the held torque, the warm start, the observer state and the logs."""
        self._prev = np.zeros(self.tau_eq.size)
        self._p["engine"].reset()
        if self._p["observer"] is not None:
            self._p["observer"].reset()
        self.step_times, self.log_t, self.log_u, self.log_slack = [], [], [], []
        self.failures = 0

    @property
    def solve_times(self):
        """list of float: wall time of each QP solve (s) since the last reset."""
        return self._p["engine"].solve_times

    def __call__(self, t, x):
        """Torque of the sample at time t for the state x (or its measurements, with an
        estimator); the torque is remembered for the rate limit and the next warm start."""
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float).ravel()
        obs = self._p["observer"]
        xs = x if obs is None else obs.estimate(x)
        dx = self._p["Pi"] @ (xs - self.x_eq)
        d, ok, slack = self._p["engine"].step(float(t), dx, self._prev)
        if not ok:
            self.failures += 1
            dsn = self.design
            d = incremental_torque(dsn.gain, dsn.torque_gain, self._prev, dx,
                                   np.zeros_like(self._prev)) - self._prev
        u = np.clip(self.tau_eq + self._prev + d, -self.limits, self.limits)
        self._prev = u - self.tau_eq
        if obs is not None:
            obs.predict(u)
        self.step_times.append(time.perf_counter() - t0)
        self.log_t.append(float(t))
        self.log_u.append(u.copy())
        self.log_slack.append(slack)
        return u

    def linear_qp(self):
        """The condensed QP of linear MPC as affine maps of ζ0 = [Π (x − x*); δτ_{k−1}].

        Each sample solves min ½ vᵀ H v + gᵀ v, lbx ≤ v ≤ ubx, lba ≤ A v ≤ uba with
        g = g_map ζ0 + g_offset, lba = lba_map ζ0 + lba_offset, uba = uba_map ζ0 + uba_offset
        (rows without a bound have a zero map and an infinite offset), v = [Δ_0..Δ_{N−1};
        slacks], and applies τ = sat(τ* + δτ_{k−1} + Δ_0) (docs/formulation.md §F12).

        Returns
        -------
        dict
            ``H``, ``A``, ``g_map``, ``g_offset``, ``lba_map``, ``lba_offset``, ``uba_map``,
            ``uba_offset``, ``lbx``, ``ubx``, ``shift`` (warm start x0 = v[shift]),
            ``projection`` Π, ``x_eq``, ``tau_eq``, ``limits``, ``gain`` K and
            ``torque_gain`` K_τ (the fallback law), ``reference`` and ``estimator`` (bool:
            whether the controller tracks a plan or reads measurements), ``solver`` (the QP
            solver's name).

        Raises
        ------
        ModelInputError
            For ``kind='nmpc'`` (its QP is relinearized at every sample).
        """
        e = self._p["engine"]
        if self.kind != "linear":
            raise ModelInputError("linear_qp: only kind='linear' has a fixed condensed QP; "
                                  "the real-time iteration relinearizes it every sample")
        q, N, nu, ns = e.qp, e.N, e.nu, e.ns
        na, nv = q.na, e.H.shape[0]
        g_map = np.zeros((nv, na))
        g_map[:N * nu] = q.F
        g_off = np.concatenate([np.zeros(N * nu), e._g_slack])
        lmaps, lo, umaps, hi = [], [], [], []
        if e._tau:
            held = np.zeros((N * nu, na))
            held[:, na - nu:] = -np.tile(np.eye(nu), (N, 1))
            lmaps.append(held)
            umaps.append(held)
            lo.append(e.lo_tau)
            hi.append(e.hi_tau)
        if ns:
            M = -(q.Cbar @ q.Omega)
            zero = np.zeros_like(M)
            lmaps += [M, zero]
            umaps += [zero, M]
            lo += [e.lo_soft, np.full(N * ns, -np.inf)]
            hi += [np.full(N * ns, np.inf), e.hi_soft]
        stack = (lambda parts: np.vstack(parts) if parts else np.zeros((0, na)))
        flat = (lambda parts: np.concatenate(parts) if parts else np.zeros(0))
        return {"H": e.H, "A": e.A, "g_map": g_map, "g_offset": g_off,
                "lba_map": stack(lmaps), "lba_offset": flat(lo), "uba_map": stack(umaps),
                "uba_offset": flat(hi), "lbx": e.lbx, "ubx": e.ubx, "shift": e.shift,
                "projection": self._p["Pi"], "x_eq": self.x_eq, "tau_eq": self.tau_eq,
                "limits": self.limits, "gain": self.design.gain,
                "torque_gain": self.design.torque_gain, "reference": e.reference is not None,
                "estimator": self._p["observer"] is not None, "solver": e.solver.solver}

    def with_solver(self, solver, warm_start=True):
        """The same linear MPC with another QP solver (a fresh, reset controller).

        Parameters
        ----------
        solver : str
            A key of :data:`~flexarm_ocp.control.mpc_qp.QP_SOLVERS` available in this
            CasADi build.
        warm_start : bool, optional
            Warm-start each QP from the last solution (default) or start it from zero.

        Returns
        -------
        MPCController

        Raises
        ------
        ModelInputError
            For ``kind='nmpc'`` or an unknown solver.
        """
        if self.kind != "linear":
            raise ModelInputError("with_solver: only kind='linear' is supported")
        engine = copy.copy(self._p["engine"])
        engine.solver = QPSolver(engine.H, engine.A, solver, shift=engine.shift,
                                 warm_start=warm_start)
        return MPCController(dict(self._p, engine=engine))

    def timing(self):
        """Median, 99th percentile and maximum of the per-sample wall time (s).

        Returns
        -------
        dict
            ``median_s``, ``p99_s``, ``max_s``, ``samples`` (None values before any sample).
        """
        st = np.asarray(self.step_times)
        if st.size == 0:
            return {"median_s": None, "p99_s": None, "max_s": None, "samples": 0}
        return {"median_s": float(np.median(st)), "p99_s": float(np.percentile(st, 99)),
                "max_s": float(st.max()), "samples": int(st.size)}

    def __repr__(self):
        return (f"MPCController({self.kind!r}, N={self.horizon}, "
                f"T={self.control_period:g} s, n_joints={self.tau_eq.size})")


class _LinearEngine:
    """The condensed linear-MPC QP of one controller: bounds and gradient per sample."""

    def __init__(self, Phi, Gam, Qa, Rd, S, N, T, soft, lo_tau, hi_tau, rate, penalty,
                 solver, reference):
        nu, na = Gam.shape[1], Gam.shape[0]
        C, lo, hi, scale = soft
        self.qp = CondensedQP(Phi, Gam, Qa, Rd, S, N, C / scale[:, None] if C.size else C)
        q = self.qp
        ns = q.ns
        n = N * nu + N * ns
        H = np.zeros((n, n))
        H[:N * nu, :N * nu] = q.H
        if ns:
            H[N * nu:, N * nu:] = np.diag(np.tile(2e-3 * penalty, N))
        self._g_slack = np.tile(penalty, N)
        rows, self._lo_rows, self._hi_rows = [], [], []
        self._tau = np.any(np.isfinite(lo_tau)) or np.any(np.isfinite(hi_tau))
        if self._tau:
            rows.append(np.hstack([q.Lsum, np.zeros((N * nu, N * ns))]))
        if ns:
            CT = q.Cbar @ q.Theta
            I = np.eye(N * ns)
            rows += [np.hstack([CT, I]), np.hstack([CT, -I])]
        A = np.vstack(rows) if rows else np.zeros((0, n))
        self.lo_tau, self.hi_tau = np.tile(lo_tau, N), np.tile(hi_tau, N)
        self.lo_soft, self.hi_soft = np.tile(lo / scale, N), np.tile(hi / scale, N)
        r = np.tile(rate * T, N)
        self.lbx = np.concatenate([-r, np.zeros(N * ns)])
        self.ubx = np.concatenate([r, np.full(N * ns, np.inf)])
        shift = np.concatenate([np.minimum(np.arange(N * nu) + nu, N * nu - nu
                                           + np.arange(N * nu) % nu),
                                N * nu + np.minimum(np.arange(N * ns) + ns, N * ns - ns
                                                    + np.arange(N * ns) % ns)])
        self.H, self.A, self.shift = H, A, shift.astype(int)
        self.solver = QPSolver(H, A, solver, shift=self.shift)
        self.nu, self.ns, self.na, self.N, self.T = nu, ns, na, N, T
        self.reference = reference

    @property
    def solve_times(self):
        return self.solver.solve_times

    def reset(self):
        self.solver.reset()

    def step(self, t, dx, prev):
        q, N, nu, ns = self.qp, self.N, self.nu, self.ns
        z0 = np.concatenate([dx, prev])
        g = q.F @ z0
        if self.reference is not None:
            zref, dref = self.reference(t, N)
            g = g - q.G @ zref.ravel() - 2.0 * (q.Rbar @ dref.ravel())
        g = np.concatenate([g, self._g_slack])
        lba, uba = [], []
        if self._tau:
            p = np.tile(prev, N)
            lba.append(self.lo_tau - p)
            uba.append(self.hi_tau - p)
        if ns:
            free = q.soft_prediction(z0)
            lba += [self.lo_soft - free, np.full(N * ns, -np.inf)]
            uba += [np.full(N * ns, np.inf), self.hi_soft - free]
        lba = np.concatenate(lba) if lba else np.zeros(0)
        uba = np.concatenate(uba) if uba else np.zeros(0)
        v, ok = self.solver.solve(g, self.lbx, self.ubx, lba, uba)
        slack = float(np.max(v[N * nu:])) if ns and ok else 0.0
        return v[:nu], ok, slack


def _limits(value, n, what, default):
    if value is None:
        return default
    v = vector(value, n, what, allow_inf=True)
    if np.any(v <= 0):
        raise ModelInputError(f"{what} = {value!r} is not allowed: must be a number > 0 "
                              f"(or one per joint, {n}), inf for none")
    return v


def _soft_rows(pred, x_goal, deflection_limit, angle_limits):
    """Soft outputs y = C ζ (deviations about the goal), their bounds and scales."""
    na = pred.nx + pred.n_joints
    rows, lo, hi, scale = [], [], [], []
    if deflection_limit is not None:
        d = vector(deflection_limit, pred.n_joints, "deflection_limit")
        if np.any(~np.isfinite(d)) or np.any(d <= 0):
            raise ModelInputError(f"deflection_limit = {deflection_limit!r} is not allowed: "
                                  "must be a finite number > 0 (m), or one per link")
        for i, row in enumerate(link_tip_rows(pred)):
            rows.append(np.concatenate([row, np.zeros(na - pred.nx)]))
            lo.append(-d[i])
            hi.append(d[i])
            scale.append(d[i])
    if angle_limits is not None:
        try:
            a = np.asarray(angle_limits, dtype=float).reshape(2, -1)
            a = np.broadcast_to(a, (2, pred.n_joints)) if a.shape[1] == 1 else a
        except (TypeError, ValueError):
            a = np.full((2, 0), np.nan)
        th = x_goal[pred.joint_indices]
        if a.shape != (2, pred.n_joints) or np.any(np.isnan(a)) or np.any(a[0] >= a[1]) \
                or np.any(th < a[0]) or np.any(th > a[1]):
            raise ModelInputError(f"angle_limits = {angle_limits!r} is not allowed: give "
                                  "(lower, upper) in rad, lower < upper, one pair or one per "
                                  "joint, with the goal inside")
        for i, j in enumerate(pred.joint_indices):
            row = np.zeros(na)
            row[j] = 1.0
            rows.append(row)
            lo.append(a[0, i] - th[i])
            hi.append(a[1, i] - th[i])
            scale.append(np.deg2rad(1.0))
    C = np.array(rows).reshape(-1, na)
    return C, np.array(lo), np.array(hi), np.array(scale)


def _prediction(model, prediction_model, modes, x_p, tau_p, T, lqr_options):
    """The prediction model, its goal equilibrium, the LQR design on it, the projection and
    the spillover radius; ``modes='auto'`` raises the mode count from 2 until the
    unconstrained law stabilises ``model``'s linearization (docs/formulation.md §F12)."""
    angles = x_p[model.joint_indices]
    if prediction_model is not None or model.modes is not None:
        counts = [None]
    elif modes == "auto":
        top = max(lm.n_dof for lm in model.links)
        counts = list(range(min(2, top), top + 1))
    else:
        counts = [modes]
    stiff = {"off": False, "exact": "exact"}.get(model.stiffening, True)
    for k in counts:
        if k is None:
            pred = model if prediction_model is None else prediction_model
        else:
            pred = FlexibleArmModel(model.arm, geometric_stiffening=stiff,
                                    modes=[min(k, lm.n_dof) for lm in model.links])
        eq = pred.static_equilibrium(angles)
        design = lqr(pred, eq, control_period=T, **lqr_options)
        if design.torque_gain is None:
            raise ModelInputError("mpc needs the torque-rate-weighted design: "
                                  "torque_rate_tolerance=None is not allowed")
        Pi = projection(model, pred)
        radius = spillover_radius(model, x_p, tau_p, design, Pi, T)
        if radius <= 1.0 + 1e-7:
            break
    return pred, eq, design, Pi, radius


def mpc(model, goal=None, *, horizon=50, control_period=2e-3, torque_limit=None,
        torque_rate_limit=None, deflection_limit=None, angle_limits=None, kind="linear",
        prediction_model=None, modes="auto", reference=None, estimator=None, solver=None,
        soft_penalty=1e4, **lqr_options):
    """Model predictive regulator (or plan tracker) for :func:`flexarm_ocp.simulate`.

    Linear MPC (``kind='linear'``) solves at every sample the condensed QP of
    docs/formulation.md §F12 on the reduced model linearized about the goal; ``'nmpc'``
    takes one Gauss–Newton SQP step of the nonlinear multiple-shooting problem per sample
    (real-time iteration, :mod:`flexarm_ocp.control.mpc_nmpc`).

    Parameters
    ----------
    model : FlexibleArmModel
        The model whose states the controller reads (the plant model of the simulation).
    goal : optional
        Goal joint angles (rad) or an operating point (see
        :func:`~flexarm_ocp.control.linearization.operating_point`); default zero angles, or
        the goal of ``reference``.
    horizon : int, optional
        N, the number of predicted samples (default 50).
    control_period : float, optional
        Sampling period T (s), default 2 ms.
    torque_limit : float or array_like, optional
        Hard torque bound per joint (N m); default the arm's limits.
    torque_rate_limit : float or array_like, optional
        Hard bound on |τ_k − τ_{k−1}| / T per joint (N m/s); default none.
    deflection_limit : float or array_like, optional
        Soft bound on each link's elastic tip deflection about its goal value, |δ − δ*| (m).
    angle_limits : (lower, upper), optional
        Soft joint-angle bounds (rad), one pair or one per joint.
    kind : {'linear', 'nmpc'}, optional
        Linear MPC (default) or nonlinear real-time-iteration MPC.
    prediction_model : FlexibleArmModel, optional
        Model the controller predicts with; default the arm with ``modes`` clamped modes per
        link (``model`` itself if it is reduced).
    modes : int or 'auto', optional
        Clamped modes per link of the default prediction model.  'auto' (default): 2, or
        the fewest above 2 for which the unconstrained law stabilises ``model``'s sampled
        linearization (no spillover; the paper arm, without hub inertia, needs 7 of its 8).
    reference : PlanResult, optional
        A converged plan to track (its states and torques become the reference; after the
        motion, the goal).
    estimator : LQGResult or SampledLQGController, optional
        A Kalman filter (from :func:`~flexarm_ocp.lqg` on ``model``, at the same period) that
        estimates the state from its measurements; default full-state feedback.
    solver : str, optional
        QP solver (:data:`~flexarm_ocp.control.mpc_qp.QP_SOLVERS`), default 'qpoases'.
    soft_penalty : float, optional
        L1 penalty per unit of normalised violation (violation / bound; 1° for angles).
    **lqr_options
        Passed to :func:`~flexarm_ocp.lqr` (tolerances, ``Q``, ``R``,
        ``torque_rate_tolerance``) for the cost.

    Returns
    -------
    MPCController
    """
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) \
            or not 1 <= horizon <= 500:
        raise ModelInputError(f"horizon = {horizon!r} is not allowed: must be an integer "
                              "from 1 to 500 (samples)")
    if isinstance(control_period, bool) or not np.isfinite(control_period) \
            or control_period <= 0:
        raise ModelInputError(f"control_period = {control_period!r} is not allowed: must be "
                              "a finite number > 0 (s)")
    if kind not in KINDS:
        raise ModelInputError(f"kind = {kind!r} is not allowed: use 'linear' or 'nmpc'")
    if not np.isfinite(soft_penalty) or soft_penalty <= 0:
        raise ModelInputError(f"soft_penalty = {soft_penalty!r} is not allowed: must be > 0")
    solver = "qpoases" if solver is None else solver
    if solver not in QP_SOLVERS or not ca.has_conic(solver):
        raise ModelInputError(f"solver = {solver!r} is not allowed: use one of "
                              + ", ".join(k for k in QP_SOLVERS if ca.has_conic(k)))
    if reference is not None and not getattr(reference, "success", False):
        raise ModelInputError("reference must be a converged plan (fa.plan result)")
    T, N, nu = float(control_period), int(horizon), model.n_joints
    if goal is None and reference is not None:
        goal = reference.request.goal
    x_p, tau_p = operating_point(model, goal)
    pred, eq, design, Pi, radius = _prediction(model, prediction_model, modes, x_p, tau_p, T,
                                                lqr_options)
    if radius > 1.0 + 1e-7:
        warnings.warn(f"{model.arm.name}: the unconstrained MPC law on the prediction model "
                      f"destabilises this model (spectral radius {radius:.4g} > 1: spillover "
                      "into modes the prediction model lacks); use more modes",
                      FlexarmWarning, stacklevel=2)
    lim = _limits(torque_limit, nu, "torque_limit", model.torque_limits.copy())
    rate = _limits(torque_rate_limit, nu, "torque_rate_limit", np.full(nu, np.inf))
    soft = _soft_rows(pred, eq.x, deflection_limit, angle_limits)
    observer = None
    if estimator is not None:
        c = getattr(estimator, "controller", estimator)
        if not hasattr(c, "filter_matrices") or c.x_eq.size != model.nx \
                or abs(c.control_period - T) > 1e-12 * T:
            raise ModelInputError("estimator must be an fa.lqg result (or its controller) "
                                  f"designed on this model at control_period={T:g}")
        observer = Observer(c)
    A, B = np.asarray(design.sys.A), np.asarray(design.sys.B)
    Ad, Bd = zoh(A, B, T)
    nx = pred.nx
    Phi = np.block([[Ad, Bd], [np.zeros((nu, nx)), np.eye(nu)]])
    Gam = np.vstack([Bd, np.eye(nu)])
    Qa = scipy.linalg.block_diag(design.Q * T, design.R * T)
    Rd = np.diag(1.0 / design.torque_rate_tolerance**2) / T
    ref = None if reference is None else plan_reference(reference, pred, eq.tau, T)
    penalty = np.full(soft[0].shape[0], float(soft_penalty))
    if kind == "linear":
        engine = _LinearEngine(Phi, Gam, Qa, Rd, design.S, N, T, soft, -lim - tau_p,
                               lim - tau_p, rate, penalty, solver, ref)
    else:
        engine = RTIEngine(pred, eq, design, N, T, soft, -lim - tau_p, lim - tau_p, rate,
                           penalty, solver, ref, tau_p)
    problem = {"T": T, "N": N, "design": design, "kind": kind, "limits": lim, "x_eq": x_p,
               "tau_eq": tau_p, "engine": engine, "observer": observer, "Pi": Pi,
               "prediction_model": pred, "spillover_radius": radius}
    return MPCController(problem)
