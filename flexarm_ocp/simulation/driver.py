"""Forward simulation of a :class:`~flexarm_ocp.model.FlexibleArmModel`: :func:`simulate`.

:func:`simulate` checks its arguments
(:func:`~flexarm_ocp.simulation.request.checked_request`), runs the request in its input
mode — prescribed torque (:func:`_prescribed_torque`), digital controller
(:func:`_digital_controller`), continuous callable (:func:`_continuous_input`) or prescribed
joint motion (:func:`_joint_motion`), each giving states and torques on the output grid — and
builds the :class:`~flexarm_ocp.simulation.results.SimulationResult`.  The integrators are in
the subpackage :mod:`flexarm_ocp.simulation.integrators` (one registry, :data:`METHODS`), the
chunked march in :mod:`flexarm_ocp.simulation.marching` (docs/formulation.md §F9).
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from ..core.errors import FlexarmWarning, ModelInputError
from ..core.interrupt import check as check_interrupt
from ..core.interrupt import interruptible
from ..core.legacy import legacy_keywords, user_stacklevel
from ..core.options import Integrator
from ..core.progress import reporter
from ..core.validation import not_allowed
from ..model.validity import large_bending_message, unstiffened_validity_messages
from ..numerics.threads import single_blas_thread
from .callables import PyFunction, python_input
from .inputs import (
    blowup_check,
    checked,
    initial_state,
    interval_torque,
    merge_breakpoints,
    motion_input,
    torque_samples,
    vector_function,
)
from .integrators.accelerations import driven_acceleration
from .integrators.base import March
from .integrators.registry import METHODS, fixed_step
from .marching import march_chunks
from .request import MAX_FIXED_STEPS, MAX_OUTPUT_ROWS, MAX_RTOL, checked_request, resolved_method
from .results import SimulationResult

__all__ = ["simulate", "METHODS", "MAX_RTOL", "MAX_OUTPUT_ROWS", "MAX_FIXED_STEPS"]


# ------------------------------------------------------------------------ input modes
@dataclass(frozen=True)
class _Run:
    """What every input mode needs: the model, the output grid, the integrator, the blow-up
    check (:func:`~flexarm_ocp.simulation.inputs.blowup_check`) and the torque clip."""

    model: object
    grid: np.ndarray
    march: March
    check: Callable
    clip: Callable


def _prescribed_torque(run, x0, torque, hold):
    """A constant torque or samples held by ``hold``.

    Sample times are integration breakpoints; the torque is affine on each interval.

    Parameters
    ----------
    run : _Run
    x0 : array_like or None
        As for :func:`simulate`.
    torque : None, float, array_like or tuple
        A constant or samples ``(times, values)``.
    hold : {'zoh', 'linear'}

    Returns
    -------
    x, tau : ndarray
        States and torques on the output grid (up to the last good sample).
    failure : str or None
        When and why the run stopped early.
    """
    times, vals = torque_samples(torque, run.model.n_joints)
    g, mask = merge_breakpoints(run.grid, times)
    tau0, slope = interval_torque(g, times, run.clip(vals), hold)
    x0 = initial_state(run.model, x0, torque0=tau0[0] + slope[0] * g[0])
    X, failure = march_chunks(run.march, "input", run.march.chunk(g.size - 1), g, x0, tau0, slope,
                              run.check)
    seg = np.minimum(np.arange(len(X)), g.size - 2)  # the last point: the last interval
    tau_all = tau0[seg] + slope[seg] * g[:len(X), None]
    return X[mask[:len(X)]], tau_all[mask[:len(X)]], failure


def _digital_controller(run, x0, controller, period):
    """A controller evaluated at t = k·period only, its output held (zero-order hold).

    The control instants are integration breakpoints; one integrator call per period.

    Parameters
    ----------
    run : _Run
    x0 : array_like or None
        As for :func:`simulate`.
    controller : callable
        ``controller(t, x) -> torque``; its ``reset()``, if any, is called first.
    period : float
        Sampling period (s).

    Returns
    -------
    x, tau : ndarray
        States and held torques on the output grid (up to the last good sample).
    failure : str or None
        When and why the run stopped early.
    """
    model, grid, nu = run.model, run.grid, run.model.n_joints
    if hasattr(controller, "reset"):
        controller.reset()
    x0 = initial_state(model, x0, released=False)   # the input at t = 0 depends on x0
    ctrl = vector_function(controller, nu, "controller(t, x)")
    T = grid[-1]
    tc = np.arange(0.0, T * (1 - 1e-12), period)
    g, mask = merge_breakpoints(grid, tc)
    starts = np.searchsorted(g, tc - 2e-9 * T)  # instants were snapped within 1e-9 T
    ends = np.append(starts[1:], g.size - 1)
    K = int(np.max(ends - starts))
    X, held, failure = [x0], np.zeros((g.size, nu)), None
    for k0, k1 in zip(starts, ends):  # one integrator call per control period
        u = run.clip(ctrl(float(g[k0]), X[-1]))
        if not np.all(np.isfinite(u)):
            failure = f"controller(t, x) returned NaN or Inf at t = {g[k0]:.6g} s"
            break
        held[k0:k1 + 1] = u
        rows, failure = march_chunks(run.march, "input", K, g[k0:k1 + 1], X[-1],
                                     np.tile(u, (k1 - k0, 1)), np.zeros((k1 - k0, nu)),
                                     run.check)
        X.extend(rows[1:])
        if failure:
            break
    n = len(X)
    return np.array(X)[mask[:n]], held[:n][mask[:n]], failure


def _continuous_input(run, x0, torque, controller):
    """A Python ``torque(t, x)`` or continuous ``controller(t, x)`` inside the integrator.

    Parameters
    ----------
    run : _Run
    x0 : array_like or None
        As for :func:`simulate`.
    torque : callable or None
        ``torque(t, x)``, used when ``controller`` is None.
    controller : callable or None
        ``controller(t, x)``; its ``reset()``, if any, is called first.

    Returns
    -------
    x, tau : ndarray
        States and applied torques on the output grid (up to the last good sample).
    failure : str or None
        When and why the run stopped early.
    """
    model, grid, nu = run.model, run.grid, run.model.n_joints
    what = "controller(t, x)" if controller is not None else "torque(t, x)"
    fn = vector_function(controller if controller is not None else torque, nu, what)
    if hasattr(controller, "reset"):
        controller.reset()
    x0 = initial_state(model, x0, released=False)   # the input at t = 0 depends on x0
    checked(fn, (0.0, x0), what)
    user = controller if controller is not None else torque
    if hasattr(user, "reset"):   # a controller with state: called back from Python
        cb = PyFunction(what, fn, model.nx, nu)
    else:   # a pure function of (t, x) traces into the graph when it can
        d = 1e-2 * (1.0 + np.abs(x0)) * np.cos(np.arange(x0.size))
        T = grid[-1]
        probes = [(0.0, x0), (0.29 * T, x0 + d), (0.71 * T, x0 - d), (T, x0 + 2 * d)]
        cb = python_input(user, fn, model.nx, nu, what, probes, stacklevel=4,
                          warn=run.march.slow_callbacks)
    zeros = np.zeros((grid.size - 1, nu))
    x, failure = march_chunks(run.march, "callback", run.march.chunk(grid.size - 1), grid, x0,
                              zeros, zeros, run.check, cb)
    tau = np.array([run.clip(fn(ti, xi)) for ti, xi in zip(grid, x)]).reshape(-1, nu)
    return x, tau, failure


def _joint_motion(run, x0, joint_motion):
    """Every joint prescribed; the elastic coordinates obey M_ee a_e = −f_e − M_ej θ̈.

    Parameters
    ----------
    run : _Run
    x0 : array_like or None
        As for :func:`simulate` (its elastic part is used).
    joint_motion : callable, casadi.Function or tuple
        As for :func:`simulate`.

    Returns
    -------
    x, tau : ndarray
        States (prescribed joint states) and drive torques on the output grid (up to the last
        good sample).
    failure : str or None
        When and why the run stopped early.
    """
    model, grid, nu, nq = run.model, run.grid, run.model.n_joints, run.model.nq
    jm, motion = motion_input(joint_motion, nu, grid[-1], run.march.slow_callbacks)
    x0 = initial_state(model, x0, checked(jm, (0.0,), "joint_motion(t)")[:nu], released=False)
    e = model.elastic_indices
    zeros = np.zeros((grid.size - 1, nu))
    Xe, failure = march_chunks(run.march, "joint", run.march.chunk(grid.size - 1), grid,
                               np.r_[x0[e], x0[nq + e]], zeros, zeros, run.check, motion,
                               embed=lambda X: _embed(model, X))
    n_out = Xe.shape[0]
    if isinstance(motion, PyFunction):
        P = np.array([jm(ti) for ti in grid[:n_out]]).reshape(-1, 3 * nu)
    else:  # in-graph motion: one mapped evaluation
        P = np.array(motion.fn.map(n_out)(grid[None, :n_out])).T
    x = _embed(model, Xe, P)
    return x, _drive_torque(model, x, Xe, P), failure


def _embed(model, Xe, P=None):
    """Full states from elastic states and prescribed joint states P = [θ, θ̇, θ̈] (zero
    joint states without P)."""
    ne, nu = model.elastic_indices.size, model.n_joints
    if P is None:
        P = np.zeros((Xe.shape[0], 3 * nu))
    return np.hstack([model.compose(P[:, :nu], Xe[:, :ne]),
                      model.compose(P[:, nu:2 * nu], Xe[:, ne:])])


def _drive_torque(model, x, Xe, P):
    """τ = joint rows of M a + f with a = [θ̈ prescribed; a_e solved]."""
    n, nu = x.shape[0], model.n_joints
    ae = np.array(driven_acceleration(model).map(n)(np.hstack([Xe, P]).T)).T
    a = model.compose(P[:, 2 * nu:], ae)
    r = np.array(model.implicit_dynamics.map(n)(x.T, a.T, np.zeros((nu, n)))).T
    return r[:, model.joint_indices]


# ------------------------------------------------------------------------------ simulate
#: the keywords ``simulate`` took before ``solver=Integrator(...)``; they still work, deprecated
_INTEGRATOR_KEYWORDS = ("method", "rtol", "atol", "step_size", "compiled", "max_deflection")
#: the order in which ``simulate`` took its arguments by position after (model, t_final)
_OLD_POSITIONS = ("x0", "torque", "controller", "joint_motion", "output_dt", "method", "rtol",
                  "atol", "control_period", "hold", "step_size", "saturate", "max_deflection",
                  "compiled", "progress")


def _integrator_keywords(old, new):
    """The deprecated integrator keywords as ``solver=Integrator(...)``; refused beside
    ``solver=``."""
    if new.get("solver") is not None:
        given = ", ".join(f"{k}=" for k in old)
        raise ModelInputError(f"{given} (deprecated) and solver= were both given: give "
                              "solver=Integrator(...) only")
    return dict(new, solver=Integrator(**old))


def _old_progress(callback, event):
    """Call a ``progress(t, t_final)`` callback of an earlier release."""
    if event.kind == "advance":
        callback(event.done, event.total)


@legacy_keywords(_INTEGRATOR_KEYWORDS, _integrator_keywords, positional=_OLD_POSITIONS)
def simulate(model, t_final, *, x0=None, torque=None, controller=None, joint_motion=None,
             output_dt=None, control_period=None, hold="zoh", saturate=False, solver=None,
             progress=None):
    """Simulate the arm forward in time (docs/formulation.md §F9).

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    t_final : float
        Final time (s), > 0.
    x0 : array_like, optional
        None: at rest at zero joint angles in the released start: the links bent so that no
        elastic coordinate accelerates when the joints are let go under the torque's value at
        t = 0 (``model.released_state``; docs/formulation.md §F9); with a controller or a
        ``torque(t, x)`` callable, whose value at t = 0 depends on the state, and with
        ``joint_motion``, the static sag with the joints held.  ``n_joints`` values: joint
        angles, the same start there.  ``nq`` values: coordinates q, zero rates.
        ``nx`` values: the full state [q; q̇].  Joint angles within ±1e6 rad
        (:data:`~flexarm_ocp.simulation.inputs.MAX_ANGLE`).
    torque : float, array_like, tuple or callable, optional
        Joint torques (N m): None (zero); a constant (scalar or one per joint); samples
        ``(times, values)`` held by ``hold``; or ``torque(t, x)`` evaluated continuously.  A
        callable written with arithmetic, numpy functions of scalars or casadi operations is
        traced once on CasADi symbols and, when the trace equals the direct call at a few
        probe points, evaluated inside the integrator
        (:mod:`flexarm_ocp.simulation.tracing`); one that does not trace is called from
        Python, with one ``FlexarmWarning`` saying how to make it fast.  Give a pure function
        of (t, x).
    controller : callable or object, optional
        ``controller(t, x) -> torque``; its ``reset()``, if any, is called first.  With
        ``control_period`` it is evaluated at t = k·period only and its output held (a digital
        controller); otherwise continuously (a plain function is traced as ``torque`` is; an
        object with ``reset()`` is called from Python).
    joint_motion : callable, casadi.Function or tuple, optional
        Every joint prescribed: ``joint_motion(t) -> (angles, rates, accelerations)``; samples
        ``(times, angles)`` (at least 4, from t <= 0) interpolated by a C² cubic spline, the
        last pose held; or a ``casadi.Function`` t → [angles; rates; accelerations].  The
        elastic coordinates obey M_ee a_e = −f_e − M_ej θ̈; ``res.tau`` is the drive torque.
        The initial elastic state comes from ``x0`` (None: static equilibrium at the initial
        angles).
    output_dt : float, optional
        Output spacing (s), default ``max(1e-3, t_final/2000)``; the grid has
        ceil(t_final/output_dt) equal intervals, at most
        :data:`~flexarm_ocp.simulation.request.MAX_OUTPUT_ROWS` rows.  Torque sample times and
        control instants are integration breakpoints but are not reported.
    control_period : float, optional
        Sampling period (s) of ``controller``.
    hold : {'zoh', 'linear'}, optional
        Hold of torque samples; before the first and after the last sample the end value is
        held.  With 'zoh' the torque reported at a sample time is the new value.
    saturate : bool, optional
        Clip applied torques to the links' ``torque_limit`` (default False: unlimited).
    solver : Integrator, optional
        The integrator (:class:`~flexarm_ocp.core.options.Integrator`; None: its defaults).
        ``method`` 'auto' is 'radau5' on the geometrically consistent model and 'cvodes' on
        the paper's unstiffened one; the names, fixed-step or adaptive, are those of
        :data:`~flexarm_ocp.simulation.integrators.registry.METHODS`.  ``rtol`` (at most
        :data:`MAX_RTOL`) and ``atol`` apply to the adaptive methods (default 1e-5, 1e-7 for
        'radau5', 1e-8, 1e-10 for the others; an rtol alone brings atol = rtol/100 for
        'radau5'); ``step_size`` to the fixed-step ones (default ``min(1e-3, output
        spacing)``; refused beyond
        :data:`~flexarm_ocp.simulation.request.MAX_FIXED_STEPS` steps, and a step that does
        not resolve the lowest elastic mode gives a failed run that is not started).
        ``compiled``: 'auto' compiles the stage residuals of 'radau5' when a C compiler is
        found, True the whole right-hand side (not with a Python callable inside);
        ``stats["compiled"]`` says whether compiled code ran.  ``max_deflection``: blow-up
        threshold (m) on every elastic nodal deflection, default each link's length.
    progress : callable, optional
        ``progress(event)``, called with
        ``Progress(task="simulate", kind="advance", done=t, total=t_final)`` after every chunk
        of the march (a sixteenth of the run; with a digital controller every control
        period).  It must be quick.

    Returns
    -------
    SimulationResult
        ``success`` is False when the integrator failed, the state blew up or any state,
        torque, tip or energy became non-finite; the samples before are kept (``t[-1]`` is the
        time reached) and ``message`` says when and why.  With a digital controller the last
        sample reports the torque held over the last period.

    Raises
    ------
    ModelInputError
        For invalid arguments, with a one-line message.
    KeyboardInterrupt
        On Ctrl-C, also inside CasADi's solvers.

    Notes
    -----
    The keywords ``method``, ``rtol``, ``atol``, ``step_size``, ``compiled`` and
    ``max_deflection`` of earlier releases, arguments after ``t_final`` by position and a
    ``progress(t, t_final)`` callback still work, with a ``DeprecationWarning``.  Measured
    speed and accuracy are in docs/validation.md §V16, §V39 and benchmarks/README.md.
    """
    wall0 = time.perf_counter()
    if solver is None:
        solver = Integrator()
    elif not isinstance(solver, Integrator):
        raise not_allowed("solver", solver, "give a flexarm_ocp.Integrator(...)")
    say = reporter("simulate", progress, legacy=_old_progress,
                   legacy_name="progress(t, t_final)")
    with interruptible():   # Ctrl-C stops the run even inside CasADi's solvers
        try:
            return _simulate(model, t_final, x0, torque, controller, joint_motion, output_dt,
                             solver, control_period, hold, saturate, say, wall0)
        except Exception:   # e.g. a SystemError of a C call that a Ctrl-C interrupted
            check_interrupt()
            raise


def _simulate(model, t_final, x0, torque, controller, joint_motion, output_dt, solver,
              control_period, hold, saturate, say, wall0):
    """The body of :func:`simulate` (same arguments; ``say`` its progress reporter, ``wall0``
    its start time)."""
    method, rtol, atol, compiled = resolved_method(model, solver.method, solver.rtol,
                                                   solver.atol, solver.compiled)
    req = checked_request(model, t_final, x0, torque, controller, joint_motion, output_dt,
                          control_period, hold,
                          replace(solver, method=method, rtol=rtol, atol=atol))
    limits = model.torque_limits
    clip = (lambda v: np.clip(v, -limits, limits)) if saturate else (lambda v: v)
    march = req.integrator(model, method, req.rtol, req.atol, req.sub,
                           limits if saturate else None, compiled, req.max_step)
    run = _Run(model, req.grid, march, _reporting(blowup_check(model, req.max_deflection),
                                                  say, req.grid[-1]), clip)
    if req.unresolved:   # a fixed step that would damp the arm's vibration away: not run
        return SimulationResult.from_model(
            model, np.zeros(0), np.zeros((0, model.nx)), np.zeros((0, model.n_joints)),
            success=False, message=req.unresolved, wall_time=time.perf_counter() - wall0,
            t_requested=req.grid[-1], stats={"method": method, "step_size": req.grid[1] / req.sub})
    if joint_motion is not None:
        x, tau, failure = _joint_motion(run, x0, joint_motion)
    elif controller is not None and req.control_period is not None:
        with single_blas_thread():    # a digital loop of small products: no BLAS hand-offs
            x, tau, failure = _digital_controller(run, x0, controller, req.control_period)
    elif controller is not None or callable(torque):
        x, tau, failure = _continuous_input(run, x0, torque, controller)
    else:
        x, tau, failure = _prescribed_torque(run, x0, torque, hold)
    fixed = fixed_step(method)
    stats = {"method": method, "rtol": req.rtol, "atol": req.atol,
             "build_time": march.build_time, "compiled": march.compiled_used,
             "step_size": req.grid[1] / req.sub if fixed else None}
    t_out = req.grid[:x.shape[0]]
    rates = np.abs(x[:, model.nq + model.joint_indices]) if x.size else np.zeros(1)
    with np.errstate(all="ignore"):
        fast = np.max(np.nan_to_num(rates, nan=0.0), initial=0.0)
    for msg in unstiffened_validity_messages(model, fast):
        warnings.warn(msg, FlexarmWarning, stacklevel=user_stacklevel())
    bent = large_bending_message(model, x[:, :model.nq]) if x.size and not failure else None
    if bent:   # a run that blew up says so in its message instead
        warnings.warn(f"{model.arm.name}: {bent}", FlexarmWarning, stacklevel=user_stacklevel())
    res = SimulationResult.from_model(model, t_out, x, tau, t_requested=req.grid[-1])
    bad = _first_non_finite(res)
    if bad is not None:   # the honest end of the run: the last sample where all is finite
        failure = failure or bad[1]
        res = SimulationResult.from_model(model, t_out[:bad[0]], x[:bad[0]], tau[:bad[0]],
                                          t_requested=req.grid[-1])
    if req.unstable:
        failure = f"{failure}; {req.unstable}" if failure else req.unstable
    res.success = failure is None
    res.message = f"reached t = {req.grid[-1]:g} s" if failure is None else failure
    res.wall_time, res.steps, res.stats = (time.perf_counter() - wall0,
                                           march.steps or t_out.size, stats)
    return res


def _reporting(check, say, T):
    """The blow-up check, reporting the time reached to ``say`` after every chunk."""
    if not say.active:
        return check

    def checked_and_reported(X, times):
        bad = check(X, times)
        if bad is None and len(times):
            say("advance", done=float(times[-1]), total=float(T))
        return bad
    return checked_and_reported


def _first_non_finite(res):
    """(index, message) of the first sample with a non-finite state, torque, tip or energy."""
    parts = (("state", res.x), ("torque", res.tau), ("tip position", res.tip_position),
             ("tip deflection", res.tip_deflection[:, None]), ("energy", res.energies))
    ok = np.ones(res.t.size, bool)
    for _, a in parts:
        ok &= np.all(np.isfinite(a), axis=1)
    if ok.all():
        return None
    i = int(np.argmin(ok))
    what = next(n for n, a in parts if not np.all(np.isfinite(a[i])))
    return i, f"the {what} became non-finite at t = {res.t[i]:.6g} s"
