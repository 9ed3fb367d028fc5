"""Input shaping: the practitioners' robust baseline for vibration-free moves
(docs/architecture.md §A7)."""
from .shapers import KINDS, Shaper, residual_vibration, shaper

__all__ = ["KINDS", "Shaper", "residual_vibration", "shaper"]
