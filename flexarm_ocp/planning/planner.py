"""``fa.plan``: rest-to-rest trajectories of a flexible arm that leave the tip still.

Formulation (see :mod:`.collocation` for the transcription):

* the arm is planned in modal coordinates (:func:`.systems.planning_model`);
* start: the static equilibrium at the start angles, at rest, holding torque;
* end: the goal angles, every joint rate zero, and every *resolved* mode — one whose clamped
  frequency ω_k satisfies ω_k h ≤ π on the collocation grid (h = T/N), at least the first of
  each link — at its static equilibrium with zero rate, and the holding torque of the goal.
  Modes the grid cannot resolve respond quasi-statically; constraining them as well makes the
  terminal conditions nearly redundant (the ill-conditioning reported for naive
  transcriptions), while Radau collocation, being L-stable and stiffly accurate, damps them;
* the initial guess is the rigid-arm plan with its quasi-static deflection (or an earlier plan).
"""
from __future__ import annotations

import contextvars
import time

import numpy as np

from ..core.errors import FlexarmError
from .collocation import Scales, Settings, Transcription
from .request import PlanInputError, quintic, validate
from .result import PlanResult
from .solve import solve
from .systems import (flexible_system, planning_model, rigid_inertia,
                      rigid_system)


def _rigid_torque(rs, theta):
    """Gravity holding torque of the rigid twin at given angles."""
    z = np.zeros_like(theta)
    return np.array(rs.residual(theta, z, z, z)).ravel()


def _rigid_solve(rs, req, T, free, weights, progress=None, torque_state=True, max_iter=1000,
                 min_time=False, T_guess=None):
    """Plan the rigid twin (also used for the minimum-time bound and the baseline)."""
    n = rs.nq
    lim = req.torque_limit
    T0 = T if T is not None else T_guess
    dth = np.abs(req.goal - req.start)
    tau_s, tau_g = _rigid_torque(rs, req.start), _rigid_torque(rs, req.goal)
    tau_ref = np.where(np.isfinite(lim), lim, np.maximum(np.abs(tau_s) + np.abs(tau_g), 1.0))
    N, d = req.intervals, req.degree
    scales = Scales(q=np.maximum(dth, 0.05), dq=np.maximum(2 * dth / T0, 0.05),
                    a=np.maximum(6 * dth / T0**2, 0.05), tau=tau_ref, u=tau_ref / T0,
                    residual=tau_ref, T=T0)
    if min_time:
        st = Settings(intervals=N, degree=d, scheme=req.scheme, torque_state=torque_state,
                      free_time=True, w_time=1.0, w_effort=0.0, w_rate=0.0, T_ref=T0,
                      tau_ref=tau_ref)
    else:
        st = Settings(intervals=N, degree=d, scheme=req.scheme, torque_state=torque_state,
                      free_time=free, w_time=weights["time"], w_effort=weights["effort"],
                      w_rate=weights["rate"], T_ref=T0, tau_ref=tau_ref)
    tr = Transcription(rs, scales, st)
    tb, tc = tr.time_grid(T0)
    th_b, dth_b, _ = quintic(req.start, req.goal, tb, T0)
    th_c, dth_c, ath_c = quintic(req.start, req.goal, tc.ravel(), T0)
    inv = rs.residual.map(tc.size)
    tau_c = np.array(inv(th_c.T, dth_c.T, ath_c.T, np.zeros((n, tc.size)))).T
    tau_c = np.clip(tau_c, -lim, lim)
    _, _, ath_b = quintic(req.start, req.goal, tb, T0)
    tau_b = np.clip(np.array(rs.residual.map(tb.size)(th_b.T, dth_b.T, ath_b.T,
                                                      np.zeros((n, tb.size)))).T, -lim, lim)
    if torque_state:
        X = np.hstack([th_b, dth_b, tau_b])
        Xc = np.hstack([th_c, dth_c, tau_c]).reshape(N, d, -1)
        U = np.diff(tau_b, axis=0) / (T0 / N)
    else:
        X = np.hstack([th_b, dth_b])
        Xc = np.hstack([th_c, dth_c]).reshape(N, d, -1)
        U = tau_c.reshape(N, d, n).mean(axis=1)
    guess = dict(T=T0, X=X, Xc=Xc, A=ath_c.reshape(N, d, n), U=U)
    inf = np.full(n, np.inf)
    if torque_state:
        lo = np.concatenate([req.angle_lower, -inf, -lim])
        hi = np.concatenate([req.angle_upper, inf, lim])
        start = np.concatenate([req.start, np.zeros(n), tau_s])
        end = {k: v for k, v in enumerate(np.concatenate([req.goal, np.zeros(n), tau_g]))}
        ulo, uhi = -req.torque_rate_limit, req.torque_rate_limit
    else:
        lo = np.concatenate([req.angle_lower, -inf])
        hi = np.concatenate([req.angle_upper, inf])
        start = np.concatenate([req.start, np.zeros(n)])
        end = {k: v for k, v in enumerate(np.concatenate([req.goal, np.zeros(n)]))}
        ulo, uhi = -lim, lim
    Tb = (T, T) if (T is not None and not free and not min_time) else (0.05 * T0, 20.0 * T0)
    return solve(tr, start, end, lo, hi, ulo, uhi, Tb, guess, progress=progress,
                 max_iter=max_iter)


