"""Validation of a planning request: every argument of :func:`flexarm_ocp.planning.plan` checked
once, into a :class:`Request` in physical units."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import FlexarmError
from ..core.validation import integer, vector


class PlanInputError(FlexarmError, ValueError):
    """A planning request is malformed or provably infeasible (CLI exit status 2)."""


DEFAULT_WEIGHTS = {"time": 1.0, "effort": 1.0, "rate": 1e-4, "tip": 0.0, "elastic": 1e-3}
# free time: the elastic regularisation stays tiny: at 1e-3 it bought less modal motion with
# time (seed arm, 4 elements: 1.153 T_min instead of 1.097 T_min, while 1.1 T_min is feasible)
FREE_TIME_WEIGHTS = {**DEFAULT_WEIGHTS, "effort": 1e-3, "rate": 1e-6, "elastic": 1e-5}


def default_weights(free_time):
    """The objective weights :func:`flexarm_ocp.planning.plan` uses unless told otherwise.

    Parameters
    ----------
    free_time : bool
        Whether the duration is optimised.

    Returns
    -------
    dict
        A fresh copy, keys ``time``, ``effort``, ``rate``, ``tip``, ``elastic``.
    """
    return dict(FREE_TIME_WEIGHTS if free_time else DEFAULT_WEIGHTS)


@dataclass
class Request:
    """A validated rest-to-rest request (physical units).

    Attributes
    ----------
    start, goal : ndarray (n_joints,)
        Joint angles (rad).
    duration : float or None
        Fixed duration, or the first guess with free time (None: none given).
    free_time : bool
        Whether the duration is optimised.
    torque_limit, torque_rate_limit : ndarray (n_joints,)
        |τ| and |τ̇| bounds (N m, N m/s), inf where unlimited.
    angle_lower, angle_upper : ndarray (n_joints,)
        Joint-angle bounds (rad), ±inf where unlimited.
    intervals, degree : int
        Collocation grid.
    scheme : str
        "radau" or "legendre".
    weights : dict
        Objective weights, the defaults of :func:`default_weights` updated by the user's.
    replay_hold : float
        Seconds of replay after the motion.
    """

    start: np.ndarray
    goal: np.ndarray
    duration: float | None
    free_time: bool
    torque_limit: np.ndarray       # inf where unlimited
    torque_rate_limit: np.ndarray  # inf where unlimited
    angle_lower: np.ndarray
    angle_upper: np.ndarray
    intervals: int
    degree: int
    scheme: str
    weights: dict = field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    replay_hold: float = 3.0


# the count message of a per-joint vector (core.validation.vector formats it with n)
_PER_JOINT = "the arm has {n} joints (give one, or one per joint)"


def validate(model, goal, start, duration, free_time, torque_limit, torque_rate_limit,
             angle_limits, intervals, degree, scheme, weights=None, replay_hold=3.0):
    """Check every argument of a planning request.

    Parameters
    ----------
    model : FlexibleArmModel
        The arm (its joint count and torque limits).
    goal, start : float or array_like
        Joint angles (rad); ``start`` None means zeros.
    duration : float or None
        Seconds; required unless ``free_time``.
    free_time : bool
        Whether the duration is optimised (needs a torque limit on every joint).
    torque_limit, torque_rate_limit : float, array_like or None
        Bounds (N m, N m/s); None: the arm's torque limits, and no rate limit.
    angle_limits : array_like (n_joints, 2) or None
        (lower, upper) per joint (rad).
    intervals, degree : int
        Collocation grid.
    scheme : str
        "radau" or "legendre".
    weights : dict, optional
        Objective weights overriding :func:`default_weights`.
    replay_hold : float, optional
        Seconds of replay after the motion.

    Returns
    -------
    Request

    Raises
    ------
    PlanInputError
        On the first argument found wrong, with a one-line message.
    """
    n = model.n_joints
    goal_v = vector(goal, n, "goal", needs=_PER_JOINT, error=PlanInputError)
    start_v = np.zeros(n) if start is None else vector(start, n, "start", needs=_PER_JOINT,
                                                       error=PlanInputError)
    duration = _duration(duration, free_time)
    lim, rate = _torque_limits(model, torque_limit, torque_rate_limit, free_time)
    lo, hi = _angle_limits(angle_limits, n, goal_v, start_v)
    intervals = integer(intervals, "intervals", 2, 5000, error=PlanInputError)
    degree = integer(degree, "degree", 1, 9, error=PlanInputError)
    if scheme not in ("radau", "legendre"):
        raise PlanInputError(f"scheme = {scheme!r} is not allowed: use 'radau' or 'legendre'")
    if np.allclose(goal_v, start_v):
        raise PlanInputError("goal equals start: nothing to plan")
    replay_hold = _replay_hold(replay_hold)
    return Request(start=start_v, goal=goal_v, duration=duration, free_time=bool(free_time),
                   torque_limit=lim, torque_rate_limit=rate, angle_lower=lo, angle_upper=hi,
                   intervals=intervals, degree=degree, scheme=scheme,
                   weights=_weights(weights, free_time), replay_hold=replay_hold)


def _duration(duration, free_time):
    """The duration as float (None with free time and no first guess)."""
    if not free_time:
        if duration is None:
            raise PlanInputError("duration is missing: give a duration in seconds, or ask for "
                                 "free time (minimum time)")
    if duration is not None:
        if isinstance(duration, bool) or not isinstance(duration, (int, float, np.floating)) \
                or not math.isfinite(duration) or duration <= 0:
            raise PlanInputError(f"duration = {duration!r} is not allowed: must be a finite "
                                 "number of seconds > 0")
        duration = float(duration)
    return duration


def _torque_limits(model, torque_limit, torque_rate_limit, free_time):
    """Torque and torque-rate limits per joint (inf where unlimited)."""
    n = model.n_joints
    if torque_limit is None:
        lim = model.torque_limits.copy()
    else:
        lim = vector(torque_limit, n, "torque limit", allow_inf=True, needs=_PER_JOINT,
                     error=PlanInputError)
    if np.any(lim <= 0):
        raise PlanInputError(f"torque limit = {lim.tolist()} is not allowed: must be > 0 (N m)")
    rate = np.full(n, np.inf) if torque_rate_limit is None else vector(
        torque_rate_limit, n, "torque rate limit", allow_inf=True, needs=_PER_JOINT,
        error=PlanInputError)
    if np.any(rate <= 0):
        raise PlanInputError(f"torque rate limit = {rate.tolist()} is not allowed: must be > 0 "
                             "(N m/s)")
    if free_time and not np.all(np.isfinite(lim)):
        raise PlanInputError("minimum-time planning needs a torque limit on every joint: set "
                             "torque_limit in the arm file or pass one")
    return lim, rate


def _angle_limits(angle_limits, n, goal, start):
    """Lower and upper joint-angle bounds; the goal and the start must lie within them."""
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    if angle_limits is not None:
        lims = np.asarray(angle_limits, dtype=float)
        if lims.shape == (2,) and n == 1:
            lims = lims[None, :]
        if lims.shape != (n, 2) or np.any(np.isnan(lims)) or np.any(lims[:, 0] >= lims[:, 1]):
            raise PlanInputError(f"angle limits = {np.asarray(angle_limits).tolist()} are not "
                                 "allowed: give (lower, upper) per joint with lower < upper")
        lo, hi = lims[:, 0], lims[:, 1]
    for what, v in (("goal", goal), ("start", start)):
        out = (v < lo) | (v > hi)
        if np.any(out):
            i = int(np.argmax(out))
            raise PlanInputError(f"{what} angle of joint {i + 1} = {math.degrees(v[i]):.4g} deg "
                                 f"is outside its limits [{math.degrees(lo[i]):.4g}, "
                                 f"{math.degrees(hi[i]):.4g}] deg")
    return lo, hi


def _replay_hold(replay_hold):
    """Seconds of replay after the motion, as float."""
    if isinstance(replay_hold, bool) or not isinstance(replay_hold, (int, float)) \
            or not np.isfinite(replay_hold) or replay_hold <= 0:
        raise PlanInputError(f"replay_hold = {replay_hold!r} is not allowed: must be a finite "
                             "number of seconds > 0")
    return float(replay_hold)


def _weights(weights, free_time):
    """The defaults for fixed or free time, updated by the user's weights (finite, >= 0)."""
    w = default_weights(free_time)
    for k, v in (weights or {}).items():
        if k not in w:
            raise PlanInputError(f"weights: unknown key {k!r}; known keys: {', '.join(w)}")
        if not np.isfinite(v) or v < 0:
            raise PlanInputError(f"weights[{k!r}] = {v!r} is not allowed: must be finite, >= 0")
        w[k] = float(v)
    return w


