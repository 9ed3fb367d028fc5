"""Validation of a planning request, its scales, and the rigid-arm reference solutions."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.errors import FlexarmError


class PlanInputError(FlexarmError, ValueError):
    """A planning request is malformed or provably infeasible (CLI exit status 2)."""


@dataclass
class Request:
    """A validated rest-to-rest request (physical units)."""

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


def _vector(value, n, what, allow_inf=False):
    arr = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
    if arr.size == 1 and n > 1:
        arr = np.repeat(arr, n)
    if arr.size != n:
        raise PlanInputError(f"{what} has {arr.size} values; the arm has {n} joints "
                             "(give one, or one per joint)")
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if np.any(bad):
        raise PlanInputError(f"{what} = {arr.tolist()} is not allowed: values must be finite")
    return arr


def _integer(value, what, lo, hi=None):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo or (
            hi is not None and value > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise PlanInputError(f"{what} = {value!r} is not allowed: must be an integer {rng}")
    return int(value)


def validate(model, goal, start, duration, free_time, torque_limit, torque_rate_limit,
             angle_limits, intervals, degree, scheme):
    """Check every argument of :func:`flexarm_ocp.plan.plan` and return a :class:`Request`."""
    n = model.n_joints
    try:
        goal_v = _vector(goal, n, "goal")
        start_v = np.zeros(n) if start is None else _vector(start, n, "start")
    except (TypeError, ValueError) as exc:
        if isinstance(exc, PlanInputError):
            raise
        raise PlanInputError(f"goal/start must be numbers (rad), one per joint: {exc}") from None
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
    if torque_limit is None:
        lim = model.torque_limits.copy()
    else:
        lim = _vector(torque_limit, n, "torque limit", allow_inf=True)
    if np.any(lim <= 0):
        raise PlanInputError(f"torque limit = {lim.tolist()} is not allowed: must be > 0 (N m)")
    rate = np.full(n, np.inf) if torque_rate_limit is None else _vector(
        torque_rate_limit, n, "torque rate limit", allow_inf=True)
    if np.any(rate <= 0):
        raise PlanInputError(f"torque rate limit = {rate.tolist()} is not allowed: must be > 0 "
                             "(N m/s)")
    if free_time and not np.all(np.isfinite(lim)):
        raise PlanInputError("minimum-time planning needs a torque limit on every joint: set "
                             "torque_limit in the arm file or pass one")
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    if angle_limits is not None:
        lims = np.asarray(angle_limits, dtype=float)
        if lims.shape == (2,) and n == 1:
            lims = lims[None, :]
        if lims.shape != (n, 2) or np.any(np.isnan(lims)) or np.any(lims[:, 0] >= lims[:, 1]):
            raise PlanInputError(f"angle limits = {np.asarray(angle_limits).tolist()} are not "
                                 "allowed: give (lower, upper) per joint with lower < upper")
        lo, hi = lims[:, 0], lims[:, 1]
    for what, v in (("goal", goal_v), ("start", start_v)):
        out = (v < lo) | (v > hi)
        if np.any(out):
            i = int(np.argmax(out))
            raise PlanInputError(f"{what} angle of joint {i + 1} = {math.degrees(v[i]):.4g} deg "
                                 f"is outside its limits [{math.degrees(lo[i]):.4g}, "
                                 f"{math.degrees(hi[i]):.4g}] deg")
    intervals = _integer(intervals, "intervals", 2, 5000)
    degree = _integer(degree, "degree", 1, 9)
    if scheme not in ("radau", "legendre"):
        raise PlanInputError(f"scheme = {scheme!r} is not allowed: use 'radau' or 'legendre'")
    if np.allclose(goal_v, start_v):
        raise PlanInputError("goal equals start: nothing to plan")
    return Request(start=start_v, goal=goal_v, duration=duration, free_time=bool(free_time),
                   torque_limit=lim, torque_rate_limit=rate, angle_lower=lo, angle_upper=hi,
                   intervals=intervals, degree=degree, scheme=scheme)


def quintic(start, goal, t, T):
    """Rest-to-rest quintic θ(t) = θs + Δθ (10s³ − 15s⁴ + 6s⁵) and its two derivatives."""
    s = np.clip(np.asarray(t) / T, 0.0, 1.0)[:, None]
    d = (goal - start)[None, :]
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    dp = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
    ddp = (60 * s - 180 * s**2 + 120 * s**3) / T**2
    return start + d * p, d * dp, d * ddp