def rigid_minimum_time(model, goal, start=None, torque_limit=None, intervals=100, degree=3):
    """Minimum time of the rigid twin for the same move and torque limits (bang-bang bound).

    Parameters
    ----------
    model : FlexibleArmModel
        The arm (its rigid twin is used).
    goal, start : array_like
        Joint angles (rad); start defaults to zeros.
    torque_limit : float or array_like, optional
        Overrides the arm's torque limits.
    intervals, degree : int
        Collocation grid of the bound (piecewise-constant torque).

    Returns
    -------
    float
        Seconds.
    """
    req = validate(model, goal, start, None, True, torque_limit, None, None, intervals,
                   degree, "radau")
    return _rigid_bound(model, req)


def _rigid_bound(model, req):
    rs = rigid_system(model)
    J = rigid_inertia(model, req.start)
    # a first estimate from the constant-inertia bang-bang time of each joint alone
    T0 = float(np.max(2 * np.sqrt(np.abs(req.goal - req.start) * np.diag(J) /
                                  req.torque_limit)))
    out = _rigid_solve(rs, req, None, True, None, torque_state=False, min_time=True,
                       T_guess=max(T0, 1e-3))
    if not out.success:
        raise FlexarmError(f"could not compute the rigid-arm minimum time ({out.status}); "
                           "the holding torque may exceed the torque limits")
    return out.sol["T"]


# set while plan() calls itself (the free-time first step, the duration suggestion)
_NESTED = contextvars.ContextVar("flexarm_plan_nested", default=False)

DEFAULT_WEIGHTS = {"time": 1.0, "effort": 1.0, "rate": 1e-4, "tip": 0.0, "elastic": 1e-3}


