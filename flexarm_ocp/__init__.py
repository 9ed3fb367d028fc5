"""flexarm_ocp: finite-element models, simulation, control design and trajectory planning for
flexible-link robot arms, built on CasADi.

Data flows one way: arm description → model → (simulate | linearize | plan) → results.

>>> import flexarm_ocp as fa
>>> arm = fa.load_arm("paper")                       # doctest: +SKIP
>>> model = fa.FlexibleArmModel(arm)                 # doctest: +SKIP
>>> model.natural_frequencies(clamped=True)          # doctest: +SKIP

``import flexarm_ocp`` is cheap: each public name is imported from its module the first time
it is used (PEP 562), so the ``flexarm`` command line starts without loading CasADi, SciPy,
python-control or matplotlib.
"""
import importlib
import importlib.util

__version__ = "0.1.0"

#: public name -> the module that defines it (relative to this package); ``profiles`` is a
#: module.  The one list of public names: ``__all__`` is derived from it.
_ORIGINS = {
    "Arm": ".model.arm", "Link": ".model.arm", "Payload": ".model.arm",
    "load_arm": ".model.presets", "preset_names": ".model.presets",
    "PRESET_DESCRIPTIONS": ".model.presets",
    "FlexibleArmModel": ".model.lagrangian", "ExactArmModel": ".model.exact_beam",
    "Equilibrium": ".model.modes", "ModalResult": ".model.modes",
    "static_equilibrium": ".model.modes", "modal_analysis": ".model.modes",
    "FlexarmError": ".core.errors", "ArmConfigError": ".core.errors",
    "ModelInputError": ".core.errors", "FlexarmWarning": ".core.errors",
    "UnidentifiableError": ".identification.result", "CompilerError": ".numerics.compiling",
    "single_blas_thread": ".numerics.threads",
    "Limits": ".core.options", "Grid": ".core.options", "FreeTime": ".core.options",
    "Robustness": ".core.options", "Verification": ".core.options",
    "Solver": ".core.options", "Integrator": ".core.options",
    "Progress": ".core.progress", "print_progress": ".core.progress",
    "simulate": ".simulation.driver", "METHODS": ".simulation.driver",
    "SimulationResult": ".simulation.results", "write_trajectory_csv": ".simulation.results",
    "read_trajectory_csv": ".simulation.results",
    "equilibrium": ".control.linearization", "linearize": ".control.linearization",
    "OUTPUTS": ".control.linearization",
    "lqr": ".control.design", "lqg": ".control.design", "pd_controller": ".control.design",
    "Noise": ".control.noise",
    "LQRResult": ".control.design", "LQGResult": ".control.design",
    "StateFeedbackController": ".control.controllers",
    "IncrementalFeedbackController": ".control.controllers",
    "SampledLQGController": ".control.controllers", "step_metrics": ".control.controllers",
    "plan": ".planning", "PlanResult": ".planning", "PlanInputError": ".core.errors",
    "rigid_minimum_time": ".planning",
    "plan_tracker": ".control.tracking", "PlanTracker": ".control.tracking",
    "state_map": ".control.tracking",
    "profiles": ".simulation.profiles",
    "shaper": ".shaping.shapers", "Shaper": ".shaping.shapers",
    "shaped_move": ".shaping.moves", "sensitivity": ".shaping.sensitivity",
    "plot_sensitivity": ".shaping.sensitivity",
    "sweep": ".studies.sweep", "SweepResult": ".studies.sweep", "Study": ".studies.study",
    "load_study": ".studies.study",
    "export_c": ".deploy.export", "ExportResult": ".deploy.export",
    "mpc": ".control.mpc", "MPCController": ".control.mpc", "MPCSolver": ".control.mpc_realtime",
    "identify": ".identification.identify", "identify_modes": ".identification.modes_fit",
    "ModalFitResult": ".identification.modes_fit",
    "IdentificationResult": ".identification.result",
}

__all__ = list(_ORIGINS)


def __getattr__(name):
    """Import a public name (or a layer folder, e.g. ``fa.planning``) on first use.

    Parameters
    ----------
    name : str
        Attribute asked for.

    Returns
    -------
    object
        The name's value, also stored in this module so the next access is direct.
    """
    if name in _ORIGINS:
        origin = _ORIGINS[name]
        if name == "profiles":
            value = importlib.import_module(origin, __name__)
        else:
            value = getattr(importlib.import_module(origin, __name__), name)
    elif not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}"):
        value = importlib.import_module(f".{name}", __name__)   # a layer: fa.planning.systems
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    """The module's names, including the public names not imported yet.

    Returns
    -------
    list of str
    """
    return sorted(set(globals()) | set(__all__))
