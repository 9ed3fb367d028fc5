"""Direct-collocation planning of rest-to-rest motions that leave the tip still.

Modules: ``problem`` (request validation, infeasibility bounds), ``systems`` (planning
coordinates, rigid twin, quasi-static deflection), ``collocation`` (the transcription),
``guess`` (initial guess and scaling), ``solve`` (IPOPT), ``verify`` (replay on a finer model),
``result`` (``PlanResult``), ``plots``.
"""
from .planner import plan, rigid_minimum_time
from .request import PlanInputError
from .result import PlanResult

__all__ = ["plan", "rigid_minimum_time", "PlanResult", "PlanInputError"]
