"""Built-in arm descriptions, stored as dicts in the TOML layout of :mod:`flexarm_ocp.model.arm`,
and :func:`load_arm`, which takes a preset name, a TOML path or an :class:`Arm`."""
from __future__ import annotations

import copy
import os

from ..core.errors import ArmConfigError
from .arm import Arm, _fmt

PRESETS: dict[str, dict] = {
    # Seed arm of the FEM paper, in a vertical plane: E = 20e9 Pa, I = 5e-9 m^4, so EI = 100 N m^2.
    "paper": {
        "name": "paper",
        "gravity": 9.81,
        "links": [
            {"length": 1.0, "mass_per_length": 5.0, "EI": 100.0, "elements": 4,
             "hub_inertia": 0.0, "hub_mass": 0.0, "damping": 0.0, "joint_friction": 0.0,
             "torque_limit": 100.0},
        ],
        "payload": {"mass": 0.0, "inertia": 0.0},
    },
    # Planar two-link arm in a horizontal plane; the elbow motor's mass sits on the second joint.
    "two-link": {
        "name": "two-link",
        "gravity": 0.0,
        "links": [
            {"length": 0.5, "mass_per_length": 0.2, "EI": 1.0, "elements": 4,
             "hub_inertia": 0.1, "hub_mass": 0.0, "damping": 0.0, "joint_friction": 0.0,
             "torque_limit": 5.0},
            {"length": 0.5, "mass_per_length": 0.2, "EI": 1.0, "elements": 4,
             "hub_inertia": 0.1, "hub_mass": 1.0, "damping": 0.0, "joint_friction": 0.0,
             "torque_limit": 2.0},
        ],
        "payload": {"mass": 0.1, "inertia": 5e-4},
    },
    # Lab-size single-link rotary flexible beam in a horizontal plane.
    "lab-rig": {
        "name": "lab-rig",
        "gravity": 0.0,
        "links": [
            {"length": 0.419, "mass_per_length": 0.155, "EI": 0.137, "elements": 4,
             "hub_inertia": 2.08e-3, "hub_mass": 0.0, "damping": 0.0, "joint_friction": 0.015,
             "torque_limit": 0.5},
        ],
        "payload": {"mass": 0.0, "inertia": 0.0},
    },
}

PRESET_DESCRIPTIONS: dict[str, str] = {
    "paper": "seed arm of the FEM paper: one 1 m link, 5 kg/m, EI 100 N m^2, vertical plane (gravity)",
    "two-link": "planar two-link arm, 2 x 0.5 m, 0.2 kg/m, EI 1 N m^2, hubs and payload, horizontal plane",
    "lab-rig": "lab-size rotary flexible beam: 0.419 m, 0.155 kg/m, EI 0.137 N m^2, hub, horizontal plane",
}


def preset_names() -> list[str]:
    """Return the names of the built-in arms.

    Returns
    -------
    list of str
        In definition order: ``paper``, ``two-link``, ``lab-rig``.
    """
    return list(PRESETS)


def get_preset(name: str) -> Arm:
    """Return a built-in arm, validated.

    Parameters
    ----------
    name : str
        One of :func:`preset_names`.

    Returns
    -------
    Arm

    Raises
    ------
    ArmConfigError
        If ``name`` is not a preset.
    """
    if not isinstance(name, str) or name not in PRESETS:
        raise ArmConfigError(f"preset {name!r} is not allowed: known presets: {', '.join(PRESETS)}")
    return Arm.from_dict(copy.deepcopy(PRESETS[name]), source=f"preset {name!r}")


def load_arm(name_or_path, elements=None) -> Arm:
    """Return an arm from a preset name, a TOML file, or an :class:`Arm`.

    Parameters
    ----------
    name_or_path : str, os.PathLike or Arm
        A preset name (see :func:`preset_names`), a TOML file path, or an
        arm (returned as is unless ``elements`` is given).
    elements : int or sequence of int, optional
        If given, overrides every link's element count (see :meth:`Arm.with_elements`).

    Returns
    -------
    Arm

    Raises
    ------
    ArmConfigError
        If the name is neither a preset nor an existing file, or the arm is invalid.
    """
    if isinstance(name_or_path, Arm):
        arm = name_or_path
    elif isinstance(name_or_path, (str, os.PathLike)):
        if isinstance(name_or_path, str) and name_or_path in PRESETS:
            arm = get_preset(name_or_path)
        elif os.path.isfile(name_or_path):
            arm = Arm.from_toml(name_or_path)
        else:
            raise ArmConfigError(f"arm {os.fspath(name_or_path)!r} is neither a preset "
                         f"({', '.join(preset_names())}) nor an existing TOML file")
    else:
        raise ArmConfigError(f"arm {_fmt(name_or_path)} is not allowed: must be a preset name, "
                     "a path to a TOML file, or an Arm")
    return arm if elements is None else arm.with_elements(elements)
