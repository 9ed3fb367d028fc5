"""Arm parameters by path: ``links[0].EI``, ``payload.mass``, ``gravity`` (docs/conventions.md
§C5 names the fields).

The same paths serve sensitivity studies, robust planning and identification: read a value,
set one (the copy is validated like an arm file), and read relative values such as ``-10%``.
"""
from __future__ import annotations

import math
import re

from ..core.errors import ArmConfigError
from .arm import Arm

#: link fields that a path may name (the numeric ones; ``elements`` is a discretization)
LINK_FIELDS = ("length", "mass_per_length", "EI", "hub_inertia", "hub_mass", "damping",
               "joint_friction", "torque_limit")
#: payload fields
PAYLOAD_FIELDS = ("mass", "inertia")

_LINK = re.compile(r"^links\[(-?\d+)\]\.(\w+)$")


def parameter_paths(arm: Arm) -> list[str]:
    """Every parameter path of an arm.

    Parameters
    ----------
    arm : Arm
        The arm.

    Returns
    -------
    list of str
    """
    out = [f"links[{i}].{f}" for i in range(arm.n_links) for f in LINK_FIELDS]
    return out + [f"payload.{f}" for f in PAYLOAD_FIELDS] + ["gravity"]


def _resolve(arm, path):
    """(kind, index, field) of a path, or an error listing what is allowed."""
    if not isinstance(path, str):
        path = repr(path)
    m = _LINK.match(path.strip())
    n = arm.n_links
    allowed = (f"links[i].<{'|'.join(LINK_FIELDS)}> with i from 0 to {n - 1}, "
               f"payload.<{'|'.join(PAYLOAD_FIELDS)}>, or gravity")
    if m:
        i, f = int(m.group(1)), m.group(2)
        if -n <= i < n and f in LINK_FIELDS:
            return "link", i % n, f
    elif path.strip().startswith("payload.") and path.strip()[8:] in PAYLOAD_FIELDS:
        return "payload", None, path.strip()[8:]
    elif path.strip() == "gravity":
        return "gravity", None, "gravity"
    raise ArmConfigError(f"parameter {path!r} does not exist in arm {arm.name!r}: give "
                         + allowed)


def get_parameter(arm: Arm, path: str) -> float:
    """The value of a parameter.

    Parameters
    ----------
    arm : Arm
        The arm.
    path : str
        E.g. ``"links[0].EI"``, ``"payload.mass"``, ``"gravity"``.

    Returns
    -------
    float
        The value (``inf`` for an unbounded torque limit).

    Raises
    ------
    ArmConfigError
        For a path that does not exist, with the allowed ones.
    """
    kind, i, f = _resolve(arm, path)
    if kind == "link":
        v = getattr(arm.links[i], f)
        return math.inf if v is None else float(v)
    if kind == "payload":
        return float(getattr(arm.payload, f))
    return float(arm.gravity)


def set_parameter(arm: Arm, path: str, value) -> Arm:
    """A validated copy of the arm with one parameter changed.

    Parameters
    ----------
    arm : Arm
        The arm.
    path : str
        Parameter path (see :func:`get_parameter`).
    value : float or str
        New value, or a change relative to the current one: ``"+10%"``, ``"-5%"``, ``"x1.2"``.

    Returns
    -------
    Arm

    Raises
    ------
    ArmConfigError
        For a path that does not exist or a value the arm file would refuse.
    """
    kind, i, f = _resolve(arm, path)
    v = parse_value(value, get_parameter(arm, path), path)
    if kind == "link":
        return arm.with_link(i, **{f: v})
    if kind == "payload":
        return arm.replace(payload=type(arm.payload)(**{**vars(arm.payload), f: v}))
    return arm.replace(gravity=v)


def parse_value(value, nominal, what="value"):
    """A number, or a change relative to ``nominal``: ``"+10%"``, ``"-5%"``, ``"x1.2"``.

    Parameters
    ----------
    value : float or str
        Absolute value or relative change.
    nominal : float
        The value the change is relative to.
    what : str, optional
        Name for the error message.

    Returns
    -------
    float

    Raises
    ------
    ArmConfigError
        For text that is neither a number nor a relative change.
    """
    if isinstance(value, str):
        text = value.strip().replace(" ", "")
        try:
            if text.endswith("%"):
                return nominal * (1.0 + float(text[:-1]) / 100.0)
            if text[:1] in ("x", "*"):
                return nominal * float(text[1:])
            return float(text)
        except ValueError:
            raise ArmConfigError(f"{what} = {value!r} is not allowed: give a number, a "
                                 "percentage change such as -10% or +5%, or a factor such as "
                                 "x1.2") from None
    if isinstance(value, bool):
        raise ArmConfigError(f"{what} = {value!r} is not allowed: give a number")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ArmConfigError(f"{what} = {value!r} is not allowed: give a number") from None
