"""Forward simulation of a :class:`~flexarm_ocp.model.FlexibleArmModel`: :func:`simulate`.

:func:`simulate` checks its arguments (:func:`_checked_request`), runs the request in its input
mode — prescribed torque (:func:`_prescribed_torque`), digital controller
(:func:`_digital_controller`), continuous callable (:func:`_continuous_input`) or prescribed
joint motion (:func:`_joint_motion`), each giving states and torques on the output grid — and
builds the :class:`~flexarm_ocp.simulation.results.SimulationResult`.  The integrators are in
:mod:`flexarm_ocp.simulation.integrators`, the chunked march in
:mod:`flexarm_ocp.simulation.marching` (docs/formulation.md §F9).
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..core.errors import FlexarmWarning, ModelInputError
from ..core.interrupt import interruptible
from ..core.validation import callable_or_none, not_allowed, one_line, positive
from ..model.validity import unstiffened_validity_messages
from .inputs import (PyFunction, blowup_check, checked, initial_state, interval_torque,
                     merge_breakpoints, motion_input, torque_samples, vector_function)
from .integrators import METHODS, March, driven_acceleration, integrator_class
from .marching import chunk_length, march_chunks
from .results import SimulationResult

__all__ = ["simulate", "METHODS", "MAX_RTOL"]

#: the largest relative tolerance of the adaptive methods
MAX_RTOL = 1e-2


# ------------------------------------------------------------------ checked arguments
@dataclass(frozen=True)
class _Request:
    """The checked numbers of a :func:`simulate` call."""

    grid: np.ndarray              # output times 0..T
    integrator: type              # the March subclass of the method
    sub: int                      # fixed steps per output interval (1: adaptive)
    rtol: float
    atol: float
    control_period: float | None
    max_deflection: float | None


def _checked_request(model, t_final, torque, controller, joint_motion, output_dt, method,
                     rtol, atol, control_period, hold, step_size, max_deflection):
    """Check the arguments of :func:`simulate` (those the input modes do not parse).

    Parameters
    ----------
    model, t_final, torque, controller, joint_motion, output_dt, method, rtol, atol, \
