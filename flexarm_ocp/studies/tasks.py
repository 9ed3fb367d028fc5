"""The study tasks as objects, and one case run by its task.

Each task is a :class:`Task`: its name, the options it takes, what it checks when a study
loads (:meth:`Task.check`), the data its cases share (:meth:`Task.prepare_shared`, e.g. the
sensitivity task's move, planned or read once), the relative cost of a case
(:meth:`Task.cost`) and how one case runs (:meth:`Task.run`).  :data:`REGISTRY` names them;
the study parser, the sweep and the engine go through it and know no task by name.  The
figures are the task's ``flexarm CMD --json`` summary
(:func:`flexarm_ocp.model.modes.modal_summary`, :meth:`SimulationResult.report`,
:meth:`PlanResult.summary`, :func:`flexarm_ocp.shaping.sensitivity.replay_on`), flattened to
one column per number (:func:`~.casework.flatten`).
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import time
import warnings

import numpy as np

from ..core import interrupt
from ..core.errors import FlexarmError, FlexarmWarning, ModelInputError
from ..core.options import Integrator, Limits, Verification
from ..core.validation import one_line
from ..model.modes import modal_summary
from . import options as opts
from .casework import (
    TIMINGS,
    WORKER_ENV,
    cached_model,
    case_arm,
    case_model,
    clean,
    flatten,
    nominal_arm,
    payload,
    raw_options,
)

__all__ = ["Task", "REGISTRY", "run_case", "cost_estimate", "plan_move", "TIMINGS",
           "WORKER_ENV", "payload", "flatten"]


class Task:
    """One study task (a ``flexarm`` command run over many cases).

    Attributes
    ----------
    name : str
        The task's name in a study file (``task = "plan"``).
    required : tuple of str
        Options a study must give (fixed or varied).
    arm_only : tuple of str or None
        None: any option may vary; else the task varies arm parameters and these options
        only (its move or its data is fixed).
    fixed : str
        What is fixed for an ``arm_only`` task, for the message (``"its move"``).
    """

    name = ""
    required = ()
    arm_only = None
    fixed = ""

    @property
    def options(self):
        """dict: option -> converter (the model options ``elements``, ``stiffening``,
        ``modes`` apply to every task besides)."""
        return opts.TASK_OPTIONS[self.name]

    def check(self, study, base, where):
        """Check what only this task needs, once the study is parsed (files, digests).

        Parameters
        ----------
        study : Study
            The parsed study (its options may be completed, e.g. files made absolute).
        base : str
            Folder of relative file names.
        where : str
            The study's name for messages.
        """

    def prepare_shared(self, study, out):
        """The plain data every case shares, made once before the cases run.

        Parameters
        ----------
        study : Study
            The study.
        out : str
            The results file (or a scratch file name): a file the hook writes goes beside it.

        Returns
        -------
        dict or None
            Sent to every case's :meth:`run` as ``shared``.
        """
        return None

    def cost(self, options):
        """The relative cost of a case beyond the model size (1 by default).

        Parameters
        ----------
        options : dict
            The case's options, as given.

        Returns
        -------
        float
        """
        return 1.0

    def run(self, case, options, shared):
        """Run one case.

        Parameters
        ----------
        case : dict
            The case's :func:`~.casework.payload`.
        options : dict
            Its options, converted.
        shared : dict or None
            What :meth:`prepare_shared` made.

        Returns
        -------
        (dict, bool, str)
            The summary, whether the computation succeeded, and its message otherwise.
        """
        raise NotImplementedError


class _ModesTask(Task):
    """``modes``: natural frequencies (``flexarm modes --json``)."""

    name = "modes"

    def run(self, case, options, shared):
        o = options
        model = case_model(case_arm(case), o)
        gravity = not o.get("no_gravity", False)
        res = model.modal_analysis(clamped=o.get("clamped", False), angles=o.get("at"),
                                   gravity=gravity)
        return modal_summary(model, res, o.get("count", 6), gravity=gravity), True, ""


class _SimulateTask(Task):
    """``simulate``: one simulation (``flexarm simulate --json``)."""

    name = "simulate"

    def cost(self, options):
        return float(options.get("t_final", 2.0))

    def run(self, case, options, shared):
        from ..simulation.driver import simulate  # loads the integrators: only for this task
        o = options
        model = case_model(case_arm(case), o)
        angles = np.zeros(model.n_joints) if o.get("theta0") is None else o["theta0"]
        x0 = np.zeros(model.nx)
        x0[model.joint_indices] = model.angles_to_q(angles)[model.joint_indices]
        torque = o.get("torque")
        res = simulate(model, o.get("t_final", 2.0), x0=x0, torque=torque,
                       output_dt=o.get("output_dt"),
                       solver=Integrator(method=o.get("method", "auto"), rtol=o.get("rtol"),
                                         compiled=o.get("compiled", "auto"),
                                         step_size=o.get("step_size")))
        return res.report(model, driven=torque is not None), res.success, res.message


#: the plan task's options that are plan settings (the rest: ``duration`` resolved here,
#: ``baseline`` a shaped move beside the plan)
_PLAN_SETTINGS = ("goal", "start", "torque_limit", "intervals", "mesh_tolerance", "degree",
                  "fixed_elements", "no_verify",
                  "uncertainty", "samples", "robust_measure", "residual_tolerance")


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
    from ..planning import plan  # the planner (IPOPT): only for the tasks that plan
    from ..planning.settings import plan_keywords  # as above: the flat settings -> plan()
    verify = not o.get("no_verify", False)
    free = o.get("free_time", False)
    T = o.get("duration", 1.0)
    if isinstance(T, str):   # "xF": F times the rigid twin's minimum time (bench_plan_grid)
        from ..planning import rigid_minimum_time  # as above
        goal = np.broadcast_to(np.asarray(o["goal"], float), (model.n_joints,))
        T = float(T[1:]) * rigid_minimum_time(
            model, goal, start=o.get("start"), limits=Limits(torque=o.get("torque_limit")))
    settings = {k: o.get(k) for k in _PLAN_SETTINGS}
    settings.update(duration=None if free else T, free_time=free)
    p = plan(model, **plan_keywords(settings))
    summary = p.summary()
    if o.get("baseline") and p.success:
        from ..shaping import shaped_move  # the shaping layer: only for a baseline
        shaped = shaped_move(model, o["goal"], start=o.get("start"), kind=o["baseline"],
                             duration=p.duration, limits=Limits(torque=o.get("torque_limit")),
                             verify=Verification(replay=verify, baseline=False))
        summary["baseline"] = shaped.summary()
    return p, summary


class _PlanTask(Task):
    """``plan``: one plan (``flexarm plan --json``), optionally with a shaped baseline."""

    name = "plan"
    required = ("goal",)

    def cost(self, options):
        n = options.get("intervals", "auto")
        return ((150.0 if n == "auto" else float(n)) * float(options.get("samples") or 1)
                * (3.0 if options.get("free_time") else 1.0))

    def run(self, case, options, shared):
        res, summary = plan_move(case_model(case_arm(case), options), options)
        return summary, res.success, res.message


@functools.lru_cache(maxsize=2)
def _nominal_move(arm_json, stiffening, modes, digest, move_bytes):
    """The move on the nominal model and its first mode's frequency, once per worker."""
    from ..shaping.moves import vibration_modes  # the shaping layer: only for this task
    from ..shaping.sensitivity import move_from_profile  # as above
    model = cached_model(arm_json, stiffening, modes)
    data = json.loads(move_bytes)
    move = move_from_profile(model, data["t"], data["theta"], data["tau"], data["label"])
    return move, vibration_modes(model, move.request.goal, 1)[0][0]


