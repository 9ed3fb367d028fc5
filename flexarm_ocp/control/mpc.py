"""Model predictive control of the flexible arm: :func:`mpc` and :class:`MPCController`.

Linear MPC (docs/formulation.md §F12) predicts with the modally reduced model (default 2
clamped modes per link) linearized about the goal and discretised exactly (zero-order hold)
at the control period, augmented with the held torque as in the torque-rate-weighted sampled
:func:`~flexarm_ocp.control.design.lqr`; its cost is that regulator's (Bryson weights from the
same tolerances, :mod:`flexarm_ocp.control.weights`) with the LQR Riccati solution as terminal
cost, so without active constraints the first move is the LQR move for any horizon.  Torque
and torque-rate limits are hard; joint-angle limits and a tip-deflection bound are soft, with
exact L1 penalties on slack variables, so the QP is feasible from every state.

:func:`mpc` prepares one :class:`~flexarm_ocp.control.mpc_problem.MPCProblem`; the controller
builds its engine from it (:data:`ENGINES`): the condensed QP of
:class:`~flexarm_ocp.control.mpc_qp.LinearEngine` (condensed once; each sample only changes
its gradient and constraint bounds, warm-started from the last solution) or the
real-time iteration of :class:`~flexarm_ocp.control.mpc_nmpc.RTIEngine` (``kind='nmpc'``).
The default QP solver is qpOASES (dense active set, warm-started); the measured comparison of
the solvers is in benchmarks/README.md and docs/validation.md §V32.
"""
from __future__ import annotations

import dataclasses
import time
import warnings

import numpy as np

from ..core.errors import FlexarmWarning, ModelInputError
from ..core.legacy import legacy_keywords
from ..model.lagrangian import FlexibleArmModel
from .controllers import incremental_torque, mismatch_message
from .linearization import operating_point
from .mpc_nmpc import RTIEngine
from .mpc_problem import MPCProblem
from .mpc_qp import SOLVER_NAMES, LinearEngine, available
from .mpc_realtime import Deadline
from .mpc_setup import (
    KINDS,
    LIMIT_KEYWORDS,
    checked,
    holdable,
    legacy_mpc,
    limit_name,
    positive_limits,
    prediction_setup,
    soft_rows,
)
from .mpc_support import Observer, plan_reference

__all__ = ["mpc", "MPCController", "ENGINES", "stats", "KINDS"]

#: the engine class of each ``kind``, built as ``Engine(problem)``
ENGINES = {"linear": LinearEngine, "nmpc": RTIEngine}