control_period, hold, step_size, max_deflection
        As for :func:`simulate`.

    Returns
    -------
    _Request

    Raises
    ------
    ModelInputError
        For an invalid argument, with a one-line message.
    """
    if not all(hasattr(model, a) for a in ("forward_dynamics", "implicit_dynamics", "nx")):
        raise not_allowed("model", model, "must be a FlexibleArmModel")
    T = positive(t_final, "t_final")
    dt = max(1e-3, T / 2000) if output_dt is None else positive(output_dt, "output_dt")
    integrator = integrator_class(method)
    rtol, atol = positive(rtol, "rtol"), positive(atol, "atol")
    if rtol > MAX_RTOL:
        raise not_allowed("rtol", rtol, f"must be at most {MAX_RTOL:g} (a larger relative "
                          "tolerance leaves no correct digit)")
    given = [n for n, v in (("torque", torque), ("controller", controller),
                            ("joint_motion", joint_motion)) if v is not None]
    if len(given) > 1:
        raise ModelInputError(one_line("give at most one of torque, controller and "
                                       f"joint_motion, not {given}"))
    callable_or_none(controller, "controller", "controller(t, x)")
    if not isinstance(joint_motion, tuple):  # tuples are samples, checked by motion_input
        callable_or_none(joint_motion, "joint_motion", "joint_motion(t)")
    if control_period is not None:
        control_period = positive(control_period, "control_period")
        if controller is None:
            raise ModelInputError("control_period needs a controller")
    if hold not in ("zoh", "linear"):
        raise not_allowed("hold", hold, "use 'zoh' or 'linear'")
    dmax = None if max_deflection is None else positive(max_deflection, "max_deflection")
    grid = np.linspace(0.0, T, max(1, math.ceil(T / dt - 1e-9)) + 1)
    sub = 1
    if integrator.fixed_step(method):
        step = min(1e-3, grid[1]) if step_size is None else positive(step_size, "step_size")
        sub = max(1, math.ceil(grid[1] / step - 1e-9))  # fixed steps per output interval
    elif step_size is not None:
        raise not_allowed("step_size", step_size, f"method {method!r} chooses its own steps "
                          "(set rtol/atol); step_size applies to the fixed-step methods "
                          "radau, rosenbrock and rk4")
    integrator.check_allowed(model, torque, controller, control_period, joint_motion)
    return _Request(grid, integrator, sub, rtol, atol, control_period, dmax)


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
    X, failure = march_chunks(run.march, "input", chunk_length(g.size - 1), g, x0, tau0, slope,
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
    zeros = np.zeros((grid.size - 1, nu))
    x, failure = march_chunks(run.march, "callback", chunk_length(grid.size - 1), grid, x0,
                              zeros, zeros, run.check, PyFunction(what, fn, model.nx, nu))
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
    jm, motion = motion_input(joint_motion, nu)
    x0 = initial_state(model, x0, checked(jm, (0.0,), "joint_motion(t)")[:nu])
    e = model.elastic_indices
    zeros = np.zeros((grid.size - 1, nu))
    Xe, failure = march_chunks(run.march, "joint", chunk_length(grid.size - 1), grid,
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
             output_dt=None, method="cvodes", rtol=1e-8, atol=1e-10, control_period=None,
             hold="zoh", step_size=None, saturate=False, max_deflection=None, compiled=False):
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
        ``nx`` values: the full state [q; q̇].
    torque : float, array_like, tuple or callable, optional
        Joint torques (N m): None (zero); a constant (scalar or one per joint); samples
        ``(times, values)`` held by ``hold``; or ``torque(t, x)`` evaluated continuously.
    controller : callable or object, optional
        ``controller(t, x) -> torque``; its ``reset()``, if any, is called first.  With
        ``control_period`` it is evaluated at t = k*period only and its output held (zero-order
        hold, as a digital controller); otherwise continuously.
    joint_motion : callable, casadi.Function or tuple, optional
        ``joint_motion(t) -> (angles, rates, accelerations)`` prescribes every joint; or
        samples ``(times, angles)`` (at least 4, from t <= 0), interpolated by a C² cubic
        spline evaluated inside the integrator (much faster than a Python callable), the last
        pose held after the last sample; or a ``casadi.Function`` t → [angles; rates;
        accelerations], also evaluated inside the integrator (e.g.
        ``profiles.spin_up(..., casadi=True)``).  The
        elastic coordinates obey M_ee a_e = −f_e − M_ej θ̈ and ``res.tau`` is the drive torque,
        the joint rows of M a + f.  The output holds the prescribed joint states; the initial
        elastic state comes from ``x0`` (None: static equilibrium at the initial angles).
    output_dt : float, optional
        Output spacing (s), default ``max(1e-3, t_final/2000)``.  The grid has
        N = ceil(t_final/output_dt) equal intervals.  Torque sample times and control instants
        are integration breakpoints but are not reported.
    method : {'cvodes', 'adams', 'idas', 'radau5', 'rosenbrock', 'rk4', 'radau'}, optional
        Adaptive: 'cvodes' (default; variable-order BDF, stiff, exact Jacobian), 'adams'
        (CVODES Adams-Moulton: fewer steps when undamped high modes, not stiffness, limit the
        step) and 'idas' (BDF); they resolve every finite-element mode to ``rtol``.
        'radau5' (:mod:`flexarm_ocp.simulation.radau5`: adaptive Radau IIA of order 5 in the
        manner of RADAU5, numeric linear algebra, any number of coordinates, Python callables
        called directly) weights velocity errors by the step, so its L-stable steps damp
        element modes the positions do not see at ``rtol`` (docs/formulation.md §F9): two-link
        arm under gravity, 8 elements per link, 1.5 s: 0.3–1.2 s at rtol 1e-4–1e-5 with the
        tip within 1e-5 m, where cvodes takes 18–95 s.  Where the damped modes matter (the seed
        arm released from its static equilibrium) it needs rtol ≤ 1e-6 and is no faster than
        cvodes (benchmarks/bench_radau5.py).  Fixed
        step ``step_size``: 'rosenbrock' (linearly implicit, L-stable, order 5) damps modes
        with ω·step ≫ 1 numerically and may fail on violent transients; 'rk4' (explicit) is
        only for non-stiff models (ω_max·step < 2.8); 'radau'
        (:mod:`flexarm_ocp.simulation.radau`: Radau IIA, order 5, L-stable, on the implicit
        equations; with ``compiled=True`` the fastest method here, seed arm 8 elements 10 s at
        1 ms: 0.2 s, tip within 3e-6 m).
        The fixed-step methods resolve the modes their step resolves and damp the others;
        where those carry much energy (the default start below: released from the static
        equilibrium) that changes the motion, so check against an adaptive run.  'radau'
        retries an interval whose Newton iteration does not converge with up to 64 times
        smaller steps; it cannot call Python (no ``torque(t, x)``, no continuous controller).
    rtol, atol : float, optional
        Tolerances of the adaptive methods (rtol at most :data:`MAX_RTOL` = 1e-2).
    control_period : float, optional
        Sampling period (s) of ``controller``.
    hold : {'zoh', 'linear'}, optional
        Hold of torque samples; before the first and after the last sample the end value is
        held.  With 'zoh' the torque reported at a sample time is the new value.
    step_size : float, optional
        Step of the fixed-step methods (s); default ``min(1e-3, output spacing)``.  Refused
        with an adaptive method, which chooses its own steps.
    saturate : bool, optional
        Clip applied torques to the links' ``torque_limit`` (default False: unlimited).
    max_deflection : float, optional
        Blow-up threshold (m) on every elastic nodal deflection; default each link's length.
    compiled : bool, optional
        Evaluate the right-hand side and its Jacobian as C compiled with the system compiler
        (:mod:`flexarm_ocp.numerics.compiling`; cached on disk, about 1 s to compile at 8
        elements the first time): 2.3× faster on the seed arm at 8 elements.  A right-hand
        side that calls Python — torque(t, x), a continuous controller, a callable joint motion
        — is not compiled (a digital controller's is: the controller runs between integrator
        calls).
        ``stats["compiled"]`` says whether compiled code ran.

    Returns
    -------
    SimulationResult
        ``success`` is False when the integrator failed or the state blew up (non-finite, or a
        nodal deflection beyond the threshold); the samples before are kept and ``message``
        says when and why.  With a digital controller the last sample reports the torque held
        over the last period.

    Raises
    ------
    ModelInputError
        For invalid arguments, with a one-line message.
    """
    wall0 = time.perf_counter()
    req = _checked_request(model, t_final, torque, controller, joint_motion, output_dt, method,
                           rtol, atol, control_period, hold, step_size, max_deflection)
    limits = model.torque_limits
    clip = (lambda v: np.clip(v, -limits, limits)) if saturate else (lambda v: v)
    march = req.integrator(model, method, req.rtol, req.atol, req.sub,
                           limits if saturate else None, bool(compiled))
    run = _Run(model, req.grid, march, blowup_check(model, req.max_deflection), clip)
    with interruptible():   # Ctrl-C stops the run even inside CasADi's integrators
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
    ok = failure is None
    rates = np.abs(x[:, model.nq + model.joint_indices]) if x.size else np.zeros(1)
    for msg in unstiffened_validity_messages(model, np.max(rates, initial=0.0)):
        warnings.warn(msg, FlexarmWarning, stacklevel=2)
    return SimulationResult.from_model(model, t_out, x, tau, success=ok,
                                       message=f"reached t = {req.grid[-1]:g} s" if ok
                                       else failure,
                                       wall_time=time.perf_counter() - wall0,
                                       steps=march.steps or t_out.size, stats=stats)
