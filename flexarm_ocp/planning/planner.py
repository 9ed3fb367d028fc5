"""``fa.plan``: rest-to-rest trajectories of a flexible arm that leave the tip still.

Formulation (docs/formulation.md §F8; see :mod:`.collocation` for the transcription):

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
import dataclasses
import time
import warnings

import numpy as np

from ..core.errors import FlexarmError, FlexarmWarning
from ..core.interrupt import interruptible
from ..core.legacy import legacy_keywords, user_stacklevel
from ..core.options import FreeTime, Grid, Limits, Solver
from ..core.progress import reporter
from ..core.validation import integer
from ..model.validity import plan_bending_message, unstiffened_validity_messages
from .collocation import Transcription
from .conclusion import conclude
from .continuation import SAFE_FACTOR, continue_down
from .elements import planning_elements
from .guess import flexible_guess, flexible_scales
from .problem import flexible_bounds, flexible_settings
from .refine import refine_mesh
from .request import (
    DEFAULT_WEIGHTS,
    PlanInputError,
    check_duration_range,
    check_grid_size,
    check_holding_torques,
    check_static_deflection,
    nlp_variables,
    validate,
)
from .result import PlanResult
from .rigid import rigid_baseline, rigid_bound, rigid_minimum_time, rigid_solve
from .robust import ROBUST_ELASTIC_WEIGHT, ROBUST_FIRST_GUESS, robust_request, robust_solve
from .robust_report import instance_replays, robust_fields
from .settings import (
    LEGACY_PLAN_KEYWORDS,
    LEGACY_PLAN_POSITIONAL,
    old_iteration_callback,
    robustness_of,
    translate_legacy_plan,
    verification_of,
)
from .solve import solve
from .systems import flexible_system, planning_model, resolved_modes, rigid_system

# rigid_minimum_time and rigid_baseline live in .rigid, DEFAULT_WEIGHTS in .request
__all__ = ["plan", "rigid_minimum_time", "rigid_baseline", "DEFAULT_WEIGHTS"]


#: IPOPT's limit for the first, direct solve of a fast move (below SAFE_FACTOR × the rigid
#: bound): beyond it the continuation in the duration takes over
FAST_FIRST_ITERATIONS = 100

# set while plan() calls itself (the free-time first step, the continuation)
_NESTED = contextvars.ContextVar("flexarm_plan_nested", default=False)


@legacy_keywords(LEGACY_PLAN_KEYWORDS, translate_legacy_plan, positional=LEGACY_PLAN_POSITIONAL)
def plan(model, goal, *, start=None, duration=None, limits=None, grid=None, weights=None,
         robust=None, verify=True, solver=None):
    """Plan a rest-to-rest motion that leaves the tip still, and check it by a replay.

    Parameters
    ----------
    model : FlexibleArmModel
        The arm model to plan with (full nodal, reduced, with or without stiffening).
    goal : float or array_like
        Goal joint angles (rad), one per joint.
    start : float or array_like, optional
        Start joint angles (rad); zeros by default.
    duration : float or FreeTime
        The move's duration (s), or ``FreeTime(guess=None)`` to optimise it: minimum time
        (default weights) or the time/effort trade-off set by ``weights``.  Without a warm
        start a free-time plan first solves the fixed duration 2× the rigid-arm minimum time
        and starts from it (its iterations and times are included in the result's).
    limits : Limits, optional
        ``torque`` (N m; default the arm file's ``torque_limit``), ``torque_rate`` (N m/s)
        and ``angles`` (one (lower, upper) row per joint, rad) along the whole motion.
    grid : Grid, optional
        Discretisation: ``intervals`` ("auto", the default: 100 equal intervals refined where
        the estimated local error exceeds ``tolerance``, docs/formulation.md §F8; or N equal
        intervals) of ``degree`` points (3), ``scheme`` "radau" or "legendre",
        ``planning_modes`` ("auto": the elastic modes the first mesh resolves, "all", or a
        count per link; see :func:`flexarm_ocp.planning.systems.planning_model`) and
        ``elements`` ("auto": the model's counts raised until the in-band clamped
        frequencies converge, the result's ``model``; None: the model as given).  A fixed
        duration that does not converge is approached by continuation from a longer move
        (:mod:`.continuation`); if the asked one is not reached the result names the
        shortest duration that converged (``shortest_found``).
    weights : dict, optional
        Objective weights, keys ``time`` (free time only), ``effort`` (∫(τ/τ_max)² dt/T),
        ``rate`` (∫(τ̇ T/τ_max)² dt/T), ``tip`` (∫(w_tip/w_ref)² dt/T), ``elastic`` (a
        regulariser: mean square of the elastic coordinates and rates over their
        quasi-static size in the rigid-plan guess) and ``robust`` (the robust term).
        Defaults: fixed time {effort 1, rate 1e-4, elastic 1e-3}; free time {time 1,
        effort 1e-3, rate 1e-6, elastic 1e-5}.
    robust : Robustness, optional
        Plan one torque profile for a box of parameters (docs/formulation.md §F11): the
        nominal keeps the terminal rest conditions and the objective adds the worst (or mean)
        residual energy over the model instances, or each instance's residual vibration is
        bounded by ``residual_tolerance``; without a tolerance the elastic regulariser's
        default weight becomes 2.  The result's ``robust`` holds each instance's predicted and
        replayed residual vibration.
    verify : bool or Verification, optional
        Replay the planned torques on a finer model (twice the elements, the same kind of
        stiffening as ``model``) with the rigid arm's plan as baseline, report residual
        vibration, tracking, final joint and tip errors, and judge the plan by them.
        ``Verification(replay, baseline, hold)`` sets the parts; False skips it.
    solver : Solver, optional
        ``max_iter`` (IPOPT's limit, default 1000), ``warm_start`` (an earlier plan of the
        same arm: its trajectory is the initial guess and, for the same grid, its multipliers
        warm-start IPOPT) and ``progress(event)`` (a :class:`~flexarm_ocp.Progress` at each
        stage and IPOPT iteration; an exception it raises stops the plan and propagates).

    Returns
    -------
    PlanResult
        ``success`` is True only when IPOPT converged and, with the verification, the replay
        confirms the plan (``verified``, docs/validation.md §V25): on every joint
        ``|θ(T) − θ_goal| ≤ ε_θ = min(0.05 rad, 10 % of the largest joint move)``, the tip
        within ``R ε_θ`` of its static goal position (R: the sum of the link lengths), and a
        residual vibration at most half the rigid-arm plan's (or below 1e-4 R).
        ``converged`` is IPOPT's verdict alone; ``outcome`` names the case ("success",
        "converged" when not replayed, "verification_failed", "solver_failed") and
        ``message`` says, on a failure, what the replay found and what to change.

    Raises
    ------
    PlanInputError
        Malformed or provably infeasible requests (shorter than the rigid-arm minimum time
        for the torque limits, a goal outside the joint limits, ...) and requests beyond the
        planner's limits (constants of :mod:`flexarm_ocp.planning.request`), refused at once:
        ``|goal − start| ≤`` 10 turns per joint; duration and hold ≤ 600 s; duration at least
        the elastic time ``sqrt(4.5 |Δθ|)/ω₁``; intervals 2…5000, degree 1…9 and at most
        250,000 NLP variables.
    KeyboardInterrupt
        On Ctrl-C, also inside IPOPT or a replay.

    Notes
    -----
    The keywords of the earlier release (``free_time``, ``torque_limit``,
    ``torque_rate_limit``, ``angle_limits``, ``intervals``, ``degree``, ``scheme``,
    ``plan_modes``, ``warm_start``, ``baseline``, ``progress``, ``max_iter``,
    ``replay_hold``, ``stages``, ``uncertainty``, ``samples``, ``residual_tolerance``,
    ``refine``, and ``robust="worst"``) still work, with a DeprecationWarning.
    """
    t_start = time.perf_counter()
    limits = Limits() if limits is None else limits
    grid = Grid() if grid is None else grid
    check = verification_of(verify)
    solver = Solver() if solver is None else solver
    robust = robustness_of(robust)
    report = reporter("plan", solver.progress, legacy=old_iteration_callback,
                      legacy_name="progress(iteration, objective, violation)")
    say = lambda message: report("stage", message=message)   # noqa: E731
    on_iteration = None if not report.active else (
        lambda it, obj, viol: report("iteration", iteration=it, objective=obj, violation=viol))
    max_iter = integer(solver.iterations(1000), "max_iter", 0, error=PlanInputError)
    warm_start = solver.warm_start
    free = isinstance(duration, FreeTime)
    with interruptible():   # Ctrl-C stops IPOPT and the replays too (core/interrupt.py)
        weights = dict(weights or {})
        spec = None if robust is None else robust_request(model, robust,
                                                          weights.pop("robust", None))
        if spec is not None and spec.tolerance is None and "elastic" not in weights:
            weights["elastic"] = ROBUST_ELASTIC_WEIGHT
        req = validate(model, goal, start=start, duration=duration.guess if free else duration,
                       free_time=free, limits=limits, grid=grid, weights=weights,
                       replay_hold=check.hold)
        check_holding_torques(model, req)
        req, lifted = check_static_deflection(model, req, explicit=limits.deflection is not None)
        check_grid_size(req, _planned_coordinates(model, grid.planning_modes, req),
                        model.n_joints)
        T_min = _minimum_time(model, req)   # with torque limits, the first duration bound
        check_duration_range(model, req)
        model, chosen = planning_elements(model, None if spec is not None else grid.elements,
                                          req, T_min, req.intervals, warm_start, say)
        lifted = lifted + chosen
        ctx = _Context(model, grid.planning_modes, max_iter, on_iteration, say,
                       report.forward, weights)
        _check_warm_start(model, warm_start)
        # a robust minimum-time plan starts from the nominal plan at the duration given
        stage = req
        if spec is not None and req.free_time:
            if req.duration is None and T_min is None:
                raise PlanInputError("a robust minimum-time plan without torque limits needs "
                                     "duration=FreeTime(guess) as its first guess")
            stage = dataclasses.replace(req, free_time=False, duration=req.duration
                                        or ROBUST_FIRST_GUESS * T_min)
        pre = None
        if stage.free_time and warm_start is None and T_min is not None:
            say(f"fixed-duration first step at 2 x the rigid bound ({2 * T_min:.4g} s)")
            pre = _first_step(ctx, req, T_min)
            warm_start = pre
        rigid = _rigid_guess(model, stage, T_min)
        out, pm, to_user, bounds, cont, mesh = _solve_stage(ctx, stage, rigid, T_min,
                                                            warm_start, robust=spec is not None)
        robust_report = None
        if spec is not None and out.success:
            out, robust_report = robust_solve(model, pm, req, out, bounds, spec,
                                              progress=on_iteration, max_iter=max_iter,
                                              say=say, T_min=T_min)
        if pre is not None:  # the fixed-duration first step is part of the cost of this plan
            out = dataclasses.replace(out, iterations=out.iterations + pre.iterations,
                                      build_time=out.build_time + pre.build_time,
                                      solve_time=out.solve_time + pre.solve_time)
        if req.mesh_tolerance is not None:   # the result's grid is the final mesh
            req = dataclasses.replace(req, intervals=out.transcription.settings.intervals,
                                      mesh=out.transcription.fractions.copy())
        draft = PlanResult.from_solve(model, pm, to_user, req, out, T_min, bounds.constrained)
        extra = {} if spec is None else robust_fields(robust_report)
        if mesh is not None:
            extra["mesh"] = mesh
            extra["message_suffix"] = extra.get("message_suffix", "") + "; " + mesh.line()
        if lifted:   # said in the result's message (one line), not as a warning
            extra["message_suffix"] = extra.get("message_suffix", "") + "; " + "; ".join(lifted)
        if cont is not None:
            draft, more = cont.fields(draft, req, extra.get("message_suffix", ""))
            extra.update(more)
        result = conclude(draft, check, say, f"the plan converged in {draft.iterations} "
                          "iterations on the planning model", total_start=t_start, extra=extra,
                          robust=None if spec is None else instance_replays(robust_report, say))
        if result.success:
            rate = np.max(np.abs(result.x[:, model.nq + model.joint_indices]), initial=0.0)
            for msg in unstiffened_validity_messages(pm, rate):
                warnings.warn(msg, FlexarmWarning, stacklevel=user_stacklevel())
            beyond = plan_bending_message(model, result.peak_deflection)
            if beyond:
                warnings.warn(f"{model.arm.name}: {beyond}", FlexarmWarning,
                              stacklevel=user_stacklevel())
        return result


@dataclasses.dataclass(frozen=True)
class _Context:
    """What the planner's steps share: the user's model, the planning modes, the solver's
    limit and callbacks, the user's weights (for the nested plans)."""

    model: object
    planning_modes: object
    max_iter: int
    on_iteration: object
    say: object
    forward: object
    weights: dict


def _planned_coordinates(model, plan_modes, req):
    """The planning model's coordinate count, known before it is built (free time with "auto":
    the least, one mode per link; the exact count is checked again once it is built)."""
    if model.modes is not None or plan_modes == "all":
        return model.nq
    full = [lm.n_dof for lm in model.links]
    if plan_modes == "auto":
        k = [1] * len(full) if req.duration is None else \
            resolved_modes(model, req.duration / req.intervals)
    elif isinstance(plan_modes, (int, np.integer)) and not isinstance(plan_modes, bool) \
            and plan_modes >= 1:
        k = [min(int(plan_modes), n) for n in full]
    else:
        raise PlanInputError(f"plan_modes = {plan_modes!r} is not allowed: use 'auto', 'all' "
                             "or a mode count >= 1 per link")
    return model.n_joints + sum(k)


def _check_warm_start(model, warm_start):
    """A warm start must be a plan of a model with the same coordinates."""
    if warm_start is None:
        return
    if not isinstance(warm_start, PlanResult) or warm_start.model is None \
            or warm_start.model.nq != model.nq \
            or warm_start.model.n_joints != model.n_joints:
        raise PlanInputError("warm_start must be a plan of a model with the same "
                             f"coordinates ({model.nq}); plan the new arm cold, or "
                             "warm-start from a plan of the same element counts")


def _minimum_time(model, req):
    """The rigid-arm minimum time when every joint has a torque limit (else None); a fixed
    duration below it is refused.  When its solve fails (the holding torques were checked) the
    plan goes on without the bound (a fixed duration) or is refused (free time needs it)."""
    if not np.all(np.isfinite(req.torque_limit)):
        return None
    try:
        T_min = rigid_bound(model, req)
    except FlexarmError as exc:
        if req.free_time:
            raise FlexarmError(f"{exc}; minimum-time planning needs it: give a fixed duration "
                               "instead, or more intervals") from None
        return None
    if not req.free_time and req.duration < T_min:
        raise PlanInputError(
            f"duration {req.duration:.4g} s is infeasible: the rigid-arm minimum time for "
            f"torque limits {req.torque_limit.tolist()} N m is {T_min:.4g} s; ask for at "
            "least that, raise the torque limits, or use free time")
    return T_min


def _first_step(ctx, req, T_min):
    """The free-time plan's warm start: the same move at the fixed duration 2 T_min.

    Minimum time from a cold start can take hundreds of IPOPT iterations; a fixed-duration
    plan at 2 T_min converges in a few and the free-time problem warm-started from it in
    tens (docs/validation.md §V19).

    Returns
    -------
    PlanResult or None
        The fixed-duration plan, None when it failed.
    """
    pre = _nested_plan(ctx, req, duration=2.0 * T_min)
    return pre if pre is not None and pre.success else None


def _rigid_guess(model, req, T_min):
    """The rigid twin's plan of the request (free time: from 1.5 T_min), the flexible plan's
    initial guess and scales; a failure is refused with the likely cause."""
    T0 = req.duration if req.duration is not None else 1.5 * T_min
    rigid = rigid_solve(rigid_system(model), req, None if req.free_time else req.duration,
                        req.free_time, req.weights, T_guess=T0)
    if rigid.success:
        return rigid
    if not req.free_time and T_min is not None and req.duration < 1.1 * T_min:
        raise PlanInputError(
            f"duration {req.duration:.4g} s is infeasible: it is within 10 % of the "
            f"rigid-arm minimum time {T_min:.4g} s (bang-bang torques), and even the rigid "
            "arm cannot make it with the continuous torques planned here; ask for more "
            "time, or use free time to find the flexible arm's minimum")
    raise FlexarmError(f"the rigid-arm plan used as initial guess failed ({rigid.status}); "
                       "try a longer duration or more intervals")


def _solve_stage(ctx, stage, rigid, T_min, warm_start, robust=False):
    """The flexible solve of the (nominal) request: directly; by continuation in the duration
    when a fixed duration does not converge (:mod:`.continuation`; the direct attempt of a
    fast move capped at :data:`FAST_FIRST_ITERATIONS`); then, with ``intervals="auto"``, the
    mesh refinement (:mod:`.refine`).

    Returns
    -------
    out, pm, to_user, bounds
        As :func:`_solve_flexible`.
    cont : Continuation or None
        The continuation, when it ran.
    mesh : MeshReport or None
        The refinement, when it ran.
    """
    say = ctx.say
    fixed = not stage.free_time and T_min is not None and not _NESTED.get()
    first = ctx
    if fixed and warm_start is None and stage.duration < SAFE_FACTOR * T_min:
        first = dataclasses.replace(ctx, max_iter=min(ctx.max_iter, FAST_FIRST_ITERATIONS))
    out, pm, to_user, bounds = _solve_flexible(first, stage, rigid, T_min, warm_start)
    cont = None
    if not out.success and fixed and not robust:
        say(f"the plan did not converge ({out.status}, {out.iterations} iterations)")
        cont = continue_down(lambda T, w, it: _nested_plan(ctx, stage, duration=T,
                                                           warm_start=w, max_iter=it),
                             stage.duration, T_min, say)
        if cont.plan is not None:   # the asked move, from the continuation's last plan
            done = out.iterations
            out, pm, to_user, bounds = _solve_flexible(ctx, stage, rigid, T_min, cont.plan)
            out = dataclasses.replace(out, iterations=out.iterations + done)
    mesh = None
    if stage.mesh_tolerance is not None and out.success:
        out, stage, mesh = refine_mesh(out, pm, stage, bounds, max_iter=ctx.max_iter,
                                       progress=ctx.on_iteration, say=say)
    return out, pm, to_user, bounds, cont, mesh


def _solve_flexible(ctx, req, rigid, T_min, warm_start):
    """Transcribe and solve the flexible plan, from the rigid plan (or the warm start).

    Parameters
    ----------
    ctx : _Context
        The user's model, planning modes, iteration limit and callbacks.
    req : Request
        The validated request.
    rigid : Outcome
        The rigid twin's plan of the request.
    T_min : float or None
        The rigid-arm minimum time.
    warm_start : PlanResult or None
        An earlier plan of the same arm.

    Returns
    -------
    out : Outcome
    pm : FlexibleArmModel
        The planning model.
    to_user : ndarray (model.nq, pm.nq)
        Planning → user coordinates.
    bounds : Bounds
    """
    model, say = ctx.model, ctx.say
    T_guess = rigid.sol["T"]
    pm, to_user = planning_model(model, ctx.planning_modes, T_guess / req.intervals)
    check_grid_size(req, pm.nq, pm.n_joints)
    n_var = nlp_variables(req.intervals, req.degree, pm.nq, pm.n_joints)
    # the first stage line: every refusal (one stderr line on the command line) comes before
    bound = "" if T_min is None else f" (rigid-arm minimum time {T_min:.4g} s)"
    say(f"flexible plan: {req.intervals} intervals x degree {req.degree}, {pm.nq} planning "
        f"coordinates, {n_var:,} NLP variables{bound}")
    eq_s, eq_g = pm.static_equilibrium(req.start), pm.static_equilibrium(req.goal)
    # scales (which also normalise the objective's terms) always come from the rigid plan's
    # quasi-static guess, so that a warm start changes the initial point, not the problem
    guess, sc = flexible_guess(pm, rigid, req, T_guess)
    scales = flexible_scales(pm, guess, req, T_guess, eq_s)
    if warm_start is not None:
        T_w = _warm_duration(warm_start, req, T_guess, T_min)
        guess = flexible_guess(pm, rigid, req, T_w, warm_start, to_user)[0]
    st = flexible_settings(pm, req, rigid, T_guess, sc["tip_ref"])
    t_b = time.perf_counter()
    tr = Transcription(flexible_system(pm), scales, st)
    build = time.perf_counter() - t_b
    bounds = flexible_bounds(pm, req, eq_s, eq_g, T_guess, T_min)
    warm = None
    if warm_start is not None and warm_start.solver_outcome is not None \
            and warm_start.solver_outcome.transcription.layout.n == tr.layout.n:
        warm = warm_start.solver_outcome
    out = solve(tr, bounds, guess, warm=warm, progress=ctx.on_iteration, max_iter=ctx.max_iter,
                build_time=build)
    return out, pm, to_user, bounds


def _warm_duration(warm_start, req, T_guess, T_min):
    """Duration the warm start is mapped onto.

    Fixed duration: the warm plan is stretched to it; free time: it keeps its duration
    relative to the rigid bound (its own duration for the same arm and limits; stretching it
    to the rigid optimum started far from feasible).
    """
    if not req.free_time:
        return T_guess
    T_w = warm_start.duration
    if T_min is not None and warm_start.rigid_min_time:
        T_w *= T_min / warm_start.rigid_min_time
    return T_w


def _nested_plan(ctx, req, warm_start=None, max_iter=None, **changes):
    """plan() of the same move, limits, grid and weights (no verification, no baseline, no
    continuation inside), with ``changes`` (``duration=``), from ``warm_start`` and with
    IPOPT's limit ``max_iter`` (default the plan's); None when it raises."""
    limits = Limits(torque=req.torque_limit, torque_rate=req.torque_rate_limit,
                    angles=np.column_stack([req.angle_lower, req.angle_upper]),
                    deflection=req.deflection_limit)
    # on ctx.model as it is (its element counts already chosen), on the first mesh
    grid = Grid(intervals=req.intervals, degree=req.degree, scheme=req.scheme,
                planning_modes=ctx.planning_modes, elements=None)
    token = _NESTED.set(True)
    try:
        return plan(ctx.model, req.goal, start=req.start, limits=limits, grid=grid,
                    weights={k: v for k, v in ctx.weights.items() if k != "robust"},
                    verify=False, solver=Solver(max_iter=max_iter or ctx.max_iter,
                                                progress=ctx.forward, warm_start=warm_start),
                    **changes)
    except FlexarmError:
        return None
    finally:
        _NESTED.reset(token)
