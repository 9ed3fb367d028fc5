"""The options each study task accepts, with the command line's names and value forms.

A study file gives a task's options as ``flexarm CMD`` takes them (``goal = "90deg"``,
``duration = 1.0``, ``no_verify = true``; a hyphen may replace an underscore).  Each option has a
converter that checks one value and returns it in the form the library takes (angles in
radians), raising :class:`~flexarm_ocp.core.errors.ModelInputError` with one line naming the
option and what is allowed.  The converters are pure Python: a study is checked before any
model is built.
"""
from __future__ import annotations

import math
import numbers

from ..core.errors import ModelInputError

#: the integrators of the ``simulate`` task (the keys of simulation.integrators.registry.METHODS)
METHODS = ("adams", "cvodes", "idas", "radau", "radau5", "rk4", "rosenbrock")


def _bad(name, value, allowed):
    text = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
    return ModelInputError(f"option {name} = {text} is not allowed: {allowed}")


def _number(value):
    """A float from a number or numeric text; None if it is neither."""
    if isinstance(value, bool):
        return None
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value.strip())
        except ValueError:
            return None
    return None


def angle(name, value):
    """One angle: a number in radians or text with a ``deg`` / ``rad`` suffix (``"90deg"``).

    Parameters
    ----------
    name : str
        Option name for the message.
    value : float or str
        The angle.

    Returns
    -------
    float
        Radians.
    """
    scale, text = 1.0, value
    if isinstance(value, str):
        text = value.strip().lower().replace(" ", "")
        for suffix, factor in (("deg", math.pi / 180), ("°", math.pi / 180), ("rad", 1.0)):
            if text.endswith(suffix):
                text, scale = text[: -len(suffix)], factor
                break
    v = _number(text)
    if v is None or not math.isfinite(v):
        raise _bad(name, value, "give a finite angle in radians or with a 'deg' suffix, "
                   "e.g. 1.57 or \"90deg\"")
    return v * scale


def angles(name, value):
    """Joint angles: one angle, a list of them, or comma-separated text (``"90deg,-30deg"``).

    Parameters
    ----------
    name : str
        Option name for the message.
    value : float, str or list
        The angles.

    Returns
    -------
    list of float
        Radians.
    """
    parts = value.split(",") if isinstance(value, str) else value
    if not isinstance(parts, (list, tuple)):
        parts = [parts]
    if not parts:
        raise _bad(name, value, "give one angle per joint, e.g. \"90deg\" or \"90deg,-30deg\"")
    return [angle(name, p) for p in parts]


def positive(name, value):
    """A finite number > 0.

    Parameters
    ----------
    name : str
        Option name for the message.
    value : float or str
        The number.

    Returns
    -------
    float
    """
    v = _number(value)
    if v is None or not math.isfinite(v) or v <= 0:
        raise _bad(name, value, "give a finite number > 0")
    return v


def count(name, value):
    """An integer >= 1.

    Parameters
    ----------
    name : str
        Option name for the message.
    value : int
        The count (a float with an integer value is accepted: ranges give floats).

    Returns
    -------
    int
    """
    v = _number(value)
    if v is None or not math.isfinite(v) or v != int(v) or v < 1:
        raise _bad(name, value, "give an integer >= 1")
    return int(v)


def flag(name, value):
    """A boolean (``true`` / ``false``).

    Parameters
    ----------
    name : str
        Option name for the message.
    value : bool
        The flag.

    Returns
    -------
    bool
    """
    if not isinstance(value, bool):
        raise _bad(name, value, "give true or false")
    return value


def numbers_list(name, value, minimum=None, allow_inf=False):
    """One number or a list of them (one per joint); finite unless ``allow_inf``.

    Parameters
    ----------
    name : str
        Option name for the message.
    value : float, str or list
        The numbers (text may be comma-separated).
    minimum : float, optional
        Exclusive lower bound.
    allow_inf : bool, optional
        Accept ``inf`` ("no limit").

    Returns
    -------
    list of float
    """
    parts = value.split(",") if isinstance(value, str) else value
    parts = parts if isinstance(parts, (list, tuple)) else [parts]
    vals = [_number(p) for p in parts]
    if not vals or any(v is None or math.isnan(v) or (math.isinf(v) and not allow_inf)
                       or (minimum is not None and v <= minimum) for v in vals):
        what = ("numbers" if allow_inf else "finite numbers") + (
            "" if minimum is None else f" > {minimum:g}")
        raise _bad(name, value, f"give {what}: one, or one per joint")
    return vals