def plan(model, goal, start=None, duration=None, free_time=False, torque_limit=None,
         torque_rate_limit=None, angle_limits=None, intervals=100, degree=3, scheme="radau",
         weights=None, warm_start=None, verify=True, baseline=True, progress=None,
         max_iter=1000, replay_hold=3.0, plan_modes="auto"):
    """Plan a rest-to-rest motion that leaves the tip still.

    Parameters
    ----------
    model : FlexibleArmModel
        The arm model to plan with (full nodal, reduced, with or without stiffening).
    goal : float or array_like
        Goal joint angles (rad), one per joint.
    start : float or array_like, optional
        Start joint angles (rad); zeros by default.
    duration : float, optional
        Duration (s).  Required unless ``free_time``; with ``free_time`` it is the first guess.
    free_time : bool, optional
        Optimise the duration: minimum time (default weights) or a time/effort trade-off
        set by ``weights``.  Without ``warm_start`` a fixed-duration plan at 2× the
        rigid-arm minimum time is solved first and warm-starts it (its iterations and times
        are included in the result's).
    torque_limit, torque_rate_limit : float or array_like, optional
        |τ| ≤ limit (N m; default: the arm file's ``torque_limit``) and |τ̇| ≤ rate limit (N m/s).
    angle_limits : array_like (n_joints, 2), optional
        Joint-angle bounds (rad) along the whole motion.
    intervals, degree, scheme : int, int, str
        Collocation grid: N intervals of ``degree`` points, "radau" (default) or "legendre".
    weights : dict, optional
        Objective weights, keys ``time`` (free time only), ``effort`` (∫(τ/τ_max)² dt/T),
        ``rate`` (∫(τ̇ T/τ_max)² dt/T), ``tip`` (∫(w_tip/w_ref)² dt/T) and ``elastic`` (a
        regulariser: mean square of the elastic coordinates and rates, each over its quasi-static
        size in the rigid-plan guess).  Defaults: fixed time {effort 1, rate 1e-4, elastic 1e-3};
        free time {time 1, effort 1e-3, rate 1e-6, elastic 1e-5}.
    warm_start : PlanResult, optional
        An earlier plan of the same arm: its trajectory is the initial guess (and, for the same
        grid, its multipliers warm-start IPOPT).
    verify : bool, optional
        Replay the planned torques on a finer model (twice the elements, stiffening on) and
        report residual vibration, tracking and final tip errors.
    baseline : bool, optional
        Also plan the rigid arm for the same motion and replay it the same way.
    progress : callable, optional
        ``progress(iteration, objective, violation)`` after each IPOPT iteration.
    max_iter : int, optional
        IPOPT iteration limit.
    replay_hold : float, optional
        Seconds of replay after the motion, holding the final torque.
    plan_modes : "auto", "all" or int, optional
        Elastic modes kept in the planning dynamics (see
        :func:`flexarm_ocp.plan.systems.planning_model`): by default those the grid resolves.

    Returns
    -------
    PlanResult

    Raises
    ------
    PlanInputError
        Malformed or provably infeasible requests (e.g. shorter than the rigid-arm minimum
        time for the torque limits, or a goal outside the joint limits).
    """
    t_start = time.perf_counter()
    req = validate(model, goal, start, duration, free_time, torque_limit, torque_rate_limit,
                   angle_limits, intervals, degree, scheme)
    limits = dict(torque_limit=torque_limit, torque_rate_limit=torque_rate_limit,
                  angle_limits=angle_limits)   # as given: nested plans validate them again
    if isinstance(replay_hold, bool) or not isinstance(replay_hold, (int, float)) \
            or not np.isfinite(replay_hold) or replay_hold <= 0:
        raise PlanInputError(f"replay_hold = {replay_hold!r} is not allowed: must be a finite "
                             "number of seconds > 0")
    w = dict(DEFAULT_WEIGHTS)
    if req.free_time:
        # the elastic regularisation stays tiny: at 1e-3 it bought less modal motion with
        # time (seed arm, 4 elements: 1.153 T_min instead of 1.097 T_min, while 1.1 T_min is
        # feasible)
        w.update({"effort": 1e-3, "rate": 1e-6, "elastic": 1e-5})
    for k, v in (weights or {}).items():
        if k not in w:
            raise PlanInputError(f"weights: unknown key {k!r}; known keys: {', '.join(w)}")
        if not np.isfinite(v) or v < 0:
            raise PlanInputError(f"weights[{k!r}] = {v!r} is not allowed: must be finite, >= 0")
        w[k] = float(v)

    rs = rigid_system(model)
    eq_s, eq_g = model.static_equilibrium(req.start), model.static_equilibrium(req.goal)
    for what, eq in (("start", eq_s), ("goal", eq_g)):
        over = np.abs(eq.tau) > req.torque_limit
        if np.any(over):
            i = int(np.argmax(over))
            raise PlanInputError(f"holding the arm at the {what} needs {abs(eq.tau[i]):.4g} N m "
                                 f"at joint {i + 1}, above its torque limit "
                                 f"{req.torque_limit[i]:.4g} N m")
    T_min = None
    if np.all(np.isfinite(req.torque_limit)):
        T_min = _rigid_bound(model, req)
        if not req.free_time and req.duration < T_min:
            raise PlanInputError(
                f"duration {req.duration:.4g} s is infeasible: the rigid-arm minimum time for "
                f"torque limits {req.torque_limit.tolist()} N m is {T_min:.4g} s; ask for at "
                "least that, raise the torque limits, or use free time")
    pre = None
    if req.free_time and warm_start is None and T_min is not None:
        # Minimum time from a cold start can take hundreds of IPOPT iterations (stiffened
        # lab-rig with a payload: ~400).  A fixed-duration plan at 2 T_min converges in ~10,
        # and the free-time problem warm-started from it in 35-60 (1.5 T_min: the fixed plan
        # itself took 251 iterations on the seed arm).
        pre = _nested_plan(model, req, limits, progress, max_iter, plan_modes,
                           duration=2.0 * T_min)
        if pre is not None and pre.success:
            warm_start = pre
        else:
            pre = None
    T0 = req.duration if req.duration is not None else 1.5 * T_min

    rigid = _rigid_solve(rs, req, None if req.free_time else req.duration, req.free_time, w,
                         T_guess=T0)
    if not rigid.success:
        if not req.free_time and T_min is not None and req.duration < 1.1 * T_min:
            raise PlanInputError(
                f"duration {req.duration:.4g} s is infeasible: it is within 10 % of the "
                f"rigid-arm minimum time {T_min:.4g} s (bang-bang torques), and even the rigid "
                "arm cannot make it with the continuous torques planned here; ask for more "
                "time, or use free time to find the flexible arm's minimum")
        raise FlexarmError(f"the rigid-arm plan used as initial guess failed ({rigid.status}); "
                           "try a longer duration or more intervals")
    T_guess = rigid.sol["T"]
    pm, to_user = planning_model(model, plan_modes, T_guess / req.intervals)
    eq_s, eq_g = pm.static_equilibrium(req.start), pm.static_equilibrium(req.goal)
    from .guess import flexible_guess, flexible_scales  # local: keeps module import light
    # scales (which also normalise the objective's terms) always come from the rigid plan's
    # quasi-static guess, so that a warm start changes the initial point, not the problem
    guess, sc = flexible_guess(pm, rigid, req, T_guess)
    scales = flexible_scales(pm, guess, req, T_guess, eq_s)
    if warm_start is not None:
        if getattr(warm_start, "model", None) is None or warm_start.model.nq != model.nq \
                or warm_start.model.n_joints != model.n_joints:
            raise PlanInputError("warm_start must be a plan of a model with the same "
                                 f"coordinates ({model.nq}); plan the new arm cold, or "
                                 "warm-start from a plan of the same element counts")
        # fixed duration: the warm plan is stretched to it; free time: it keeps its duration
        # relative to the rigid bound (its own duration for the same arm and limits;
        # stretching it to the rigid optimum started far from feasible)
        T_w = T_guess
        if req.free_time:
            T_w = warm_start.duration
            T_min_w = getattr(warm_start, "rigid_min_time", None)
            if T_min is not None and T_min_w:
                T_w *= T_min / T_min_w
        guess = flexible_guess(pm, rigid, req, T_w, warm_start, to_user)[0]
    # objective normalised by the rigid plan's torque size, so it is of order one
    tau_ref = np.maximum(np.max(np.abs(rigid.sol["X"][:, 2 * rs.nq:]), axis=0),
                         1e-3 * np.where(np.isfinite(req.torque_limit), req.torque_limit, 1.0))
    elastic = pm.elastic_indices
    st = Settings(intervals=req.intervals, degree=req.degree, scheme=req.scheme,
                  torque_state=True, free_time=req.free_time, w_time=w["time"],
                  w_effort=w["effort"], w_rate=w["rate"], w_tip=w["tip"],
                  w_elastic=w["elastic"], elastic=elastic, T_ref=T_guess,
                  tau_ref=tau_ref, tip_ref=max(sc["tip_ref"], 1e-9))
    t_b = time.perf_counter()
    tr = Transcription(flexible_system(pm), scales, st)
    build = time.perf_counter() - t_b
    start_state, end_fixed, lo, hi, ulo, uhi, constrained = _flexible_boundaries(
        pm, req, eq_s, eq_g, T_guess)
    Tb = (0.05 * T_guess, 20 * T_guess) if req.free_time else (req.duration, req.duration)
    if req.free_time and T_min is not None:
        Tb = (0.5 * T_min, 20 * T_guess)
    warm = None
    if warm_start is not None and getattr(warm_start, "_outcome", None) is not None:
        o = warm_start._outcome
        if o.transcription.layout.n == tr.layout.n:
            warm = o
    out = solve(tr, start_state, end_fixed, lo, hi, ulo, uhi, Tb, guess, warm=warm,
                progress=progress, max_iter=max_iter, build_time=build)
    if pre is not None:  # the fixed-duration first step is part of the cost of this plan
        out.iterations += pre.iterations
        out.build_time += pre.build_time
        out.solve_time += pre.solve_time
    result = PlanResult.build(model, pm, to_user, req, out, rigid, T_min, constrained, eq_g,
                              verify=verify, baseline=baseline, weights=w,
                              replay_hold=replay_hold, total_start=t_start)
    result.shortest_found = None
    if not result.success and not req.free_time and T_min is not None \
            and "Infeasible" in result.status and not _NESTED.get():
        _suggest_duration(result, model, req, limits, max_iter, plan_modes)
    return result


