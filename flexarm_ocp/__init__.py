"""flexarm_ocp: finite-element models, simulation, control design and trajectory planning for
flexible-link robot arms, built on CasADi.

Data flows one way: arm description → model → (simulate | linearize | plan) → results.

>>> import flexarm_ocp as fa
>>> arm = fa.load_arm("paper")                       # doctest: +SKIP
>>> model = fa.FlexibleArmModel(arm)                 # doctest: +SKIP
>>> model.natural_frequencies(clamped=True)          # doctest: +SKIP
"""
from .arm import Arm, Link, Payload, load_arm
from .errors import ArmConfigError, FlexarmError, ModelInputError
from .model import FlexibleArmModel
from .modes import Equilibrium, ModalResult, modal_analysis, static_equilibrium
from . import profiles
from .presets import PRESET_DESCRIPTIONS, preset_names
from .results import SimulationResult, read_trajectory_csv, write_trajectory_csv
from .simulate import METHODS, simulate
from .linear import OUTPUTS, equilibrium, linearize
from .design import LQGResult, LQRResult, lqg, lqr, pd_controller
from .controllers import (IncrementalFeedbackController, SampledLQGController,
                          StateFeedbackController, step_metrics)
from .plan import PlanInputError, PlanResult, plan, rigid_minimum_time
from .tracking import PlanTracker, plan_tracker, state_map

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
    "plan_tracker", "PlanTracker", "state_map",
]