def stiffening(name, value):
    """The model's stiffening: true (default), false, ``"exact"`` or ``"second-order"``.

    Parameters
    ----------
    name : str
        Option name for the message.
    value : bool or str
        The choice.

    Returns
    -------
    bool or str
    """
    if isinstance(value, bool) or value in ("exact", "second-order"):
        return value
    raise _bad(name, value, "give true, false, \"exact\" or \"second-order\"")


def choice(allowed):
    """A converter accepting one of ``allowed`` (strings).

    Parameters
    ----------
    allowed : sequence of str
        The choices.

    Returns
    -------
    callable
        ``convert(name, value) -> str``.
    """
    def convert(name, value):
        if value not in allowed:
            raise _bad(name, value, "give one of " + ", ".join(allowed))
        return value
    return convert


def text(name, value):
    """A non-empty string (e.g. a file name).

    Parameters
    ----------
    name : str
        Option name for the message.
    value : str
        The text.

    Returns
    -------
    str
    """
    if not isinstance(value, str) or not value.strip():
        raise _bad(name, value, "give a non-empty string")
    return value


def duration(name, value):
    """A duration in s (> 0), or ``"xF"``: F times the rigid minimum time of the move.

    Parameters
    ----------
    name : str
        Option name for the message.
    value : float or str
        Seconds, or a factor such as ``"x1.1"``.

    Returns
    -------
    float or str
    """
    if isinstance(value, str) and value.strip()[:1] == "x":
        f = _number(value.strip()[1:])
        if f is None or not math.isfinite(f) or f <= 0:
            raise _bad(name, value, "give seconds > 0, or \"xF\" (F > 0 times the rigid "
                       "minimum time), e.g. \"x1.1\"")
        return f"x{f!r}"
    return positive(name, value)


def _modes(name, value):
    return None if value == 0 and not isinstance(value, bool) else count(name, value)


def _torque_limit(name, value):
    vals = numbers_list(name, value, minimum=0.0, allow_inf=True)
    return vals[0] if len(vals) == 1 else vals


def _uncertainty(name, value):
    """``uncertainty``: ``{path = [lo, hi]}`` or the command line's ``"PATH=LO:HI,PATH=LO:HI"``;
    the bounds are checked against the arm by the planner (numbers, ``"-10%"``, ``"x1.2"``)."""
    allowed = ("give {path = [low, high]} or \"PATH=LO:HI[,PATH=LO:HI]\", e.g. "
               "\"payload.mass=0:0.03\"")
    if isinstance(value, str):
        out = {}
        for item in value.split(","):
            path, eq, rng = item.strip().partition("=")
            lo, colon, hi = rng.partition(":")
            if not (eq and colon and path.strip() and lo.strip() and hi.strip()):
                raise _bad(name, value, allowed)
            out[path.strip()] = (lo.strip(), hi.strip())
        return out
    if isinstance(value, dict) and value and all(
            isinstance(k, str) and isinstance(v, (list, tuple)) and len(v) == 2
            for k, v in value.items()):
        return {k: tuple(v) for k, v in value.items()}
    raise _bad(name, value, allowed)


def _period(name, value):
    """``control_period``: seconds > 0, or ``"continuous"`` (None: a continuous design)."""
    if isinstance(value, str) and value.strip().lower() == "continuous":
        return None
    return positive(name, value)


def _q_weights(name, value):
    """``q_weights``: ``{state = weight}`` or the command line's ``"theta1=1e4,dtheta1=10"``."""
    allowed = ("give STATE=WEIGHT pairs with weights >= 0, e.g. {theta1 = 1e4} or "
               "\"theta1=1e4,dtheta1=10\"")
    if isinstance(value, str):
        pairs = [item.partition("=") for item in value.split(",")]
        if not all(eq and k.strip() for k, eq, _ in pairs):
            raise _bad(name, value, allowed)
        value = {k.strip(): v for k, _, v in pairs}
    if not isinstance(value, dict) or not value:
        raise _bad(name, value, allowed)
    out = {}
    for k, v in value.items():
        w = _number(v)
        if w is None or not math.isfinite(w) or w < 0:
            raise _bad(name, value, allowed)
        out[str(k).strip()] = w
    return out


def _names(name, value):
    """A non-empty list of names, or comma-separated text (``"links[0].EI,payload.mass"``)."""
    parts = value.split(",") if isinstance(value, str) else value
    if not isinstance(parts, (list, tuple)) or not parts or not all(
            isinstance(p, str) and p.strip() for p in parts):
        raise _bad(name, value, "give a list of names or comma-separated text, e.g. "
                   "[\"links[0].EI\", \"links[0].damping\"]")
    return [p.strip() for p in parts]


