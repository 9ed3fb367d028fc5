"""Parameter sweeps and Monte-Carlo studies: many cases of one task, run on Dask or serially
(docs/studies.md, docs/architecture.md §A-studies).

>>> import flexarm_ocp as fa
>>> res = fa.sweep("modes", {"payload.mass": [0.0, 0.01]}, arm="lab-rig")   # doctest: +SKIP
>>> res.column("frequencies_hz[0]")                                          # doctest: +SKIP
"""
from .study import TASKS, Study, load_study
from .sweep import SweepResult, sweep

__all__ = ["TASKS", "Study", "load_study", "SweepResult", "sweep"]
