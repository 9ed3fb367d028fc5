"""Input parsing of :func:`flexarm_ocp.simulation.driver.simulate`: initial state, torque
samples and their hold, prescribed joint motion (callable, casadi.Function or spline samples),
with one-line errors (:mod:`flexarm_ocp.core.validation`); the blow-up check of simulated
states.  The callbacks inside the integrators' graphs are in :mod:`.callables`."""
from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

from ..core.errors import FlexarmError, FlexarmWarning, ModelInputError
from ..core.legacy import user_stacklevel
from ..core.validation import not_allowed, one_line, show
from ..model.validity import nodal_deflection_rows
from .callables import InGraph, python_input

#: largest |joint angle| of an initial state (rad): beyond, a double cannot resolve the angle
#: to better than 1e-10 rad (about 160,000 turns)
MAX_ANGLE = 1e6


def initial_state(model, x0, angles0=None, torque0=None, released=True):
    """The full initial state [q; q̇] from what the user gave.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    x0 : array_like or None
        None (the released start at ``angles0``), ``n_joints`` joint angles (the released
        start there), ``nq`` coordinates (at rest) or the ``nx`` values of the state.
    angles0 : array_like, optional
        Joint angles of the start when ``x0`` is None (default zeros).
    torque0 : array_like, optional
        Joint torques at t = 0 (default zeros), for the released start.
    released : bool, optional
        True: at rest with no elastic acceleration under ``torque0``
        (:func:`~flexarm_ocp.model.release.released_state`); False: the static sag with the
        joints held (prescribed joint motion, or a controller whose first torque depends on
        the start).

    Returns
    -------
    ndarray (nx,)

    Raises
    ------
    ModelInputError
        If ``x0`` is not numbers, not finite, of another length, or has a joint angle beyond
        :data:`MAX_ANGLE`.
    """
    def at_rest(angles):
        if released:
            try:
                return model.released_state(angles, torque0).x.copy()
            except FlexarmError as exc:   # e.g. a torque that overflows the equations
                warnings.warn(f"{exc}; starting from the static sag instead", FlexarmWarning,
                              stacklevel=user_stacklevel())
        return model.static_equilibrium(angles).x.copy()

    if x0 is None:
        return at_rest(angles0)
    try:
        v = np.atleast_1d(np.asarray(x0, dtype=float)).ravel()
    except (TypeError, ValueError):
        raise not_allowed("x0", x0, "must be numbers") from None
    if not np.all(np.isfinite(v)):
        raise ModelInputError("x0 contains NaN or infinite values")
    angles = v if v.size == model.n_joints else v[model.joint_indices] if v.size in (
        model.nq, model.nx) else np.zeros(0)
    if np.any(np.abs(angles) > MAX_ANGLE):
        raise not_allowed("x0: joint angle", float(angles[np.argmax(np.abs(angles))]),
                          f"joint angles must be within +-{MAX_ANGLE:g} rad (beyond, a double "
                          "cannot resolve the angle)")
    if v.size == model.n_joints:
        return at_rest(v)
    if v.size in (model.nq, model.nx):
        return np.concatenate([v, np.zeros(model.nx - v.size)])
    raise ModelInputError(f"x0 has {v.size} values: give {model.n_joints} joint angles, "
                          f"{model.nq} coordinates q, or the full state of {model.nx} values")


def vector_function(fn, n, what, repeat=True, needs=None):
    """A user callable wrapped so that it returns a float vector of length n.

    Parameters
    ----------
    fn : callable
        The user's function.
    n : int
        Values it must return (a single value is repeated n times when ``repeat``).
    what : str
        How it is called, for messages (e.g. ``"controller(t, x)"``).
    repeat : bool, optional
        Whether a single value stands for all n (one torque for every joint); False where the
        values mean different things (a joint motion's angles, rates and accelerations).
    needs : str, optional
        What the n values are, for the message of a wrong count.

    Returns
    -------
    callable
        Same arguments as ``fn``; raises ModelInputError for another count.
    """
    def wrapped(*args):
        value = fn(*args)
        try:
            out = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
        except (TypeError, ValueError):
            raise ModelInputError(f"{what} returned {show(value)}: must return numbers, one "
                                  f"per joint ({n})") from None
        out = np.repeat(out, n) if repeat and out.size == 1 else out
        if out.size != n:
            raise ModelInputError(f"{what} returned {out.size} values; the model needs {n}"
                                  + (f" ({needs})" if needs else ""))
        return out
    return wrapped