def check_holding_torques(model, req):
    """Refuse a request whose start or goal cannot be held within the torque limits.

    Parameters
    ----------
    model : FlexibleArmModel
        The user's arm.
    req : Request
        The validated request.

    Raises
    ------
    PlanInputError
        If the static holding torque at the start or the goal exceeds a joint's limit.
    """
    eq_s, eq_g = model.static_equilibrium(req.start), model.static_equilibrium(req.goal)
    for what, eq in (("start", eq_s), ("goal", eq_g)):
        over = np.abs(eq.tau) > req.torque_limit
        if np.any(over):
            i = int(np.argmax(over))
            raise PlanInputError(f"holding the arm at the {what} needs {abs(eq.tau[i]):.4g} N m "
                                 f"at joint {i + 1}, above its torque limit "
                                 f"{req.torque_limit[i]:.4g} N m")


def quintic(start, goal, t, T):
    """Rest-to-rest quintic θ(t) = θs + Δθ (10s³ − 15s⁴ + 6s⁵) and its two derivatives.

    s = t/T is clipped to [0, 1], so the motion holds at the ends (docs/formulation.md §F8).

    Parameters
    ----------
    start, goal : ndarray (n_joints,)
        Start and goal joint angles (rad).
    t : array_like (K,)
        Sample times (s).
    T : float
        Duration of the move (s).

    Returns
    -------
    theta, dtheta, ddtheta : ndarray (K, n_joints)
        Angles (rad), rates (rad/s) and accelerations (rad/s²).
    """
    s = np.clip(np.asarray(t) / T, 0.0, 1.0)[:, None]
    d = (goal - start)[None, :]
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    dp = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
    ddp = (60 * s - 180 * s**2 + 120 * s**3) / T**2
    return start + d * p, d * dp, d * ddp