class _SensitivityTask(Task):
    """``sensitivity``: one move (a CSV, or planned once on the nominal arm) replayed on every
    case's arm (``flexarm sensitivity``)."""

    name = "sensitivity"
    arm_only = ()
    fixed = "its move"

    def check(self, study, base, where):
        o = study.options
        if ("move" in o) == ("plan" in o):
            raise ModelInputError(f"study {where}: task sensitivity needs exactly one of option "
                                  "move (a move's CSV, e.g. a plan.csv) or plan (a table of "
                                  "plan options: the study plans the nominal move once)")
        if "move" in o:
            path = o["move"] if os.path.isabs(o["move"]) else os.path.join(base, o["move"])
            if not os.path.isfile(path):
                raise ModelInputError(f"study {where}: option move = {o['move']!r}: file "
                                      f"{path!r} does not exist")
            o["move"] = path
            with open(path, "rb") as f:
                study.move_digest = hashlib.sha256(f.read()).hexdigest()[:16]
        else:   # the move is planned from these options: they identify it
            text = json.dumps(o["plan"], sort_keys=True)
            study.move_digest = "plan:" + hashlib.sha256(text.encode()).hexdigest()[:16]

    def prepare_shared(self, study, out):
        # the move as plain data: read from its CSV, or planned once on the nominal arm and
        # written to <out>.move.csv
        from ..io.trajectory_csv import read_columns  # numpy-backed CSV reading: this task
        from ..shaping.sensitivity import move_from_csv  # checks the move like the command
        o = study.options
        model = case_model(nominal_arm(study.arm, o), o)
        if "plan" in o:
            p, _ = plan_move(model, o["plan"])
            if not p.success:
                raise FlexarmError(f"study {study.source}: the nominal move (option plan) "
                                   f"could not be planned: {p.message}")
            path = os.path.splitext(out)[0] + ".move.csv"
            p.to_csv(path)
        else:
            path = o["move"]
        move_from_csv(model, path)   # the same checks as 'flexarm sensitivity'
        n = model.n_joints
        names = (["t"] + [f"theta{i}" for i in range(1, n + 1)]
                 + [f"tau{i}" for i in range(1, n + 1)])
        cols = read_columns(path, names, what=f"move {path!r}", min_rows=2)
        rows = range(cols["t"].size)
        data = {"t": cols["t"].tolist(), "label": str(o.get("move", path)),
                "theta": [[float(cols[f"theta{i}"][k]) for i in range(1, n + 1)] for k in rows],
                "tau": [[float(cols[f"tau{i}"][k]) for i in range(1, n + 1)] for k in rows]}
        return {"digest": study.move_digest, "json": json.dumps(data)}

    def run(self, case, options, shared):
        from ..shaping.sensitivity import replay_on  # the shaping layer: only for this task
        o = options
        nominal = nominal_arm(case["arm"], o)
        stiffening = True if o.get("stiffening") is None else o["stiffening"]
        move, w_nom = _nominal_move(json.dumps(nominal.to_dict(), sort_keys=True), stiffening,
                                    o.get("modes"), shared["digest"], shared["json"])
        one = replay_on(move, case_arm(case), w_nom)
        return {k: clean(v) for k, v in one.items()}, not one["message"], one["message"]


