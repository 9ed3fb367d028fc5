"""``export_c``: C99 code of a digital controller, a plan or the model (docs/architecture.md
§A8).

An export is a folder: ``<name>.h`` (the documented API), the controller ``<name>.c`` or the
plan ``<name>_plan.c``, the model step ``<name>_model.c`` over CasADi's generated
``<name>_casadi.c``, the closed-loop test program ``<name>_test.c`` (CSV on stdout), the timing
program ``<name>_bench.c``, a ``Makefile``, a ``CMakeLists.txt`` and ``export.json``.  The
folder is written under a temporary name beside the target and renamed into place at the end,
so an existing export is never half overwritten.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ..control.design import LQGResult, LQRResult
from ..core.errors import FlexarmError
from ..core.legacy import legacy_keywords, take_over
from ..core.validation import not_allowed, positive
from ..io.files import name_max
from ..model.lagrangian import FlexibleArmModel
from ..planning.result import PlanResult
from ..simulation.integrators.radau_fixed import NEWTON_LIMIT
from . import templates as tpl
from .check import CheckResult, check_export, python_loop
from .controllers import INTERP, exporter_for
from .plans import PlanTable, plan_export
from .plant import plant_step
from .sources import generate

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,39}$")
#: most control periods of the test program's run (``duration / control_period``): its CSV has
#: a line per period
MAX_TEST_STEPS = 1_000_000
#: most periods of a checked run (``check=True``): the check runs the loop in Python and
#: ``simulate`` too, about 1 ms a period (100 s at the limit)
MAX_CHECK_STEPS = 100_000
#: the file every export folder holds: ``overwrite`` replaces only a folder that has it
MANIFEST = "export.json"
_METHOD_NAMES = {"radau": "Radau IIA (order 5, L-stable)", "rk4": "RK4"}
_DEFAULT_NAMES = {"state_feedback": "feedback", "incremental": "incremental", "lqg": "lqg",
                  "tracker": "tracker", "plan": "plan", "model": "model", "mpc": "mpc"}


@dataclass
class ExportResult:
    """An export folder and, after a check, what it measured.

    Attributes
    ----------
    directory : pathlib.Path
        The export folder.
    name : str
        Prefix of every C identifier and file.
    kind : str
        "state_feedback", "incremental", "lqg", "tracker", "mpc", "plan" or "model".
    files : list of str
        The files written.
    period : float
        Control period (s).
    steps : int
        Periods of the test program's default run.
    method, substeps : str, int
        The model step's integrator and its steps per period.
    omega_min, omega_max : float
        The model's lowest and highest natural frequencies that sized the step (rad/s).
    x0 : ndarray
        Initial state of the test program.
    check : CheckResult or None
        Compile time, C-versus-Python and C-versus-simulate differences, timings.
    """

    directory: Path
    name: str
    kind: str
    files: list
    period: float
    steps: int
    method: str
    substeps: int
    omega_min: float
    omega_max: float
    x0: np.ndarray = field(repr=False)
    check: CheckResult | None = field(default=None, repr=False)

    def summary(self):
        """The export's figures as a JSON-ready dict.

        Returns
        -------
        dict
        """
        out = {"directory": str(self.directory), "name": self.name, "kind": self.kind,
               "files": self.files, "period_s": self.period, "steps": self.steps,
               "method": self.method, "substeps": self.substeps,
               "omega_min_rad_s": self.omega_min, "omega_max_rad_s": self.omega_max}
        if self.check is not None:
            c = self.check
            out.update(compile_s=c.compile_seconds, max_difference=c.max_difference,
                       simulate_difference=c.simulate_difference, timing_us=c.timing)
            if c.reference_difference is not None:
                out.update(reference_difference=c.reference_difference,
                           python_failures=c.python_failures)
        return out


def _resolve(obj, model, period):
    """(kind, controller spec or None, plan spec or None, model, period)."""
    if isinstance(obj, (LQRResult, LQGResult)):
        obj = obj.controller
    if isinstance(obj, FlexibleArmModel):
        return "model", None, None, obj, period
    if isinstance(obj, (PlanResult, PlanTable)):
        plan = plan_export(obj, INTERP)
        return "plan", None, plan, obj.model if model is None else model, period
    exporter = exporter_for(obj)
    if exporter is None:
        raise FlexarmError(f"export_c cannot export a {type(obj).__name__}: give an LQRResult, "
                           "LQGResult, a digital controller (state feedback, incremental, "
                           "sampled LQG, plan tracker, linear MPC), a PlanResult or a FlexibleArmModel")
    if model is None:
        raise FlexarmError("export_c needs model=: the FlexibleArmModel the controller was "
                           "designed on (its step is exported and closes the test loop)")
    width = getattr(obj, "gain", np.zeros((1, model.nx))).shape[1]
    if width != model.nx:
        raise FlexarmError(f"the controller reads {width} states but the model has "
                           f"{model.nx}: pass the model it was designed on")
    spec = exporter(obj, model, 0.0)
    return spec.kind, spec, None, model, spec.period


def _period(period):
    value = positive(period, "control_period", FlexarmError)
    if value > 1.0:
        raise not_allowed("control_period", value, "must be a number of seconds in (0, 1]",
                          FlexarmError)
    return value


def _legacy_export(old, new):
    """``period=`` of the earlier release → ``control_period=``."""
    take_over(old, new, "period", "control_period")
    return new


@legacy_keywords(("period",), _legacy_export, positional=("name", "check", "model"))
def export_c(obj, directory, *, name=None, check=False, model=None, control_period=1e-3,
             method="radau", duration=2.0, offset=0.1, torque=None, overwrite=False,
             timing=False):
    """Write C99 code of a digital controller, a plan or the model, with a closed-loop test.

    Parameters
    ----------
    obj : object
        An :class:`~flexarm_ocp.control.design.LQRResult` (its state feedback or
        torque-rate-weighted incremental controller), an
        :class:`~flexarm_ocp.control.design.LQGResult`, one of the controllers themselves, a
        :class:`~flexarm_ocp.control.tracking.PlanTracker`, a plan
        (:class:`~flexarm_ocp.planning.result.PlanResult` or
        :class:`~flexarm_ocp.deploy.plans.PlanTable`), or a
        :class:`~flexarm_ocp.model.lagrangian.FlexibleArmModel` (the model step alone).
    directory : path-like
        The export folder; it must not exist or be empty unless ``overwrite``.
    name : str, optional
        Prefix of the C identifiers and files (a C identifier, ≤ 40 characters); default by
        kind ("lqg", "tracker", "plan", ...).
    check : bool, optional
        Compile the export (``-std=c99 -Wall -Wextra -Werror``), run its test program and
        compare it with the same loop in Python and with ``simulate``
        (``result.check``).
    model : FlexibleArmModel, optional
        The model a controller was designed on (required for controllers); for a plan the
        plan's model by default.
    control_period : float, optional
        Sample period of a plan or model export (s); a controller uses its own.
    method : {'radau', 'rk4'}, optional
        The model step's integrator (:mod:`flexarm_ocp.deploy.plant`).
    duration : float, optional
        Length of the test program's run (s).
    offset : float, optional
        Joint-angle offset (rad) of the test's initial state from the operating point (or the
        plan's start, for a tracker).
    torque : array_like, optional
        Constant torque of a model export's test; default the holding torque at x0 plus 10 %
        of each finite torque limit (0.1 N m where there is none).
    overwrite : bool, optional
        Replace an existing non-empty folder.
    timing : bool, optional
        With ``check``: also run the timing program (per-call costs in ``check.timing``).

    Returns
    -------
    ExportResult

    Raises
    ------
    FlexarmError
        For an object that cannot be exported, a bad name, period or folder, or (with
        ``check``) no compiler (``CompilerError``) or a failing build.

    Notes
    -----
    Of the earlier release, ``period=`` (now ``control_period=``) and ``name``, ``check``,
    ``model`` by position still work for one release, with a DeprecationWarning.
    """
    if name is not None and (not isinstance(name, str) or not _NAME.match(name)):
        raise FlexarmError(f"name = {name!r} is not allowed: a C identifier of letters, digits "
                           "and '_', starting with a letter, at most 40 characters")
    target = check_export_folder(directory, overwrite)
    if (not isinstance(duration, (int, float)) or isinstance(duration, bool)
            or not np.isfinite(duration) or duration <= 0):
        raise FlexarmError(f"duration = {duration!r} is not allowed: must be > 0 (s)")
    kind, ctrl, plan, model, T = _resolve(obj, model, _period(control_period))
    T = _period(T)
    steps = test_steps(duration, T, check)
    name = name or _DEFAULT_NAMES[kind]
    if ctrl is not None and offset:
        ctrl.x0 = ctrl.x0.copy()
        ctrl.x0[model.joint_indices] += offset
    x0 = (ctrl.x0 if ctrl is not None else plan.x0 if plan is not None
          else _model_start(model, offset))
    test_tau = None if kind != "model" else _model_torque(model, x0, torque)
    plant = plant_step(model, T, method, angles=x0[model.joint_indices],
                       name=f"{name}_plant_step")
    if plan is not None and plan.x0.size != model.nx:
        raise FlexarmError(f"the plan's states have {plan.x0.size} entries but the model has "
                           f"{model.nx}: pass the plan's own model")
    functions = [plant.function]
    if ctrl is not None and ctrl.measurement is not None:
        xs = ca.SX.sym("x", model.nx)
        functions.append(ca.Function(f"{name}_plant_measure", [xs], [ctrl.measurement(xs)],
                                     ["x"], ["y"]))
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        files = _write(tmp, name, kind, ctrl, plan, model, plant, functions, x0, steps,
                       test_tau)
        result = ExportResult(target, name, kind, files, T, steps, plant.method,
                              plant.substeps, plant.omega_min, plant.omega_max, x0)
        if check:
            sources = [f for f in files if f.endswith(".c") and not f.endswith(("_test.c",
                                                                                 "_bench.c"))]
            if ctrl is not None:
                torque_fn, sim_ctrl = ctrl.python(), ctrl.python()
            elif plan is not None:
                torque_fn, sim_ctrl = (lambda t, x: plan.torque(t)), None
            else:
                torque_fn, sim_ctrl = (lambda t, x: test_tau), None
            result.check = check_export(tmp, name, sources, plant.function, x0, steps, T,
                                        torque_fn, model, sim_ctrl, timing=timing)
            if ctrl is not None and ctrl.reference is not None:   # the exporter's own hook
                ref = python_loop(plant.function, x0, steps, T, ctrl.reference())
                result.check.reference_difference = float(np.max(np.abs(
                    ref - result.check.python_loop)))
                result.check.python_failures = int(getattr(torque_fn, "failures", 0))
        _replace(tmp, target)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return result


def test_steps(duration, period, check=False) -> int:
    """The control periods of the test program's run, within :data:`MAX_TEST_STEPS` (and
    :data:`MAX_CHECK_STEPS` when checked).

    Parameters
    ----------
    duration : float
        Length of the run (s).
    period : float
        Control period (s).
    check : bool, optional
        Whether the run is checked (run in Python and simulated too).

    Returns
    -------
    int

    Raises
    ------
    FlexarmError
        When the run has more periods than allowed.
    """
    limit = MAX_CHECK_STEPS if check else MAX_TEST_STEPS
    steps = duration / period
    if steps > limit:
        raise FlexarmError(f"duration = {duration:g} s is not allowed: {steps:.3g} control "
                           f"periods of {period:g} s; at most {limit:,} periods "
                           f"({limit * period:g} s) are allowed"
                           + (" with the check" if check else ""))
    return max(1, int(round(steps)))


def check_export_folder(directory, overwrite=False, what=None) -> Path:
    """The export folder, checked before any work: a new name in an existing, writable folder,
    an empty folder, or (with ``overwrite``) an earlier export.

    Parameters
    ----------
    directory : path-like
        The export folder.
    overwrite : bool, optional
        Allow replacing an earlier export (a folder holding :data:`MANIFEST`).
    what : str, optional
        How the folder is named in messages (default: the path as given).

    Returns
    -------
    pathlib.Path
        The folder as an absolute path.

    Raises
    ------
    FlexarmError
        For ``.``, ``..`` or a path ending in one, the working folder or one of its parents,
        a missing or read-only parent folder, a file, a non-empty folder without
        ``overwrite``, a folder that is not an export, or a name too long for the file system.
    """
    given = os.fspath(directory)
    what = what or repr(given)
    last = os.path.basename(given.rstrip("/" + os.sep))
    target = Path(os.path.abspath(given))
    cwd = Path(os.getcwd())
    if last in ("", ".", "..") or target == cwd or target in cwd.parents:
        raise FlexarmError(f"{what} is not allowed: give the name of a new folder (not '.', "
                           "'..' or the working folder or one of its parents)")
    parent = target.parent
    if not parent.is_dir():
        raise FlexarmError(f"{what}: folder {str(parent)!r} does not exist (it is not created)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FlexarmError(f"{what}: folder {str(parent)!r} is not writable")
    room = name_max(parent) - 24   # room for the temporary ".NAME.XXXXXXXX" and ".NAME.old-PID"
    if len(os.fsencode(target.name)) > room:
        raise FlexarmError(f"{what} is not allowed: the folder name has "
                           f"{len(os.fsencode(target.name))} bytes, at most {room} are allowed")
    if target.exists() or target.is_symlink():
        if not target.is_dir() or target.is_symlink():
            raise FlexarmError(f"{what} exists and is not a folder: choose another name")
        if any(target.iterdir()):
            if not overwrite:
                raise FlexarmError(f"{what}: exists and is not an empty folder; choose another "
                                   "folder or allow overwriting an earlier export (--force)")
            if not (target / MANIFEST).is_file():
                raise FlexarmError(f"{what} is not allowed with --force: the folder is not an "
                                   f"earlier export (it has no {MANIFEST}); only an export is "
                                   "replaced")
    return target



def _model_start(model, offset):
    eq = model.static_equilibrium(np.zeros(model.n_joints))
    x0 = np.array(eq.x, dtype=float)
    x0[model.joint_indices] += offset
    return x0


def _model_torque(model, x0, torque):
    nu = model.n_joints
    if torque is not None:
        tau = np.asarray(torque, dtype=float).ravel()
        if tau.size == 1:
            tau = np.full(nu, float(tau[0]))
        if tau.size != nu or not np.all(np.isfinite(tau)):
            raise FlexarmError(f"torque must be {nu} finite values (N m)")
        return tau
    eq = model.static_equilibrium(x0[model.joint_indices])
    lim = np.asarray(model.torque_limits, dtype=float)
    return np.asarray(eq.tau, dtype=float).ravel() + np.where(np.isfinite(lim), 0.1 * lim, 0.1)


def _write(folder, name, kind, ctrl, plan, model, plant, functions, x0, steps, test_tau):
    """Write every file of the export into ``folder``; returns the file names."""
    extra = ctrl.functions(name) if ctrl is not None and ctrl.functions is not None else []
    sizes = generate(functions + extra, folder, f"{name}_casadi")[:len(functions)]
    info = {"title": f"{kind} export of arm '{model.arm.name}' ({model!r}), sample period "
                     f"{plant.period!r} s.", "kind": kind, "nx": model.nx,
            "nu": model.n_joints, "period": plant.period,
            "state_names": list(model.state_names), "input_names": list(model.input_names),
            "plant": (f"{plant.substeps} {_METHOD_NAMES[plant.method]} step(s) per period; "
                      f"natural frequencies {plant.omega_min:.4g} to {plant.omega_max:.4g} "
                      "rad/s"),
            "controller": ctrl, "plan": plan, "ny": ctrl.ny if ctrl else 0,
            "newton_limit": NEWTON_LIMIT}
    texts = {f"{name}.h": tpl.header(info),
             f"{name}_model.c": tpl.model_source(sizes, len(functions) > 1, NEWTON_LIMIT)}
    lib = [f"{name}_model.c", f"{name}_casadi.c"]
    if ctrl is not None:
        texts[f"{name}.c"] = tpl.controller_source(ctrl)
        lib.insert(0, f"{name}.c")
    if plan is not None:
        texts[f"{name}_plan.c"] = tpl.plan_source(plan)
        lib.insert(0, f"{name}_plan.c")
    tau_b = test_tau if test_tau is not None else np.zeros(model.n_joints)
    if ctrl is not None:
        tau_b = np.asarray(getattr(ctrl.python(), "tau_eq", tau_b), dtype=float)
    cycle = steps if plan is None else max(1, int(round(plan.duration * 1.2 / plant.period)))
    texts[f"{name}_test.c"] = tpl.test_program(kind, x0, steps, test_tau, model.state_names,
                                               model.input_names)
    texts[f"{name}_bench.c"] = tpl.bench_program(kind, x0, tau_b,
                                                 ctrl.warmup if ctrl else 0, cycle,
                                                 loop_steps=steps if ctrl else 0,
                                                 **(ctrl.bench if ctrl else {}))
    texts["Makefile"] = tpl.makefile(lib)
    texts["CMakeLists.txt"] = tpl.cmakelists(lib)
    for fname, text in texts.items():
        (folder / tpl.named(fname, name)).write_text(tpl.named(text, name))
    manifest = {"name": name, "kind": kind, "arm": model.arm.name, "model": repr(model),
                "period_s": plant.period, "steps": steps, "nx": model.nx,
                "nu": model.n_joints, "method": plant.method, "substeps": plant.substeps,
                "state_names": list(model.state_names), "sources": lib}
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return sorted(p.name for p in folder.iterdir())


def _replace(tmp, target):
    """Move the finished folder into place (an old one is removed only after)."""
    old = None
    if target.exists():
        old = target.with_name(f".{target.name}.old-{os.getpid()}")
        os.replace(target, old)
    os.replace(tmp, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
