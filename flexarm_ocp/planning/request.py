"""Validation of a planning request: every argument of :func:`flexarm_ocp.planning.plan` checked
once, into a :class:`Request` in physical units."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import PlanInputError
from ..core.options import Grid, Limits, angle_bounds
from ..core.validation import integer, not_allowed, one_of, positive, vector
from ..model.validity import BEND_LIMIT, first_clamped_frequency, nodal_deflection_rows

DEFAULT_WEIGHTS = {"time": 1.0, "effort": 1.0, "rate": 1e-4, "tip": 0.0, "elastic": 1e-3}
# free time: the elastic regularisation stays tiny: at 1e-3 it bought less modal motion with
# time (seed arm, 4 elements: 1.153 T_min instead of 1.097 T_min, while 1.1 T_min is feasible)
FREE_TIME_WEIGHTS = {**DEFAULT_WEIGHTS, "effort": 1e-3, "rate": 1e-6, "elastic": 1e-5}

# Limits of a request, refused at once with the number and the reason (see plan's docstring).
#: largest move of one joint, |goal − start| (turns): the collocation grid must resolve the
#: motion (under gravity the holding torque changes sign twice a turn)
MAX_TURNS = 10
#: longest duration (s), also the longest replay hold: the verification replays T + hold at
#: 1 ms steps (600 s are 6e5 steps per replay)
MAX_DURATION = 600.0
#: shortest duration as a multiple of the elastic time sqrt(4.5 |Δθ|)/ω₁ (ω₁ the first clamped
#: frequency): below it a uniform cantilever under the least peak acceleration of any
#: rest-to-rest move, 4 |Δθ|/T² (bang-bang), deflects quasi-statically by more than its length
#: (tip δ = 11 m α L⁵/(120 EI), so δ/L = 1.13 α/ω₁² ≥ 4.5 |Δθ|/(ω₁ T)²)
MIN_DURATION_ELASTIC = 1.0
#: largest collocation NLP, in decision variables (N (d nx + d nq + nu) + (N + 1) nx + 1);
#: IPOPT took 9–20 kB of memory per variable on the seed arm with every mode (2.5–5 GB here)
MAX_NLP_VARIABLES = 250_000
#: ``Grid(intervals="auto")``: the first mesh (equal intervals), refined from there
AUTO_FIRST_INTERVALS = 100
#: the refinement's default bound on each interval's local error as a tip length, per m of
#: reach; the vibration these errors leave is 0.035–0.11 of the largest (docs/validation.md
#: §V44), i.e. at or below the 1e-4 R under which the verification counts a plan as still
AUTO_TOLERANCE = 1e-3
#: most refinement rounds (each one a warm-started solve on the split mesh)
AUTO_ROUNDS = 5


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
    deflection_limit : ndarray (n_links,) or None
        Bound on each link's tip deflection from its base tangent along the motion (m), inf
        where unbounded.
    mesh : ndarray (intervals,) or None
        Each interval's share of the duration (None: uniform).
    mesh_tolerance : float or None
        With ``Grid(intervals="auto")``: the bound on the discretisation's tip error that
        the mesh refinement meets (m); None on a fixed grid.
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
    deflection_limit: np.ndarray | None = None   # per link (m), inf where unbounded
    mesh: np.ndarray | None = None
    mesh_tolerance: float | None = None


# the count message of a per-joint vector (core.validation.vector formats it with n)
_PER_JOINT = "the arm has {n} joints (give one, or one per joint)"


def validate(model, goal, *, start=None, duration=None, free_time=False, limits=None,
             grid=None, weights=None, replay_hold=3.0):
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
    limits : Limits, optional
        Torque (None: the arm's), torque-rate and joint-angle bounds (one (lower, upper) row
        per joint).
    grid : Grid, optional
        Collocation grid (intervals, degree, scheme).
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
    limits = Limits() if limits is None else limits
    grid = Grid() if grid is None else grid
    n = model.n_joints
    goal_v = vector(goal, n, "goal", needs=_PER_JOINT, error=PlanInputError)
    start_v = np.zeros(n) if start is None else vector(start, n, "start", needs=_PER_JOINT,
                                                       error=PlanInputError)
    duration = _duration(duration, free_time)
    lim, rate = _torque_limits(model, limits.torque, limits.torque_rate, free_time)
    lo, hi = _angle_limits(limits.angles, n, goal_v, start_v)
    auto = isinstance(grid.intervals, str) and grid.intervals == "auto"
    intervals = AUTO_FIRST_INTERVALS if auto else integer(grid.intervals, "intervals", 2, 5000,
                                                          error=PlanInputError)
    tolerance = _mesh_tolerance(model, grid.tolerance) if auto else None
    if grid.elements is not None and not (isinstance(grid.elements, str)
                                          and grid.elements == "auto"):
        raise PlanInputError(f"elements = {grid.elements!r} is not allowed: 'auto' (converged "
                             "element counts, at least the model's) or None (the model's)")
    if grid.tolerance is not None and not auto:
        raise PlanInputError("a mesh tolerance needs intervals='auto' (a fixed grid is not "
                             "refined)")
    degree = integer(grid.degree, "degree", 1, 9, error=PlanInputError)
    scheme = one_of(grid.scheme, "scheme", ("radau", "legendre"), error=PlanInputError)
    if np.allclose(goal_v, start_v):
        raise PlanInputError("goal equals start: nothing to plan")
    _check_move(goal_v, start_v)
    replay_hold = _replay_hold(replay_hold)
    return Request(start=start_v, goal=goal_v, duration=duration, free_time=bool(free_time),
                   torque_limit=lim, torque_rate_limit=rate, angle_lower=lo, angle_upper=hi,
                   intervals=intervals, degree=degree, scheme=scheme,
                   weights=_weights(weights, free_time), replay_hold=replay_hold,
                   deflection_limit=deflection_limits(model, limits.deflection),
                   mesh_tolerance=tolerance)


def _mesh_tolerance(model, tolerance):
    """The refinement's bound on the discretisation's tip error (m), checked."""
    reach = float(sum(link.length for link in model.arm.links))
    if tolerance is None:
        return AUTO_TOLERANCE * reach
    return positive(tolerance, "tolerance (the mesh refinement's tip error, m)",
                    error=PlanInputError)


def deflection_limits(model, deflection):
    """Each link's tip-deflection bound for a plan (m).

    Parameters
    ----------
    model : FlexibleArmModel
        The arm (its link lengths).
    deflection : None, float or array_like
        None: :data:`~flexarm_ocp.model.validity.BEND_LIMIT` of each link's length, where the
        floating-frame kinematics stays within about (w/L)³ of the arm's length of the
        geometrically exact beam; a number (one, or one per link; inf: unbounded) in m.

    Returns
    -------
    ndarray (n_links,)

    Raises
    ------
    PlanInputError
        For a bound that is not > 0, or a wrong count.
    """
    lengths = np.array([link.length for link in model.arm.links], float)
    if deflection is None:
        return BEND_LIMIT * lengths
    out = vector(deflection, lengths.size, "deflection limit", allow_inf=True,
                 needs="the arm has {n} links (give one, or one per link)", error=PlanInputError)
    if np.any(out <= 0):
        raise not_allowed("deflection limit", out.tolist(), "must be > 0 (m; inf: unbounded)",
                          PlanInputError)
    return out


def _duration(duration, free_time):
    """The duration as float (None with free time and no first guess)."""
    if not free_time:
        if duration is None:
            raise PlanInputError("duration is missing: give a duration in seconds, or ask for "
                                 "free time (minimum time)")
    if duration is not None:
        duration = positive(duration, "duration", PlanInputError)
        if duration > MAX_DURATION:
            raise PlanInputError(f"duration = {duration:.4g} s is not allowed: at most "
                                 f"{MAX_DURATION:g} s (the verification replays the plan at "
                                 "1 ms steps)")
    return duration


def _check_move(goal, start):
    """Refuse a joint move of more than :data:`MAX_TURNS` turns."""
    move = np.abs(goal - start)
    i = int(np.argmax(move))
    if move[i] > MAX_TURNS * 2 * math.pi:
        raise PlanInputError(
            f"goal − start of joint {i + 1} = {move[i]:.4g} rad ({move[i] / (2 * math.pi):.3g} "
            f"turns) is not allowed: at most {MAX_TURNS} turns ({MAX_TURNS * 2 * math.pi:.4g} "
            "rad), which the collocation grid can resolve; plan the move in parts")


def nlp_variables(intervals, degree, nq, nu):
    """Decision variables of the collocation NLP (:class:`.collocation.Transcription`).

    Parameters
    ----------
    intervals, degree : int
        Collocation grid.
    nq, nu : int
        Coordinates and inputs of the planned model (the torque is a state: nx = 2 nq + nu).

    Returns
    -------
    int
    """
    nx = 2 * nq + nu
    return intervals * (degree * nx + degree * nq + nu) + (intervals + 1) * nx + 1


def check_grid_size(req, nq, nu):
    """Refuse a collocation grid whose NLP exceeds :data:`MAX_NLP_VARIABLES`.

    Parameters
    ----------
    req : Request
        The validated request (its grid).
    nq, nu : int
        Coordinates and inputs of the planning model.

    Raises
    ------
    PlanInputError
        With the count, the limit and what to reduce.
    """
    n = nlp_variables(req.intervals, req.degree, nq, nu)
    if n > MAX_NLP_VARIABLES:
        raise PlanInputError(
            f"the collocation grid ({req.intervals} intervals × degree {req.degree} × {nq} "
            f"coordinates) has {n:,} NLP variables, above the limit {MAX_NLP_VARIABLES:,}: use "
            "fewer intervals, a lower degree, or fewer modes (plan_modes; CLI --modes)")


def check_duration_range(model, req):
    """Refuse a duration below the elastic bound :data:`MIN_DURATION_ELASTIC` (see there).

    Parameters
    ----------
    model : FlexibleArmModel
        The user's arm.
    req : Request
        The validated request.

    Raises
    ------
    PlanInputError
        With the bound and the reason.
    """
    if req.duration is None:
        return
    w1 = first_clamped_frequency(model)
    if not np.isfinite(w1) or w1 <= 0:
        return
    move = float(np.max(np.abs(req.goal - req.start)))
    T_el = MIN_DURATION_ELASTIC * math.sqrt(4.5 * move) / w1
    if req.duration < T_el:
        raise PlanInputError(
            f"duration = {req.duration:.4g} s is not allowed: at least {T_el:.3g} s for this "
            f"move, since a faster one deflects the links by more than their length "
            f"(first clamped frequency {w1:.3g} rad/s); ask for more time")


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
    lo, hi = angle_bounds(angle_limits, n, error=PlanInputError)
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
    hold = positive(replay_hold, "replay_hold", PlanInputError)
    if hold > MAX_DURATION:
        raise not_allowed("replay_hold", hold, f"at most {MAX_DURATION:g} s", PlanInputError)
    return hold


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


def check_static_deflection(model, req, explicit=True):
    """The request with deflection bounds the arm's static sag can meet.

    A bound given by the user that the static sag at the start or the goal exceeds is
    refused; the default bound (10 % of the link's length) is lifted for such a link — its
    model is then beyond the small-slope validity already at rest — and the plan's message
    says so.

    Parameters
    ----------
    model : FlexibleArmModel
        The user's arm.
    req : Request
        The validated request (its deflection bounds).
    explicit : bool, optional
        Whether the bounds were given by the user.

    Returns
    -------
    req : Request
        With the lifted links' bounds set to inf.
    lifted : list of str
        One phrase per lifted link, for the plan's message.

    Raises
    ------
    PlanInputError
        For a user's bound below the static sag, naming the link, its sag and the bound.
    """
    if req.deflection_limit is None:
        return req, []
    rows = nodal_deflection_rows(model)
    limit = np.array(req.deflection_limit, float)
    lifted = []
    for what, angles in (("start", req.start), ("goal", req.goal)):
        q = model.static_equilibrium(angles).q
        for i, (D, lim) in enumerate(zip(rows, limit)):
            w = abs(float(D[-1] @ q)) if D.shape[0] else 0.0
            if w <= lim:
                continue
            if explicit:
                raise PlanInputError(
                    f"the static sag at the {what} bends link {i + 1} by {w:.4g} m, beyond "
                    f"its deflection limit {lim:.4g} m: raise the limit "
                    "(limits=Limits(deflection=...); CLI --deflection-limit)")
            limit[i] = np.inf
            lifted.append(f"the static sag at the {what} bends link {i + 1} by {w:.4g} m, "
                          f"beyond {100 * BEND_LIMIT:g} % of its length (the small-slope "
                          "model's validity): its deflection is left unbounded")
    return dataclasses.replace(req, deflection_limit=limit), lifted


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
