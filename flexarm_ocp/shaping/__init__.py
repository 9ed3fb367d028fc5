"""Input shaping: the practitioners' robust baseline for vibration-free moves, and the
sensitivity of any move to the arm's parameters (docs/architecture.md §A7)."""
from .moves import shaped_move, shaper_for, vibration_modes
from .sensitivity import Sensitivity, plot_sensitivity, sensitivity
from .shapers import KINDS, Shaper, residual_vibration, shaper

__all__ = ["KINDS", "Shaper", "residual_vibration", "shaper", "shaped_move", "shaper_for",
           "vibration_modes", "Sensitivity", "sensitivity", "plot_sensitivity"]
