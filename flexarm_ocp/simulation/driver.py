"""Forward simulation of a :class:`~flexarm_ocp.model.FlexibleArmModel`: :func:`simulate`.

:func:`simulate` checks its arguments
(:func:`~flexarm_ocp.simulation.request.checked_request`), runs the request in its input
mode — prescribed torque (:func:`_prescribed_torque`), digital controller
(:func:`_digital_controller`), continuous callable (:func:`_continuous_input`) or prescribed
joint motion (:func:`_joint_motion`), each giving states and torques on the output grid — and
builds the :class:`~flexarm_ocp.simulation.results.SimulationResult`.  The integrators are in
:mod:`flexarm_ocp.simulation.integrators`, the chunked march in
:mod:`flexarm_ocp.simulation.marching` (docs/formulation.md §F9).
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..core.errors import FlexarmWarning
from ..core.interrupt import check as check_interrupt
from ..core.interrupt import interruptible
from ..core.validation import callable_or_none
from ..model.validity import large_bending_message, unstiffened_validity_messages
from .callables import PyFunction, python_input
from .inputs import (blowup_check, checked, initial_state, interval_torque, merge_breakpoints,
                     motion_input, torque_samples, vector_function)
from .integrators import METHODS, March, driven_acceleration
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
    x0 = initial_state(run.model, x0)
    times, vals = torque_samples(torque, run.model.n_joints)
    g, mask = merge_breakpoints(run.grid, times)
    tau0, slope = interval_torque(g, times, run.clip(vals), hold)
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
    x0 = initial_state(model, x0)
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
    x0 = initial_state(model, x0)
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
    x0 = initial_state(model, x0, checked(jm, (0.0,), "joint_motion(t)")[:nu])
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
def simulate(model, t_final, x0=None, torque=None, controller=None, joint_motion=None,
             output_dt=None, method="auto", rtol=None, atol=None, control_period=None,
             hold="zoh", step_size=None, saturate=False, max_deflection=None, compiled="auto",
             progress=None):
    """Simulate the arm forward in time.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    t_final : float
        Final time (s), > 0.
    x0 : array_like, optional
        None: at rest at zero joint angles in the static equilibrium under gravity (the joints
        are then released unless a torque holds them).  ``n_joints`` values: joint angles, at
        rest in the static equilibrium there.  ``nq`` values: coordinates q, zero rates.
        ``nx`` values: the full state [q; q̇].  Joint angles within ±1e6 rad
        (:data:`~flexarm_ocp.simulation.inputs.MAX_ANGLE`).
    torque : float, array_like, tuple or callable, optional
        Joint torques (N m): None (zero); a constant (scalar or one per joint); samples
        ``(times, values)`` held by ``hold``; or ``torque(t, x)`` evaluated continuously.  Any
        finite torque is accepted; one that makes the state diverge ends the run as a failure
        (below).  A callable written with arithmetic, numpy functions of scalars (``np.sin``,
        ``np.where``, ``np.clip``) or casadi operations is traced once on CasADi symbols (t a
        scalar symbol, x a numpy array of them, so ``K @ x`` and ``x[i]`` work) and, when the
        traced expression equals the direct call at a few probe points, evaluated inside the
        integrator (:mod:`flexarm_ocp.simulation.tracing`; 15x faster on 20 s of the lab rig).
        One that does not trace (``if`` on values, ``float(t)``, numpy-only calls) is called
        from Python at every evaluation of the dynamics, with one ``FlexarmWarning`` saying how
        to make it fast.  It is called a few more times (on symbols and at the probes): give a
        pure function of (t, x).
    controller : callable or object, optional
        ``controller(t, x) -> torque``; its ``reset()``, if any, is called first.  With
        ``control_period`` it is evaluated at t = k*period only and its output held (zero-order
        hold, as a digital controller); otherwise continuously, and then a plain function
        (without ``reset``) is traced as ``torque`` is (above); a controller object with
        ``reset()`` keeps its state and is called from Python.
    joint_motion : callable, casadi.Function or tuple, optional
        ``joint_motion(t) -> (angles, rates, accelerations)`` prescribes every joint; or
        samples ``(times, angles)`` (at least 4, from t <= 0), interpolated by a C² cubic
        spline evaluated inside the integrator, the last pose held after the last sample; or a
        ``casadi.Function`` t → [angles; rates; accelerations], also evaluated inside the
        integrator (e.g. ``profiles.spin_up(..., casadi=True)``).  A Python callable is traced
        as ``torque`` is (above) and, when that fails, called from Python.  The
        elastic coordinates obey M_ee a_e = −f_e − M_ej θ̈ and ``res.tau`` is the drive torque,
        the joint rows of M a + f.  The output holds the prescribed joint states; the initial
        elastic state comes from ``x0`` (None: static equilibrium at the initial angles).
    output_dt : float, optional
        Output spacing (s), default ``max(1e-3, t_final/2000)``.  The grid has
        N = ceil(t_final/output_dt) equal intervals, at most
        :data:`~flexarm_ocp.simulation.request.MAX_OUTPUT_ROWS` = 1,000,000 rows (0.27 GB of
        states for the 8-element paper arm; a larger grid is refused at once).  Torque sample
        times and control instants are integration breakpoints but are not reported.
    method : {'auto', 'cvodes', 'adams', 'idas', 'radau5', 'rosenbrock', 'rk4', 'radau'}, optional
        'auto' (default): 'radau5' for the geometrically consistent model (either stiffening),
        'cvodes' for the paper's unstiffened model (the paper's run as published).  On free
        swings from rest the default reaches a converged reference within 1e-5 m in less
        time than Exudyn's
        generalized-α needs for the same accuracy (seed arm 8 elements 2 s: 5.4e-6 m in
        0.38 s against 0.92 s; two-link arm under gravity, 2 × 8 elements, 1.5 s: 1.6e-6 m in
        0.28 s against 0.85 s; 1.6–3.9× on nine arms of 1–3 links and 4–16 elements;
        docs/validation.md §V39).  The first run of an arm also compiles (about 1–4 s).
        Adaptive: 'cvodes' (variable-order BDF, stiff, exact Jacobian), 'adams' (CVODES
        Adams-Moulton: fewer steps when undamped high modes, not stiffness, limit the step)
        and 'idas' (BDF); they resolve every finite-element mode to ``rtol``.
        'radau5' (:mod:`flexarm_ocp.simulation.radau5`: adaptive Radau IIA of order 5 in the
        manner of RADAU5, numeric linear algebra, any number of coordinates, Python callables
        called directly) weights velocity errors by the step, so its L-stable steps damp
        element modes the positions do not see at ``rtol`` (docs/formulation.md §F9): the
        positions are accurate to the tolerance, the elastic rates of unresolved modes are not
        (they are damped).  Where the damped modes matter (the seed arm released from its
        static equilibrium, which excites every mode) it takes many more steps.  Fixed
        step ``step_size``: 'rosenbrock' (linearly implicit, L-stable, order 5) damps modes
        with ω·step ≫ 1 numerically and may fail on violent transients; 'rk4' (explicit) is
        only for non-stiff models (ω_max·step < 2.8); 'radau'
        (:mod:`flexarm_ocp.simulation.radau`: Radau IIA, order 5, L-stable, on the implicit
        equations; with ``compiled=True`` seed arm 8 elements 10 s at 1 ms: 0.2 s, tip within
        3e-6 m).
        The fixed-step methods resolve the modes their step resolves and damp the others;
        where those carry much energy (the default start below: released from the static
        equilibrium) that changes the motion, so check against an adaptive run.  'radau'
        retries an interval whose Newton iteration does not converge with up to 64 times
        smaller steps; it cannot call Python (no ``torque(t, x)``, no continuous controller,
        a ``joint_motion(t)`` only when it traces).
    rtol, atol : float, optional
        Tolerances of the adaptive methods (rtol at most :data:`MAX_RTOL` = 1e-2).  Default
        rtol 1e-5, atol 1e-7 for 'radau5' (RADAU5 applies 0.1 rtol^(2/3) per step), 1e-8 and
        1e-10 for the others; an rtol given alone comes with atol = rtol/100 for 'radau5',
        1e-10 for the others.
    control_period : float, optional
        Sampling period (s) of ``controller``.
    hold : {'zoh', 'linear'}, optional
        Hold of torque samples; before the first and after the last sample the end value is
        held.  With 'zoh' the torque reported at a sample time is the new value.
    step_size : float, optional
        Step of the fixed-step methods (s); default ``min(1e-3, output spacing)``.  Refused
        with an adaptive method, which chooses its own steps; refused when the run would take
        more than :data:`~flexarm_ocp.simulation.request.MAX_FIXED_STEPS` = 10,000,000 steps
        ('radau': more than 1000 per output interval).  A step that does not resolve the arm's
        lowest elastic mode at the initial configuration (ω₁·step > 0.5, clamped frequencies
        for a joint motion: the L-stable methods would damp the vibration away or diverge)
        gives a failed result that was not started (no samples); 'rk4' beyond its stability
        bound for the highest mode (ω_max·step > 2.78) a failed run.  Both messages give the
        reason and the largest allowed step.
    saturate : bool, optional
        Clip applied torques to the links' ``torque_limit`` (default False: unlimited).
    max_deflection : float, optional
        Blow-up threshold (m) on every elastic nodal deflection; default each link's length.
    compiled : bool or 'auto', optional
        'auto' (default): with 'radau5' and a C compiler on PATH, its stage residuals — the one
        function every Newton iteration calls — are compiled at -O1 (about 1 s the first time
        for an arm, cached on disk; 0.95 s for the seed arm with exact kinematics at 8
        elements); otherwise nothing is compiled.  True: the whole right-hand side and its
        Jacobian as C compiled with the system compiler
        (:mod:`flexarm_ocp.numerics.compiling`; cached on disk): 2.3× faster with 'cvodes' on
        the seed arm at 8 elements.  A right-hand side that calls Python — torque(t, x), a
        continuous controller, a callable joint motion — is not compiled (a digital
        controller's is: the controller runs between integrator calls).
        ``stats["compiled"]`` says whether compiled code ran.  A traced callable is not
        compiled (it would be compiled anew on every run).
    progress : callable, optional
        ``progress(t, t_final)``, called with the time reached after every chunk of the march
        (a sixteenth of the run, for 'radau' at most 1000 steps; with a digital controller
        every control period); the command line's progress line uses it.  It must be quick.

    Returns
    -------
    SimulationResult
        ``success`` is False when the integrator failed, the state blew up (a nodal deflection
        beyond the threshold, or rates beyond floating point range) or any state, torque, tip
        or energy became non-finite; the samples before are kept (``t[-1]`` is the time
        reached; ``summary()`` reports it as ``t_reached`` beside the requested ``t_final``)
        and ``message`` says when and why, with the deflection reached.  What CasADi's solvers
        print is not shown; what matters of it is in ``message``.  With a digital controller
        the last sample reports the torque held over the last period.

    Raises
    ------
    ModelInputError
        For invalid arguments, with a one-line message.
    KeyboardInterrupt
        On Ctrl-C, also inside CasADi: measured within 1.5 ms in cvodes, radau5, the digital
        controller loop and Python callbacks, within 0.33 s in 'radau' (8 elements).
    """
    wall0 = time.perf_counter()
    with interruptible():   # Ctrl-C stops the run even inside CasADi's solvers
        try:
            return _simulate(model, t_final, x0, torque, controller, joint_motion, output_dt,
                             method, rtol, atol, control_period, hold, step_size, saturate,
                             max_deflection, compiled, progress, wall0)
        except Exception:   # e.g. a SystemError of a C call that a Ctrl-C interrupted
            check_interrupt()
            raise


def _simulate(model, t_final, x0, torque, controller, joint_motion, output_dt, method, rtol,
              atol, control_period, hold, step_size, saturate, max_deflection, compiled,
              progress, wall0):
    """The body of :func:`simulate` (same arguments; ``wall0`` its start time)."""
    method, rtol, atol, compiled = resolved_method(model, method, rtol, atol, compiled)
    req = checked_request(model, t_final, x0, torque, controller, joint_motion, output_dt,
                          method, rtol, atol, control_period, hold, step_size, max_deflection)
    callable_or_none(progress, "progress", "progress(t, t_final)")
    limits = model.torque_limits
    clip = (lambda v: np.clip(v, -limits, limits)) if saturate else (lambda v: v)
    march = req.integrator(model, method, req.rtol, req.atol, req.sub,
                           limits if saturate else None, compiled)
    run = _Run(model, req.grid, march, _reporting(blowup_check(model, req.max_deflection),
                                                  progress, req.grid[-1]), clip)
    if req.unresolved:   # a fixed step that would damp the arm's vibration away: not run
        return SimulationResult.from_model(
            model, np.zeros(0), np.zeros((0, model.nx)), np.zeros((0, model.n_joints)),
            success=False, message=req.unresolved, wall_time=time.perf_counter() - wall0,
            t_requested=req.grid[-1], stats={"method": method, "step_size": req.grid[1] / req.sub})
    if joint_motion is not None:
        x, tau, failure = _joint_motion(run, x0, joint_motion)
    elif controller is not None and req.control_period is not None:
        x, tau, failure = _digital_controller(run, x0, controller, req.control_period)
    elif controller is not None or callable(torque):
        x, tau, failure = _continuous_input(run, x0, torque, controller)
    else:
        x, tau, failure = _prescribed_torque(run, x0, torque, hold)
    fixed = req.integrator.fixed_step(method)
    stats = {"method": method, "rtol": req.rtol, "atol": req.atol,
             "build_time": march.build_time, "compiled": march.compiled_used,
             "step_size": req.grid[1] / req.sub if fixed else None}
    t_out = req.grid[:x.shape[0]]
    rates = np.abs(x[:, model.nq + model.joint_indices]) if x.size else np.zeros(1)
    with np.errstate(all="ignore"):
        fast = np.max(np.nan_to_num(rates, nan=0.0), initial=0.0)
    for msg in unstiffened_validity_messages(model, fast):
        warnings.warn(msg, FlexarmWarning, stacklevel=3)
    bent = large_bending_message(model, x[:, :model.nq]) if x.size and not failure else None
    if bent:   # a run that blew up says so in its message instead
        warnings.warn(f"{model.arm.name}: {bent}", FlexarmWarning, stacklevel=3)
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


def _reporting(check, progress, T):
    """The blow-up check, reporting the time reached to ``progress`` after every chunk."""
    if progress is None:
        return check

    def checked_and_reported(X, times):
        bad = check(X, times)
        if bad is None and len(times):
            progress(float(times[-1]), float(T))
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
