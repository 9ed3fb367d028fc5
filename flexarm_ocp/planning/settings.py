"""Flat plan settings (the command line's and a study file's vocabulary) → ``plan()``'s options.

``flexarm plan`` and the studies' ``plan`` task both describe a request as flat keys
(``torque_limit``, ``intervals``, ``uncertainty``, ``no_verify``, …); this module is the one
place that turns them into the option objects of :func:`flexarm_ocp.planning.plan`.
"""
from __future__ import annotations

import warnings

import numpy as np

from ..core.legacy import user_stacklevel
from ..core.options import FreeTime, Grid, Limits, Robustness, Solver, Verification
from ..core.progress import takes_one_event
from .request import PlanInputError

__all__ = ["PLAN_SETTINGS", "plan_keywords", "translate_legacy_plan", "verification_of",
           "robustness_of", "old_iteration_callback"]

#: the flat keys understood, with their meaning (a study file's ``[options]`` of a plan task)
PLAN_SETTINGS = {
    "goal": "goal joint angles (rad)",
    "start": "start joint angles (rad)",
    "duration": "duration (s); the first guess with free time",
    "free_time": "optimise the duration (minimum time)",
    "torque_limit": "|τ| bound (N m), one or one per joint",
    "torque_rate_limit": "|τ̇| bound (N m/s)",
    "angle_limits": "one (lower, upper) row per joint (rad)",
    "deflection_limit": "bound on each link's tip deflection from its base tangent (m; inf: "
                        "none; default 10 % of the link's length)",
    "intervals": "collocation intervals: 'auto' (refined mesh) or a number of equal ones",
    "mesh_tolerance": "with intervals 'auto': bound on each interval's local error at the tip "
                      "(m)",
    "degree": "collocation points per interval",
    "fixed_elements": "plan on exactly the model's element counts (default: raised until the "
                      "in-band clamped frequencies converge)",
    "planning_modes": "elastic modes kept in the planning model",
    "no_verify": "skip the replay and the rigid baseline",
    "uncertainty": "robust plan: {parameter path: (low, high)}",
    "samples": "robust plan: model instances",
    "robust_measure": "robust plan: 'worst' or 'mean'",
    "residual_tolerance": "robust plan: bound on each instance's residual vibration (m)",
    "refine": "robust plan: rounds of instance refinement",
    "max_iter": "IPOPT iteration limit",
}


def plan_keywords(settings, *, progress=None):
    """The keywords of :func:`~flexarm_ocp.planning.plan` for flat settings.

    Parameters
    ----------
    settings : dict
        Keys of :data:`PLAN_SETTINGS` (absent or None: the planner's default).  ``goal`` is
        required.
    progress : callable, optional
        ``progress(event)`` for the solver.

    Returns
    -------
    dict
        ``goal``, ``start``, ``duration`` (a number, or a :class:`FreeTime`), ``limits``,
        ``grid``, ``robust``, ``verify`` and ``solver``, ready for ``plan(model, **kw)``.

    Raises
    ------
    PlanInputError
        For an unknown key, or a robust-plan key without ``uncertainty``.
    """
    s = {k: v for k, v in settings.items() if v is not None}
    unknown = sorted(set(s) - set(PLAN_SETTINGS))
    if unknown:
        raise PlanInputError(f"unknown plan setting {unknown[0]!r}; known: "
                             + ", ".join(PLAN_SETTINGS))
    lone = [k for k in ("samples", "robust_measure", "residual_tolerance", "refine") if k in s]
    if lone and not s.get("uncertainty"):
        raise PlanInputError(f"{lone[0]} is a robust-plan setting: it needs an uncertainty box "
                             "(uncertainty; CLI --robust PATH=LO:HI)")
    free = bool(s.get("free_time", False))
    duration = s.get("duration")
    grid = Grid(**{k: s[k] for k in ("intervals", "degree") if k in s},
                **({"tolerance": s["mesh_tolerance"]} if "mesh_tolerance" in s else {}),
                **({"elements": None} if s.get("fixed_elements") else {}),
                **({"planning_modes": s["planning_modes"]} if "planning_modes" in s else {}))
    limits = Limits(torque=s.get("torque_limit"), torque_rate=s.get("torque_rate_limit"),
                    angles=s.get("angle_limits"), deflection=s.get("deflection_limit"))
    robust = None
    if s.get("uncertainty"):
        robust = Robustness(uncertainty=dict(s["uncertainty"]), samples=s.get("samples"),
                            measure=s.get("robust_measure", "worst"),
                            residual_tolerance=s.get("residual_tolerance"),
                            refine=s.get("refine", 3))
    check = not s.get("no_verify", False)
    return {"goal": s["goal"], "start": s.get("start"),
            "duration": FreeTime(duration) if free else duration,
            "limits": limits, "grid": grid, "robust": robust,
            "verify": Verification(replay=check, baseline=check),
            "solver": Solver(max_iter=s.get("max_iter"), progress=progress)}


#: ``plan``'s keywords of the earlier release (each still works, with a DeprecationWarning)
LEGACY_PLAN_KEYWORDS = ("free_time", "torque_limit", "torque_rate_limit", "angle_limits",
                        "intervals", "degree", "scheme", "plan_modes", "warm_start", "baseline",
                        "progress", "max_iter", "replay_hold", "stages", "uncertainty",
                        "samples", "residual_tolerance", "refine")
