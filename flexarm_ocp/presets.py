"""Built-in arm descriptions, stored as dicts in the TOML layout of :mod:`flexarm_ocp.arm`."""
from __future__ import annotations

import copy

from .arm import Arm
from .errors import ArmConfigError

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
