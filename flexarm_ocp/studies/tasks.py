"""One case of a study task: build (or reuse) the model, run the task, return its summary row.

A case travels as plain data (:func:`payload`: the arm as a dict, the options, the inputs), so a
Dask worker on another machine can run it; the worker builds the model of an arm once and keeps
it (:func:`cached_model`, an LRU cache per process), so cases that vary only task options
(duration, goal) reuse it.  The figures are the task's ``flexarm CMD --json`` summary
(:func:`flexarm_ocp.model.modes.modal_summary`, :meth:`SimulationResult.report`,
:meth:`PlanResult.summary`, :func:`flexarm_ocp.shaping.sensitivity.replay_on`), flattened to
one column per number (:func:`flatten`).
"""
from __future__ import annotations

import functools
import json
import math
import time
import warnings

import numpy as np

from ..core import interrupt
from ..core.errors import FlexarmError, FlexarmWarning
from ..core.validation import one_line
from ..model.arm import Arm
from ..model.lagrangian import FlexibleArmModel
from ..model.modes import modal_summary
from ..model.parameters import set_parameter
from . import options as opts

#: columns that hold timings: they differ from run to run (not compared between engines)
#: (``seconds``: the identify task's fit time)
TIMINGS = ("case_time_s", "wall_time_s", "build_time_s", "solve_time_s", "seconds")
#: the environment of a worker: one thread for IPOPT's linear solver and BLAS
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def payload(study, case, parameters):
    """The plain data of one case (what is sent to a worker).

    Parameters
    ----------
    study : Study
        The study.
    case : Case
        The case.
    parameters : set of str
        Which varied quantities are arm parameters.

    Returns
    -------
    dict
    """
    arm = study.arms[case.inputs["arm"]] if "arm" in case.inputs else study.arm
    return {"task": study.task, "arm": arm, "options": study.options,
            "inputs": case.inputs, "parameters": sorted(k for k in case.inputs if k in parameters),
            "index": case.index, "key": case.key}


def _raw_options(p):
    """The case's options: the fixed ones and its varied options (as given, unconverted)."""
    return {**p["options"], **{k: v for k, v in p["inputs"].items()
                               if k not in p["parameters"] and k != "arm"}}


def cost_estimate(p) -> float:
    """A relative cost of a case, to run the longest cases first (shorter tail on a cluster).

    Solve and integration costs grow with the square of the coordinates and linearly with the
    intervals, the simulated time and the robust instances; the constant does not matter, only
    the order.

    Parameters
    ----------
    p : dict
        A :func:`payload`.

    Returns
    -------
    float
    """
    o = _raw_options(p)
    links = p["arm"].get("links", [{}])
    elements = o.get("elements")
    per_link = [2 * (o["modes"] if o.get("modes") else elements or link.get("elements", 4))
                for link in links]
    n = sum(per_link) + len(links)
    weight = n * n * len(links)
    if p["task"] == "plan":
        weight *= float(o.get("intervals", 100)) * float(o.get("samples") or 1)
        weight *= 3.0 if o.get("free_time") else 1.0
    elif p["task"] == "simulate":
        weight *= float(o.get("t_final", 2.0))
    elif p["task"] == "lqr" and o.get("simulate"):
        weight *= float(o["simulate"])
    return float(weight)


