"""flexarm_ocp: finite-element models, simulation, control design and trajectory planning for
flexible-link robot arms, built on CasADi.

Data flows one way: arm description → model → (simulate | linearize | plan) → results.

>>> import flexarm_ocp as fa
>>> arm = fa.load_arm("paper")                       # doctest: +SKIP
>>> model = fa.FlexibleArmModel(arm)                 # doctest: +SKIP
>>> model.natural_frequencies(clamped=True)          # doctest: +SKIP
"""
from .model.arm import Arm, Link, Payload
from .model.presets import load_arm
from .core.errors import ArmConfigError, FlexarmError, ModelInputError
from .model.lagrangian import FlexibleArmModel
from .model.modes import Equilibrium, ModalResult, modal_analysis, static_equilibrium
from .simulation import profiles
from .model.presets import PRESET_DESCRIPTIONS, preset_names
from .simulation.results import SimulationResult, read_trajectory_csv, write_trajectory_csv
from .simulation.driver import METHODS, simulate
from .control.linearization import OUTPUTS, equilibrium, linearize
from .control.design import LQGResult, LQRResult, lqg, lqr, pd_controller
from .control.controllers import (IncrementalFeedbackController, SampledLQGController,
                          StateFeedbackController, step_metrics)
from .planning import PlanInputError, PlanResult, plan, rigid_minimum_time
from .control.tracking import PlanTracker, plan_tracker, state_map

__version__ = "0.1.0"

__all__ = [
    "Arm", "Link", "Payload", "load_arm", "preset_names", "PRESET_DESCRIPTIONS",
    "FlexibleArmModel", "Equilibrium", "ModalResult", "static_equilibrium", "modal_analysis",
    "FlexarmError", "ArmConfigError", "ModelInputError",
    "simulate", "METHODS", "SimulationResult", "write_trajectory_csv", "read_trajectory_csv",
    "equilibrium", "linearize", "OUTPUTS", "lqr", "lqg", "pd_controller", "LQRResult",
    "LQGResult", "StateFeedbackController", "IncrementalFeedbackController",
    "SampledLQGController", "step_metrics",
    "plan", "PlanResult", "PlanInputError", "rigid_minimum_time",
    "plan_tracker", "PlanTracker", "state_map", "profiles",
]