def _nested_plan(model, req, limits, progress, max_iter, plan_modes, **kw):
    """plan() of the same move on the same grid (no verification, no baseline, no duration
    suggestion inside); None when it raises."""
    token = _NESTED.set(True)
    try:
        return plan(model, req.goal, req.start, intervals=req.intervals, degree=req.degree,
                    scheme=req.scheme, verify=False, baseline=False, progress=progress,
                    max_iter=max_iter, plan_modes=plan_modes, **limits, **kw)
    except FlexarmError:
        return None
    finally:
        _NESTED.reset(token)


def _suggest_duration(result, model, req, limits, max_iter, plan_modes):
    """After an infeasible fixed-duration solve, plan the same move with free time and name
    its duration in the message (a local optimum: shorter plans may exist, none was found)."""
    t0 = time.perf_counter()
    free = _nested_plan(model, req, limits, None, max_iter, plan_modes, free_time=True)
    if free is None:
        return
    if free.success and free.duration > req.duration:
        result.shortest_found = free.duration
        result.message += (f"; with free time the shortest plan found on this grid takes "
                           f"{free.duration:.4g} s (found in {time.perf_counter() - t0:.1f} s; "
                           "a local optimum, so a slightly shorter plan may exist)")


def _flexible_boundaries(pm, req, eq_s, eq_g, T):
    """Start state, fixed end entries, bounds, and the list of terminally constrained modes."""
    nq, n = pm.nq, pm.n_joints
    lim = req.torque_limit
    h = T / req.intervals
    constrained = []
    end = {}
    j = pm.joint_indices
    for i in range(n):
        end[j[i]] = req.goal[i]
        end[nq + j[i]] = 0.0
        end[2 * nq + i] = eq_g.tau[i]
    for sl, lm in zip(pm.elastic_slices, pm.links):
        # unit loaded modal mass, so diag(K) holds ω_k² (reduction.clamped_link_modes)
        omega = np.sqrt(np.maximum(np.diag(lm.K), 0.0))
        idx = np.arange(nq)[sl]
        for k, (col, om) in enumerate(zip(idx, omega)):
            if k == 0 or om * h <= np.pi:
                end[col] = eq_g.q[col]
                end[nq + col] = 0.0
                constrained.append(int(col))
    inf = np.full(nq, np.inf)
    qlo, qhi = -inf.copy(), inf.copy()
    qlo[j], qhi[j] = req.angle_lower, req.angle_upper
    lo = np.concatenate([qlo, -inf, -lim])
    hi = np.concatenate([qhi, inf, lim])
    start = np.concatenate([eq_s.q, np.zeros(nq), eq_s.tau])
    return start, end, lo, hi, -req.torque_rate_limit, req.torque_rate_limit, constrained


def rigid_baseline(pm, req, T, weights):
    """The rigid arm's plan of the same move and duration: torque knots and angle history.

    Returns None when the rigid plan does not converge.
    """
    rs = rigid_system(pm)
    w = dict(weights)
    out = _rigid_solve(rs, req, T, False, w)
    if not out.success:
        return None
    n = rs.nq
    tb, tc = out.transcription.time_grid(T)
    t_all = np.concatenate([tb, tc.ravel()])
    th_all = np.vstack([out.sol["X"][:, :n], out.sol["Xc"][:, :, :n].reshape(-1, n)])
    order = np.argsort(t_all)
    t_all, th_all = t_all[order], th_all[order]

    def angles_at(t):
        return np.array([np.interp(t, t_all, th_all[:, i]) for i in range(n)])
    return {"t_knots": tb, "tau_knots": out.sol["X"][:, 2 * n:], "angles_at": angles_at,
            "outcome": out}