def checked(fn, args, what):
    """``fn(*args)``, refused unless finite.

    Parameters
    ----------
    fn : callable
        The function.
    args : tuple
        Its arguments, the time first.
    what : str
        How it is called, for the message.

    Returns
    -------
    ndarray

    Raises
    ------
    ModelInputError
        If the output holds NaN or infinite values.
    """
    out = fn(*args)
    if not np.all(np.isfinite(out)):
        raise ModelInputError(f"{what} returned NaN or infinite values at t = {args[0]:g} s")
    return out


def torque_samples(torque, nu):
    """Torque samples from a constant or from ``(times, values)``.

    Parameters
    ----------
    torque : None, float, array_like or tuple
        None (zero), a constant (scalar or one per joint) or samples ``(times, values)``.
    nu : int
        Number of joints.

    Returns
    -------
    times : ndarray (n,)
        Strictly increasing sample times (one zero time for a constant).
    values : ndarray (n, nu)

    Raises
    ------
    ModelInputError
        For anything else, a wrong count or non-finite values.
    """
    if not (isinstance(torque, tuple) and len(torque) == 2):
        try:
            c = np.atleast_1d(np.asarray(0.0 if torque is None else torque, float)).ravel()
        except (TypeError, ValueError):
            raise not_allowed("torque", torque, "give a number, one per joint, (times, values) "
                              "samples or a callable torque(t, x)") from None
        c = np.repeat(c, nu) if c.size == 1 else c
        if c.size != nu or not np.all(np.isfinite(c)):
            raise not_allowed("torque", c, f"give one finite value per joint ({nu})")
        return np.zeros(1), c[None, :]
    times, vals = _sample_table(torque, "torque = (times, values): values")
    vals = np.repeat(vals, nu, axis=1) if vals.shape[1] == 1 else vals
    if vals.shape[1] != nu or times.size == 0:
        raise ModelInputError(f"torque samples have {vals.shape[1]} values per time; the model "
                              f"has {nu} joints")
    _check_samples(times, vals, "torque")
    return times, vals


def _sample_table(pair, what):
    """(times, values) as a float vector and a float table with one row per time."""
    try:
        times = np.asarray(pair[0], dtype=float).ravel()
        return times, np.asarray(pair[1], dtype=float).reshape(times.size, -1)
    except (TypeError, ValueError):
        raise ModelInputError(f"{what} must have one row (of one value per joint) per time") \
            from None


def _check_samples(times, values, what):
    """Samples must be finite with strictly increasing times."""
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(values))):
        raise ModelInputError(f"{what} samples contain NaN or infinite values")
    if np.any(np.diff(times) <= 0):
        raise ModelInputError(f"{what} sample times must be strictly increasing")


class _SplineMotion(InGraph):
    """Prescribed joint motion from samples: a C² cubic spline through the angles (CasADi's
    B-spline interpolant), its rates and accelerations by AD; the last pose is held after the
    last sample."""

    def __init__(self, times, angles):
        t = ca.MX.sym("t")
        tc = ca.fmin(ca.fmax(t, times[0]), times[-1])
        moving = ca.if_else(t < times[-1], 1.0, 0.0)
        cols = []
        for k in range(angles.shape[1]):
            spline = ca.interpolant(f"joint_motion_{k}", "bspline", [times], angles[:, k])
            th = spline(tc)
            d1 = ca.jacobian(th, t)  # zero outside [times[0], times[-1]] (clamped argument)
            cols.append((th, moving * d1, moving * ca.jacobian(d1, t)))
        out = ca.vertcat(*[c[0] for c in cols], *[c[1] for c in cols], *[c[2] for c in cols])
        super().__init__(ca.Function("joint_motion", [t], [out]), "joint_motion samples")