#: their old order after (model, goal), for calls that passed them by position
LEGACY_PLAN_POSITIONAL = ("start", "duration", "free_time", "torque_limit", "torque_rate_limit",
                          "angle_limits", "intervals", "degree", "scheme", "weights",
                          "warm_start", "verify", "baseline", "progress", "max_iter",
                          "replay_hold", "plan_modes", "stages", "uncertainty", "samples",
                          "robust", "residual_tolerance", "refine")


def _merge(new, key, cls, values):
    """``new[key]`` with the old values merged into its option object (refusing both)."""
    values = {k: v for k, v in values.items() if v is not None}
    if not values:
        return
    current = new.get(key)
    if current is not None and not isinstance(current, (bool, str)):
        raise PlanInputError(f"{', '.join(values)} (deprecated) and {key}= were both given: "
                             f"give {key}= only")
    if key == "verify":
        values.setdefault("replay", True if current is None else bool(current))
    new[key] = cls(**values)


def _old_callbacks(iterations, stages):
    """One ``progress(event)`` calling the earlier release's ``progress(iteration, objective,
    violation)`` and ``stages(message)`` (None when neither was given)."""
    if iterations is None and stages is None:
        return None
    if stages is None and takes_one_event(iterations):
        return iterations            # a progress(event) under the old keyword's name

    def progress(event):
        if event.kind == "iteration" and iterations is not None:
            iterations(event.iteration, event.objective, event.violation)
        elif event.kind == "stage" and stages is not None:
            stages(event.message)
    return progress


def translate_legacy_plan(old, new):
    """The current ``plan`` keywords for a call with keywords of the earlier release.

    Parameters
    ----------
    old : dict
        The old keywords given (:data:`LEGACY_PLAN_KEYWORDS`).
    new : dict
        The current keywords given.

    Returns
    -------
    dict
        The current keywords (``duration`` a :class:`FreeTime` for ``free_time=True``,
        ``limits``, ``grid``, ``robust``, ``verify``, ``solver`` from the old values).

    Raises
    ------
    PlanInputError
        When an old keyword and its replacement are both given.
    """
    new = dict(new)
    if old.get("free_time"):
        if isinstance(new.get("duration"), FreeTime):
            raise PlanInputError("free_time (deprecated) and duration=FreeTime() were both "
                                 "given: give duration=FreeTime(guess) only")
        new["duration"] = FreeTime(new.get("duration"))
    _merge(new, "limits", Limits, {"torque": old.get("torque_limit"),
                                   "torque_rate": old.get("torque_rate_limit"),
                                   "angles": old.get("angle_limits")})
    _merge(new, "grid", Grid, {"intervals": old.get("intervals"), "degree": old.get("degree"),
                               "scheme": old.get("scheme"),
                               "planning_modes": old.get("plan_modes")})
    _merge(new, "verify", Verification, {"baseline": old.get("baseline"),
                                         "hold": old.get("replay_hold")})
    _merge(new, "solver", Solver, {"max_iter": old.get("max_iter"),
                                   "warm_start": old.get("warm_start"),
                                   "progress": _old_callbacks(old.get("progress"),
                                                              old.get("stages"))})
    if old.get("uncertainty") is not None:
        measure = new.get("robust")
        if measure is not None and not isinstance(measure, str):
            raise PlanInputError("uncertainty (deprecated) and robust=Robustness(...) were both "
                                 "given: give robust= only")
        new["robust"] = Robustness(uncertainty=old["uncertainty"],
                                   samples=old.get("samples"),
                                   measure="worst" if measure is None else measure,
                                   residual_tolerance=old.get("residual_tolerance"),
                                   refine=3 if old.get("refine") is None else old["refine"])
    return new


def verification_of(verify):
    """``plan``'s ``verify=`` as a Verification.

    Parameters
    ----------
    verify : bool or Verification
        True/False: replay and baseline, or neither.

    Returns
    -------
    Verification

    Raises
    ------
    PlanInputError
        For another value.
    """
    if isinstance(verify, Verification):
        return verify
    if isinstance(verify, (bool, np.bool_)):
        return Verification(replay=bool(verify), baseline=bool(verify))
    raise PlanInputError(f"verify = {verify!r} is not allowed: give True, False or a "
                         "Verification(replay, baseline, hold)")


def robustness_of(robust):
    """``plan``'s ``robust=`` as a Robustness or None.

    Parameters
    ----------
    robust : Robustness, str or None
        The earlier release's "worst"/"mean" without an uncertainty box meant nothing: it is
        deprecated and ignored.

    Returns
    -------
    Robustness or None

    Raises
    ------
    PlanInputError
        For another value.
    """
    if robust is None or isinstance(robust, Robustness):
        return robust
    if isinstance(robust, str):
        warnings.warn(f"robust={robust!r} without an uncertainty box has no effect and is "
                      "deprecated: pass robust=Robustness(uncertainty, measure=...)",
                      DeprecationWarning, stacklevel=user_stacklevel())
        return None
    raise PlanInputError(f"robust = {robust!r} is not allowed: give a Robustness(uncertainty, "
                         "...)")


def old_iteration_callback(fn, event):
    """Call the earlier release's ``progress(iteration, objective, violation)`` with an event.

    Parameters
    ----------
    fn : callable
        The old callback.
    event : Progress
        The report; only "iteration" reports reach ``fn``.
    """
    if event.kind == "iteration":
        fn(event.iteration, event.objective, event.violation)