@functools.lru_cache(maxsize=8)
def cached_model(arm_json, stiffening, modes):
    """The model of an arm, built once per worker process.

    Parameters
    ----------
    arm_json : str
        The arm (``Arm.to_dict()``) as sorted JSON: the cache key.
    stiffening : bool or str
        ``geometric_stiffening`` of the model.
    modes : int or None
        Modal reduction.

    Returns
    -------
    FlexibleArmModel
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FlexarmWarning)   # e.g. the stiffening note: a choice
        return FlexibleArmModel(Arm.from_dict(json.loads(arm_json)),
                                geometric_stiffening=stiffening, modes=modes)


def case_arm(p) -> Arm:
    """The arm of a case: the nominal arm, its elements, then its varied parameters.

    Parameters
    ----------
    p : dict
        A :func:`payload` (or any dict with ``arm``, ``options``, ``inputs``, ``parameters``).

    Returns
    -------
    Arm
    """
    o = _raw_options(p)
    arm = Arm.from_dict(p["arm"])
    if o.get("elements") is not None:
        arm = arm.with_elements(opts.convert(p["task"], "elements", o["elements"]))
    for path in p["parameters"]:
        arm = set_parameter(arm, path, p["inputs"][path])
    return arm


def _model(arm, o):
    stiffening = True if o.get("stiffening") is None else o["stiffening"]
    return cached_model(json.dumps(arm.to_dict(), sort_keys=True), stiffening, o.get("modes"))


def run_case(p, shared=None) -> dict:
    """Run one case and return its row (never raises for a failure of the case).

    Parameters
    ----------
    p : dict
        A :func:`payload`.
    shared : dict, optional
        Data every case of the study shares (the sensitivity task's move: ``t``, ``theta``,
        ``tau`` arrays).

    Returns
    -------
    dict
        ``case``, ``case_key``, ``case_status`` (``ok``, ``failed``: the computation ran and did
        not succeed, ``error``: the case could not run), the inputs, the figures,
        ``case_time_s`` and ``case_error`` (the message of a failed case, else None).
    """
    t0 = time.perf_counter()
    status, error, figures = "ok", None, {}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FlexarmWarning)
            o = dict(p["options"])
            for k, v in p["inputs"].items():
                if k not in p["parameters"] and k != "arm":
                    o[k] = opts.convert(p["task"], k, v)
            summary, ok, message = RUNNERS[p["task"]](p, o, shared)
        figures = flatten(summary)
        if not ok:
            status, error = "failed", one_line(message or "the computation failed")
    except (KeyboardInterrupt, SystemExit):
        raise
    except FlexarmError as exc:
        status, error = "error", one_line(exc)
    except Exception as exc:   # one case's internal failure must not stop the study
        status, error = "error", one_line(f"{type(exc).__name__}: {exc}")[:500]
    interrupt.check()   # a Ctrl-C swallowed by CasADi: the row must not be recorded
    row = {"case": p["index"], "case_key": p["key"], "case_status": status, **p["inputs"]}
    for k, v in figures.items():
        row[f"result.{k}" if k in row else k] = v
    row["case_time_s"] = time.perf_counter() - t0
    row["case_error"] = error
    return row


def flatten(obj, prefix="") -> dict:
    """A summary as one value per column: ``a.b`` for nested dicts, ``a[i]`` for lists of
    numbers, JSON text for deeper lists; non-finite numbers as None.

    Parameters
    ----------
    obj : dict
        A JSON-ready summary.
    prefix : str, optional
        Prefix of the keys (for recursion).

    Returns
    -------
    dict
    """
    out = {}
    for k, v in obj.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        elif isinstance(v, (list, tuple)) and all(_scalar(e) for e in v):
            for i, e in enumerate(v):
                out[f"{name}[{i}]"] = _clean(e)
        elif isinstance(v, (list, tuple)):
            out[name] = json.dumps(v)
        else:
            out[name] = _clean(v)
    return out


def _scalar(v):
    return v is None or isinstance(v, (bool, int, float, str, np.floating, np.integer))


def _clean(v):
    if isinstance(v, (np.floating, np.integer)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


# --------------------------------------------------------------------------------- tasks
def _modes(p, o, shared):
    model = _model(case_arm(p), o)
    gravity = not o.get("no_gravity", False)
    res = model.modal_analysis(clamped=o.get("clamped", False), angles=o.get("at"),
                               gravity=gravity)
    return modal_summary(model, res, o.get("count", 6), gravity=gravity), True, ""


def _simulate(p, o, shared):
    from ..simulation.driver import simulate   # loads the integrators: only for this task
    model = _model(case_arm(p), o)
    angles = np.zeros(model.n_joints) if o.get("theta0") is None else o["theta0"]
    x0 = np.zeros(model.nx)
    x0[model.joint_indices] = model.angles_to_q(angles)[model.joint_indices]
    torque = o.get("torque")
    res = simulate(model, o.get("t_final", 2.0), x0=x0, torque=torque,
                   output_dt=o.get("output_dt"), method=o.get("method", "auto"),
                   rtol=o.get("rtol"), compiled=o.get("compiled", "auto"),
                   step_size=o.get("step_size"))
    return res.report(model, driven=torque is not None), res.success, res.message


def plan_move(model, o):
    """Plan as ``flexarm plan`` does, with its options (and ``--baseline``).

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    o : dict
        Checked plan options.

    Returns
    -------
    (PlanResult, dict)
        The plan and its summary (with ``baseline`` when asked for and the plan succeeded).
    """
    from ..planning import plan   # the planner (IPOPT): only for the tasks that plan
    verify = not o.get("no_verify", False)
    free = o.get("free_time", False)
    T = o.get("duration", 1.0)
    if isinstance(T, str):   # "xF": F times the rigid twin's minimum time (bench_plan_grid)
        from ..planning import rigid_minimum_time   # as above
        goal = np.broadcast_to(np.asarray(o["goal"], float), (model.n_joints,))
        T = float(T[1:]) * rigid_minimum_time(model, goal, start=o.get("start"),
                                              torque_limit=o.get("torque_limit"))
    p = plan(model, goal=o["goal"], start=o.get("start"),
             duration=None if free else T, free_time=free,
             torque_limit=o.get("torque_limit"), intervals=o.get("intervals", 100),
             degree=o.get("degree", 3), verify=verify, baseline=verify,
             uncertainty=o.get("robust"), samples=o.get("samples"),
             robust=o.get("robust_mode", "worst"),
             residual_tolerance=o.get("residual_tolerance"))
    summary = p.summary()
    if o.get("baseline") and p.success:
        from ..shaping import shaped_move   # the shaping layer: only for a baseline
        shaped = shaped_move(model, o["goal"], start=o.get("start"), kind=o["baseline"],
                             duration=p.duration, torque_limit=o.get("torque_limit"),
                             verify=verify, baseline=False)
        summary["baseline"] = shaped.summary()
    return p, summary


def _plan(p, o, shared):
    res, summary = plan_move(_model(case_arm(p), o), o)
    return summary, res.success, res.message


@functools.lru_cache(maxsize=2)
def _nominal_move(arm_json, stiffening, modes, digest, move_bytes):
    """The move on the nominal model and its first mode's frequency, once per worker."""
    from ..shaping.moves import vibration_modes   # the shaping layer: only for this task
    from ..shaping.sensitivity import move_from_profile   # as above
    model = cached_model(arm_json, stiffening, modes)
    data = json.loads(move_bytes)
    move = move_from_profile(model, data["t"], data["theta"], data["tau"], data["label"])
    return move, vibration_modes(model, move.request.goal, 1)[0][0]