def motion_input(joint_motion, nu, t_final=1.0, warn=True):
    """A prescribed joint motion in any form :func:`~flexarm_ocp.simulation.driver.simulate`
    accepts.

    Parameters
    ----------
    joint_motion : casadi.Function, callable or tuple
        A casadi.Function t -> [θ; θ̇; θ̈], a Python ``joint_motion(t) -> (angles, rates,
        accelerations)`` or samples ``(times, angles)``.
    nu : int
        Number of joints.
    t_final : float, optional
        End of the run (s): a Python callable is traced and checked over [0, t_final].
    warn : bool, optional
        Warn when a Python callable does not trace.

    Returns
    -------
    numeric : callable
        t -> flat ndarray [θ; θ̇; θ̈] (3 nu values).
    callback : object
        The motion for the integrators' graphs: an :class:`~.callables.InGraph` (a
        casadi.Function, samples or a traced Python callable) or a
        :class:`~.callables.PyFunction` (a callable that does not trace).

    Raises
    ------
    ModelInputError
        For a casadi.Function of another shape or invalid samples.
    """
    if isinstance(joint_motion, ca.Function):
        return _motion_function(joint_motion, nu)
    if callable(joint_motion):
        def flat(t):
            return np.concatenate([np.atleast_1d(np.asarray(v, float)).ravel()
                                   for v in joint_motion(t)])
        numeric = vector_function(flat, 3 * nu, "joint_motion(t)", repeat=False,
                                  needs="angles, rates and accelerations of each joint")
        numeric(0.0)   # a wrong count is refused before any tracing
        probes = [(f * t_final,) for f in (0.0, 0.13, 0.29, 0.5, 0.71, 0.87, 1.0)]
        return numeric, python_input(joint_motion, numeric, 0, 3 * nu, "joint_motion(t)",
                                     probes, stacklevel=5, warn=warn)
    return _motion_samples(joint_motion, nu)


def _motion_function(fn, nu):
    """(numeric joint_motion(t), in-graph callback) from a casadi.Function of t."""
    if fn.n_in() != 1 or fn.numel_in(0) != 1 or sum(fn.numel_out(i)
                                                    for i in range(fn.n_out())) != 3 * nu:
        raise ModelInputError(one_line(
            f"joint_motion = {fn.name()!r}: a casadi.Function must map t (one input) to "
            f"{3 * nu} values (angles, rates, accelerations of {nu} joint(s))"))
    t = ca.MX.sym("t")
    out = fn.call([t])
    cb = InGraph(ca.Function("joint_motion", [t], [ca.vertcat(*[ca.vec(o) for o in out])]),
                 "joint_motion function")
    return _numeric(cb), cb


def _numeric(cb):
    """joint_motion(t) -> flat ndarray from an in-graph motion."""
    return lambda t: np.array(cb.fn(t)).ravel()


def _motion_samples(samples, nu):
    """(numeric joint_motion(t) -> flat vector, CasADi callback) from (times, angles)."""
    if len(samples) != 2:
        raise ModelInputError("joint_motion samples must be (times, angles): angles one row "
                              "per time")
    times, angles = _sample_table(samples, "joint_motion = (times, angles): angles")
    if angles.shape[1] != nu or times.size < 4:
        raise ModelInputError(f"joint_motion samples: need at least 4 times and {nu} angle(s) "
                              f"per time (got {times.size} times, {angles.shape[1]} per time)")
    _check_samples(times, angles, "joint_motion")
    if times[0] > 0:
        raise ModelInputError(f"joint_motion samples must start at t <= 0 (first time "
                              f"{times[0]:g})")
    cb = _SplineMotion(times, angles)
    return _numeric(cb), cb