def _files(name, value):
    """One file name or a list of them (checked against the disk when the study loads)."""
    parts = [value] if isinstance(value, str) else value
    if not isinstance(parts, (list, tuple)) or not parts:
        raise _bad(name, value, "give a CSV file name or a list of them")
    return [text(name, p) for p in parts]


def _intervals(name, value):
    """'auto' (the refined mesh) or an interval count >= 1."""
    if isinstance(value, str) and value.strip().lower() == "auto":
        return "auto"
    return count(name, value)


#: options that build the model (as ``--elements``, ``--stiffening``, ``--modes``)
MODEL_OPTIONS = {"elements": count, "stiffening": stiffening, "modes": _modes}   # 0: none

_PLAN = {"goal": angles, "start": angles, "duration": duration, "free_time": flag,
         "torque_limit": _torque_limit, "intervals": _intervals, "degree": count,
         "mesh_tolerance": positive, "fixed_elements": flag,
         "no_verify": flag, "baseline": choice(("zv", "zvd", "zvdd", "ei")),
         "uncertainty": _uncertainty, "samples": count,
         "robust_measure": choice(("worst", "mean")), "residual_tolerance": positive}

#: plan option names of the earlier release -> today's (still read, with a deprecation note)
RENAMED = {"robust": "uncertainty", "robust_mode": "robust_measure"}


def plan_name(name):
    """A plan option's name of today for a name as written (normalized; an old name renamed).

    Parameters
    ----------
    name : str
        The name as written.

    Returns
    -------
    (str, str or None)
        Today's name, and the old name when it was one (else None).
    """
    key = normalize(name)
    return (RENAMED[key], key) if key in RENAMED else (key, None)


def _plan_table(name, value):
    """The sensitivity task's ``plan``: a table of plan options (old names renamed)."""
    if not isinstance(value, dict):
        raise _bad(name, value, "give a table of plan options, e.g. "
                   "plan = {goal = \"90deg\", duration = 1.0}")
    out = {}
    for k, v in value.items():
        k, _ = plan_name(k)
        if k not in _PLAN:
            raise ModelInputError(f"option plan.{k} is not allowed: the plan options are "
                                  + ", ".join(sorted(_PLAN)))
        out[k] = _PLAN[k](f"plan.{k}", v)
    if "goal" not in out:
        raise ModelInputError("option plan has no goal: give e.g. plan = {goal = \"90deg\"}")
    return out

#: task -> {option: converter}; the model options apply to every task
TASK_OPTIONS = {
    "modes": {"clamped": flag, "at": angles, "no_gravity": flag, "count": count},
    "simulate": {"t_final": positive, "torque": lambda n, v: numbers_list(n, v),
                 "theta0": angles, "output_dt": positive, "method": choice(("auto",) + METHODS),
                 "rtol": positive, "step_size": positive, "compiled": flag},
    "plan": _PLAN,
    "sensitivity": {"move": text, "plan": _plan_table},   # ``plan``: a table of plan options
    "lqr": {"at": angles, "angle_tolerance": angle, "tip_tolerance": positive,
            "q_weights": _q_weights, "r": lambda n, v: numbers_list(n, v, minimum=0.0),
            "control_period": _period, "simulate": positive, "offset": angle},
    "identify": {"data": _files, "fit": _names, "signals": _names},
}
# the options a task needs, and the tasks that vary arm parameters only: the task objects
# (flexarm_ocp.studies.tasks.REGISTRY)


def normalize(name):
    """An option's name with hyphens as underscores (``free-time`` → ``free_time``).

    Parameters
    ----------
    name : str
        The name as written.

    Returns
    -------
    str
    """
    return name.strip().replace("-", "_")


def accepted(task):
    """The options a task accepts, sorted.

    Parameters
    ----------
    task : str
        Task name.

    Returns
    -------
    list of str
    """
    return sorted(set(TASK_OPTIONS[task]) | set(MODEL_OPTIONS))


def convert(task, name, value):
    """Check one option value of a task and return it in the library's form.

    Parameters
    ----------
    task : str
        Task name (a key of :data:`TASK_OPTIONS`).
    name : str
        Option name (normalized).
    value : object
        The value from the study.

    Returns
    -------
    object
    """
    if name in MODEL_OPTIONS:
        return MODEL_OPTIONS[name](name, value)
    return TASK_OPTIONS[task][name](name, value)