def _sensitivity(p, o, shared):
    from ..shaping.sensitivity import replay_on   # the shaping layer: only for this task
    nominal = Arm.from_dict(p["arm"])
    if o.get("elements") is not None:
        nominal = nominal.with_elements(o["elements"])
    stiffening = True if o.get("stiffening") is None else o["stiffening"]
    move, w_nom = _nominal_move(json.dumps(nominal.to_dict(), sort_keys=True), stiffening,
                                o.get("modes"), shared["digest"], shared["json"])
    one = replay_on(move, case_arm(p), w_nom)
    return {k: _clean(v) for k, v in one.items()}, not one["message"], one["message"]


def _lqr(p, o, shared):
    from ..control.lqr_report import (closed_loop_check, lqr_design,   # python-control:
                                      lqr_summary)                     # only for this task
    arm = case_arm(p)
    model = _model(arm, o)
    period = o.get("control_period", 1e-3) if "control_period" in o else 1e-3
    eq, res = lqr_design(model, o.get("at"), period, angle_tolerance=o.get("angle_tolerance"),
                         tip_tolerance=o.get("tip_tolerance"), q_weights=o.get("q_weights"),
                         r=o.get("r"))
    summary = lqr_summary(arm, model, eq, res, period)
    if o.get("simulate") is None:
        return summary, True, ""
    _, report = closed_loop_check(model, eq, res, o["simulate"],
                                  o.get("offset", math.radians(10)), period)
    summary.update(report)
    return summary, "message" not in report, report.get("message", "")


def _identify(p, o, shared):
    from ..identification.identify import identify   # the fitter: only for this task
    model_options = {k: o[k] for k in ("stiffening", "modes") if o.get(k) is not None}
    res = identify(case_arm(p), list(o["data"]), o["fit"], signals=o.get("signals"),
                   **model_options)
    summary = res.summary()
    # one column per fitted parameter besides the command line's list of rows
    summary["estimate"] = {r["path"]: r["estimate"] for r in summary["parameters"]}
    summary["standard_error"] = {r["path"]: r["standard_error"] for r in summary["parameters"]}
    return summary, res.success, "" if res.success else f"IPOPT: {res.status}"


#: task -> runner(payload, options, shared) -> (summary, success, message)
RUNNERS = {"modes": _modes, "simulate": _simulate, "plan": _plan, "lqr": _lqr,
           "sensitivity": _sensitivity, "identify": _identify}
