"""Generated C code of controllers, plans and the model (docs/architecture.md §A8).

:func:`export_c` writes a folder of plain C99 sources without dynamic memory — the controller
or plan, the model's fixed-step integrator step, a closed-loop test program, a timing program,
a Makefile and a CMakeLists.txt — and with ``check=True`` compiles it and compares its closed
loop with the same loop in Python.
"""
from .export import ExportResult, export_c
from .plans import PlanTable

__all__ = ["export_c", "ExportResult", "PlanTable"]