class _LQRTask(Task):
    """``lqr``: an LQR design and its optional closed-loop check (``flexarm lqr --json``)."""

    name = "lqr"

    def cost(self, options):
        return float(options["simulate"]) if options.get("simulate") else 1.0

    def run(self, case, options, shared):
        from ..control.lqr_report import (  # python-control:
            closed_loop_check,
            lqr_design,
            lqr_summary,  # only this task
        )
        o = options
        arm = case_arm(case)
        model = case_model(arm, o)
        period = o.get("control_period", 1e-3) if "control_period" in o else 1e-3
        eq, res = lqr_design(model, o.get("at"), period,
                             angle_tolerance=o.get("angle_tolerance"),
                             tip_tolerance=o.get("tip_tolerance"),
                             q_weights=o.get("q_weights"), r=o.get("r"))
        summary = lqr_summary(arm, model, eq, res, period)
        if o.get("simulate") is None:
            return summary, True, ""
        _, report = closed_loop_check(model, eq, res, o["simulate"],
                                      o.get("offset", math.radians(10)), period)
        summary.update(report)
        return summary, "message" not in report, report.get("message", "")


class _IdentifyTask(Task):
    """``identify``: a fit to fixed measured data from every case's arm (``flexarm identify
    --json``, one column per parameter besides)."""

    name = "identify"
    required = ("data", "fit")
    arm_only = ("elements",)
    fixed = "its data"

    def check(self, study, base, where):
        paths, digest = [], hashlib.sha256()
        for name in study.options["data"]:
            path = name if os.path.isabs(name) else os.path.join(base, name)
            if not os.path.isfile(path):
                raise ModelInputError(f"study {where}: option data = {name!r}: file {path!r} "
                                      "does not exist")
            paths.append(path)
            with open(path, "rb") as f:
                digest.update(f.read())
        study.options["data"] = paths
        study.move_digest = digest.hexdigest()[:16]

    def run(self, case, options, shared):
        from ..identification.dynamics import identification_model  # the fitter: only for
        from ..identification.identify import identify  # this task
        o = options
        stiffening = True if o.get("stiffening") is None else o["stiffening"]
        modes = 3 if o.get("modes") is None else o["modes"]   # the fit's default basis
        res = identify(identification_model(case_arm(case), stiffening, modes),
                       list(o["data"]), fit=o["fit"], signals=o.get("signals"))
        summary = res.summary()
        # one column per fitted parameter besides the command line's list of rows
        summary["estimate"] = {r["path"]: r["estimate"] for r in summary["parameters"]}
        summary["standard_error"] = {r["path"]: r["standard_error"]
                                     for r in summary["parameters"]}
        return summary, res.success, "" if res.success else f"IPOPT: {res.status}"


#: task name -> Task, in the order the documentation lists them
REGISTRY = {t.name: t for t in (_ModesTask(), _SimulateTask(), _PlanTask(), _LQRTask(),
                                _SensitivityTask(), _IdentifyTask())}


def cost_estimate(p) -> float:
    """A relative cost of a case, to run the longest cases first (shorter tail on a cluster).

    Solve and integration costs grow with the square of the coordinates and linearly with the
    intervals, the simulated time and the robust instances (:meth:`Task.cost`); the constant
    does not matter, only the order.

    Parameters
    ----------
    p : dict
        A :func:`~.casework.payload`.

    Returns
    -------
    float
    """
    o = raw_options(p)
    links = p["arm"].get("links", [{}])
    elements = o.get("elements")
    per_link = [2 * (o["modes"] if o.get("modes") else elements or link.get("elements", 4))
                for link in links]
    n = sum(per_link) + len(links)
    return float(n * n * len(links) * REGISTRY[p["task"]].cost(o))


def run_case(p, shared=None) -> dict:
    """Run one case and return its row (never raises for a failure of the case).

    Parameters
    ----------
    p : dict
        A :func:`~.casework.payload`.
    shared : dict, optional
        What the task's :meth:`Task.prepare_shared` made (the sensitivity task's move).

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
            summary, ok, message = REGISTRY[p["task"]].run(p, o, shared)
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
