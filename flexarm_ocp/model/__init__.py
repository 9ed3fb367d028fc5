"""The model layer: arm descriptions, finite elements, the Lagrangian model, modal reduction and
modal analysis (docs/architecture.md §A1).

Data flows arm description (:mod:`.arm`, :mod:`.presets`) → element matrices (:mod:`.fem`,
:mod:`.reduction`) → :class:`FlexibleArmModel` (:mod:`.lagrangian`) → frequencies, mode shapes
and static equilibria (:mod:`.modes`).
"""
from .arm import Arm, Link, Payload
from .lagrangian import FlexibleArmModel
from .modes import Equilibrium, ModalResult, modal_analysis, static_equilibrium
from .presets import PRESET_DESCRIPTIONS, load_arm, preset_names

__all__ = ["Arm", "Link", "Payload", "FlexibleArmModel", "Equilibrium", "ModalResult",
           "modal_analysis", "static_equilibrium", "PRESET_DESCRIPTIONS", "load_arm",
           "preset_names"]