class MPCController:
    """Digital MPC controller: ``controller(t, x) -> τ``, one QP per call (a sample).

    Use it sampled at its own period, ``simulate(model, T, controller=c,
    control_period=c.control_period)`` (which calls :meth:`reset` first).  Build it with
    :func:`mpc`.

    Parameters
    ----------
    problem : MPCProblem
        The prepared problem (built by :func:`mpc`); the engine of its ``kind``
        (:data:`ENGINES`) is built from it.

    Attributes
    ----------
    problem : MPCProblem
        What the controller solves.
    engine : LinearEngine or RTIEngine
        The solver of each sample.
    kind : str
        ``'linear'`` or ``'nmpc'``.
    control_period : float
        T (s).
    horizon : int
        N.
    design : LQRResult
        The regulator on the prediction model whose cost and terminal weight MPC uses.
    prediction_model : FlexibleArmModel
        The model it predicts with.
    limits : ndarray
        Torque limit per joint (N m), applied by saturation.
    x_eq, tau_eq : ndarray
        The goal state of the controlled model and its holding torque.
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
        self.problem = problem
        self.engine = ENGINES[problem.kind](problem)
        self._observer = None if problem.estimator is None else Observer(problem.estimator)
        self.control_period = problem.control_period
        self.horizon = problem.horizon
        self.design = problem.design
        self.kind = problem.kind
        self.prediction_model = problem.prediction_model
        self.spillover_radius = problem.spillover_radius
        self.limits = np.array(problem.torque_limit, dtype=float)
        self.x_eq, self.tau_eq = problem.x_eq, problem.tau_eq
        self._n_in = self.x_eq.size
        budget = problem.control_period if problem.deadline is None else problem.deadline
        self.clock = Deadline(budget, problem.horizon)
        #: seconds kept back from the solver's share for the bookkeeping after it
        self._margin = min(2e-5, 0.05 * budget)
        self.reset()

    def reset(self):
        """Forget the held torque, the warm start, the observer state and the logs."""
        self._prev = np.zeros(self.tau_eq.size)
        self.engine.reset()
        if self._observer is not None:
            self._observer.reset()
        self.step_times, self.log_t, self.log_u, self.log_slack = [], [], [], []
        self.failures = 0
        self.clock.reset()

    @property
    def solve_times(self):
        """list of float: wall time of each QP solve (s) since the last reset."""
        return self.engine.solve_times

    def __call__(self, t, x):
        """Torque of the sample at time t for the state x (or its measurements, with an
        estimator); the torque is remembered for the rate limit and the next warm start.

        Parameters
        ----------
        t : float
            Sample time (s).
        x : array_like
            The controlled model's state (or the measurements, with an estimator).

        Returns
        -------
        ndarray
            The torque (N m), held until the next sample.
        """
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float).ravel()
        if x.size != self._n_in:
            raise ModelInputError(mismatch_message(self._n_in, x.size, "this MPC"))
        obs = self._observer
        xs = x if obs is None else obs.estimate(x)
        dx = self.problem.projection @ (xs - self.x_eq)
        clock = self.clock
        left = clock.left(t0) - self._margin
        d = None
        if left > 0.0:
            plan, ok, slack = self.engine.step(float(t), dx, self._prev, time_left=left)
            if ok:
                clock.planned(plan)
                d = plan[0]
            elif getattr(self.engine, "timed_out", False):
                d = clock.fallback()
            else:
                self.failures += 1
        else:
            slack = 0.0
            d = clock.fallback()
        if d is None:
            dsn = self.design
            d = incremental_torque(dsn.gain, dsn.torque_gain, self._prev, dx,
                                   np.zeros_like(self._prev)) - self._prev
        u = np.clip(self.tau_eq + self._prev + d, -self.limits, self.limits)
        self._prev = u - self.tau_eq
        if obs is not None:
            obs.predict(u)
        self.engine.prepare(float(t) + self.control_period, self._prev)
        seconds = time.perf_counter() - t0
        clock.finished(seconds)
        self.step_times.append(seconds)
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
        if self.kind != "linear":
            raise ModelInputError("linear_qp: only kind='linear' has a fixed condensed QP; "
                                  "the real-time iteration relinearizes it every sample")
        e, p = self.engine, self.problem
        return dict(e.affine_maps(), projection=p.projection, x_eq=self.x_eq,
                    tau_eq=self.tau_eq, limits=self.limits, gain=self.design.gain,
                    torque_gain=self.design.torque_gain, reference=p.reference is not None,
                    estimator=p.estimator is not None, solver=p.solver)

    def with_solver(self, solver, warm_start=True):
        """The same MPC with another QP solver (a fresh, reset controller).

        Parameters
        ----------
        solver : str
            One of :data:`~flexarm_ocp.control.mpc_qp.SOLVER_NAMES` available here.
        warm_start : bool, optional
            Warm-start each QP from the last solution (default) or start it from zero.

        Returns
        -------
        MPCController

        Raises
        ------
        ModelInputError
            For an unknown solver.
        """
        if solver not in SOLVER_NAMES or not available(solver):
            raise ModelInputError(f"with_solver: solver = {solver!r} is not allowed: use one "
                                  "of " + ", ".join(k for k in SOLVER_NAMES if available(k)))
        return MPCController(dataclasses.replace(self.problem, solver=solver,
                                                 warm_start=bool(warm_start)))

    def timing(self):
        """Per-call wall time (s): median, 99th percentile, maximum, and the deadline counts.

        Returns
        -------
        dict
            ``median_s``, ``p99_s``, ``max_s``, ``samples``, ``budget_s`` (the per-call
            budget), ``overruns`` (calls longer than it), ``fallbacks`` (calls that applied
            the previous plan or the LQR law because the QP did not finish in time),
            ``failures`` (QP failures); for ``kind='nmpc'`` also ``feedback`` and
            ``preparation``, each with ``median_s``, ``p99_s``, ``max_s`` (the QP after the
            measurement; the linearization for the next sample), ``integrator`` (the
            prediction's, 'rk4' or 'exponential') and ``linearizations`` (preparations that
            took new sensitivities).  None values before any sample.
        """
        out = stats(self.step_times)
        out.update(budget_s=self.clock.budget, overruns=self.clock.overruns,
                   fallbacks=self.clock.fallbacks, failures=self.failures)
        if self.kind == "nmpc":
            out["feedback"] = stats(self.engine.solve_times)
            out["preparation"] = stats(self.engine.prepare_times)
            out["integrator"] = self.engine.integrator
            out["linearizations"] = self.engine.linearizations
        return out

    def __repr__(self):
        return (f"MPCController({self.kind!r}, N={self.horizon}, "
                f"T={self.control_period:g} s, n_joints={self.tau_eq.size})")


def stats(times):
    """Median, 99th percentile and maximum of a list of durations.

    Parameters
    ----------
    times : list of float

    Returns
    -------
    dict
        ``median_s``, ``p99_s``, ``max_s`` (None when empty) and ``samples``.
    """
    st = np.asarray(times, dtype=float)
    if st.size == 0:
        return {"median_s": None, "p99_s": None, "max_s": None, "samples": 0}
    return {"median_s": float(np.median(st)), "p99_s": float(np.percentile(st, 99)),
            "max_s": float(st.max()), "samples": int(st.size)}


@legacy_keywords(tuple(LIMIT_KEYWORDS) + ("prediction_model", "modes"), legacy_mpc)
def mpc(model, goal=None, *, horizon=50, control_period=2e-3, limits=None, kind="linear",
        prediction="auto", reference=None, estimator=None, solver=None, soft_penalty=1e4,
        **lqr_options):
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
        N, the number of predicted samples (1…500, default 50).
    control_period : float, optional
        Sampling period T (s), default 2 ms.
    limits : Limits, optional
        ``torque``: hard bound |τ| per joint (N m), default the arm's limits;
        ``torque_rate``: hard bound on |τ_k − τ_{k−1}| / T per joint (N m/s), default none;
        ``angles``: soft joint-angle bounds, one (lower, upper) row per joint (rad) as in
        ``plan``, with the goal inside; ``deflection``: soft bound on each link's elastic tip
        deflection about its goal value, |δ − δ*| (m), one value or one per link.
    kind : {'linear', 'nmpc'}, optional
        Linear MPC (default) or nonlinear real-time-iteration MPC.
    prediction : 'auto', int or FlexibleArmModel, optional
        What the controller predicts with: a mode count (clamped modes per link of the arm),
        a model, or 'auto' (default): 2 modes, or the fewest above 2 for which the
        unconstrained law stabilises ``model``'s sampled linearization (no spillover).  A
        modally reduced ``model`` predicts with itself unless a model is given.
    reference : PlanResult, optional
        A converged plan to track (its states and torques become the reference; after the
        motion, the goal).
    estimator : LQGResult or SampledLQGController, optional
        A Kalman filter (from :func:`~flexarm_ocp.lqg` on ``model``, at the same period) that
        estimates the state from its measurements; default full-state feedback.
    solver : str or MPCSolver, optional
        The QP solver's name (:data:`~flexarm_ocp.control.mpc_qp.SOLVER_NAMES`; default
        'daqp', the dense dual active-set solver, hot-started) or
        :class:`~flexarm_ocp.control.mpc_realtime.MPCSolver` with the per-step time budget
        ``deadline`` (default the control period) and the iteration cap.
    soft_penalty : float, optional
        L1 penalty per unit of normalised violation (violation / bound; 1° for angles).
    **lqr_options
        Passed to :func:`~flexarm_ocp.lqr` (tolerances, ``Q``, ``R``,
        ``torque_rate_tolerance``) for the cost.

    Returns
    -------
    MPCController

    Notes
    -----
    The keywords of the earlier release still work for one release, with a
    DeprecationWarning: ``torque_limit``, ``torque_rate_limit``, ``angle_limits`` (now read
    as one (lower, upper) row per joint, as in ``plan``) and ``deflection_limit`` become the
    fields of ``limits``; ``prediction_model`` and ``modes`` become ``prediction``.
    """
    if not isinstance(model, FlexibleArmModel):
        raise ModelInputError(f"mpc needs a model (fa.FlexibleArmModel), not {model!r}: "
                              "e.g. fa.mpc(fa.FlexibleArmModel('lab-rig'), goal)")
    prediction = "auto" if prediction is None else prediction
    N, T, settings, limits = checked(horizon, control_period, kind, prediction, soft_penalty,
                                    solver, limits)
    if reference is not None and not getattr(reference, "success", False):
        raise ModelInputError("reference must be a converged plan (fa.plan result)")
    nu = model.n_joints
    if goal is None and reference is not None:
        goal = reference.request.goal
    x_p, tau_p = operating_point(model, goal)
    pred, eq, design, Pi, radius = prediction_setup(model, prediction, x_p, tau_p, T, lqr_options)
    if radius > 1.0 + 1e-7:
        warnings.warn(f"{model.arm.name}: the unconstrained MPC law on the prediction model "
                      f"destabilises this model (spectral radius {radius:.4g} > 1: spillover "
                      "into modes the prediction model lacks); use more modes",
                      FlexarmWarning, stacklevel=3)   # user → legacy wrapper → mpc
    lim = positive_limits(limits.torque, nu, limit_name(limits, "torque"),
                           model.torque_limits.copy())
    rate = positive_limits(limits.torque_rate, nu, limit_name(limits, "torque_rate"),
                            np.full(nu, np.inf))
    holdable(model, tau_p, lim, limits)
    C, lo, hi, scale = soft_rows(pred, eq.x, limits)
    observer = None
    if estimator is not None:
        observer = getattr(estimator, "controller", estimator)
        if not hasattr(observer, "filter_matrices") or observer.x_eq.size != model.nx \
                or abs(observer.control_period - T) > 1e-12 * T:
            raise ModelInputError("estimator must be an fa.lqg result (or its controller) "
                                  f"designed on this model at control_period={T:g}")
    ref = None if reference is None else plan_reference(reference, pred, eq.tau, T)
    problem = MPCProblem(
        kind=kind, horizon=N, control_period=T, design=design, prediction_model=pred,
        x_prediction=np.asarray(eq.x, dtype=float), x_eq=x_p, tau_eq=tau_p, projection=Pi,
        torque_limit=lim, torque_rate=rate, soft_rows=C, soft_lower=lo, soft_upper=hi,
        soft_scale=scale, soft_penalty=np.full(C.shape[0], float(soft_penalty)),
        solver=settings.qp, warm_start=settings.warm_start, max_iter=int(settings.max_iter),
        integrator=settings.integrator,
        deadline=settings.deadline, reference=ref, estimator=observer,
        spillover_radius=radius)
    return MPCController(problem)