def interval_torque(t, times, vals, hold):
    """The torque as τ0 + σ t on each interval of a grid whose breakpoints include the samples.

    Before the first and after the last sample the end value is held.

    Parameters
    ----------
    t : ndarray (N + 1,)
        The grid.
    times, vals : ndarray
        Samples from :func:`torque_samples`.
    hold : {'zoh', 'linear'}
        Zero-order hold or linear interpolation between samples.

    Returns
    -------
    tau0, slope : ndarray (N, nu)
        τ0 and σ of each interval.
    """
    left = t[:-1]
    i = np.clip(np.searchsorted(times, left, side="right") - 1, 0, times.size - 1)
    if hold == "zoh" or times.size == 1:
        return vals[i], np.zeros_like(vals[i])
    seg = np.clip(i, 0, times.size - 2)
    slope = (vals[seg + 1] - vals[seg]) / (times[seg + 1] - times[seg])[:, None]
    inside = ((left >= times[0]) & (left < times[-1]))[:, None]
    slope = np.where(inside, slope, 0.0)
    start = np.where(inside, vals[seg] + slope * (left - times[seg])[:, None], vals[i])
    return start - slope * left[:, None], slope


def merge_breakpoints(grid, extra):
    """The output grid with breakpoints added inside (0, T).

    Breakpoints within 1e-9 T of a grid time are dropped.

    Parameters
    ----------
    grid : ndarray
        Output times, from 0 to T.
    extra : array_like
        Breakpoints (sample times, control instants).

    Returns
    -------
    times : ndarray
        The merged, sorted times.
    mask : ndarray of bool
        True at the output times.
    """
    T = grid[-1]
    extra = np.asarray(extra, float).ravel()
    extra = extra[(extra > 0) & (extra < T)]
    if extra.size:   # the distance to the nearest grid time (grid sorted: O(n log n))
        i = np.searchsorted(grid, extra)
        near = np.minimum(np.abs(extra - grid[np.clip(i - 1, 0, grid.size - 1)]),
                          np.abs(extra - grid[np.clip(i, 0, grid.size - 1)]))
        extra = extra[near > 1e-9 * T]
    order = np.argsort(np.concatenate([grid, extra]), kind="stable")
    mask = np.concatenate([np.ones(grid.size, bool), np.zeros(extra.size, bool)])[order]
    return np.concatenate([grid, extra])[order], mask


def blowup_check(model, max_deflection):
    """The blow-up check of simulated states.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    max_deflection : float or None
        Threshold (m) on every elastic nodal deflection (nodal values basis·w of each link);
        None: each link's length.

    Returns
    -------
    callable
        check(X, times) -> (index, message) of the first non-finite sample or of the first
        with a nodal deflection beyond the threshold; None if none.
    """
    rows, lim, names = nodal_deflection_rows(model), [], []
    for i, (D, link) in enumerate(zip(rows, model.arm.links)):
        lim += [link.length if max_deflection is None else max_deflection] * D.shape[0]
        names += [f"w{i + 1}_{n}" for n in range(2, D.shape[0] + 2)]
    D, lim = np.vstack(rows), np.array(lim)

    def check(X, times):
        with np.errstate(invalid="ignore", over="ignore"):  # a diverged state is expected here
            w = np.abs(np.nan_to_num(X[:, :model.nq], nan=np.inf) @ D.T)
        bad = ~np.all(np.isfinite(X), axis=1) | np.any(w > lim, axis=1)
        if not bad.any():
            return None
        i = int(np.argmax(bad))
        if not np.all(np.isfinite(X[i])):
            return i, f"state became non-finite at t = {times[i]:.6g} s"
        k = int(np.argmax(w[i] - lim))
        with np.errstate(all="ignore"):
            tip = float(np.abs(model.tip_samples(X[i:i + 1])[1][0]))
        return i, (f"state blew up at t = {times[i]:.6g} s: nodal deflection {names[k]} = "
                   f"{w[i, k]:.4g} m exceeds {lim[k]:.4g} m (tip deflection {tip:.4g} m)")
    return check
