"""Input parsing of :func:`flexarm_ocp.simulation.driver.simulate`: initial state, torque
samples and their hold, prescribed joint motion (callable, casadi.Function or spline samples),
with one-line errors (:mod:`flexarm_ocp.core.validation`); Python callables inside CasADi graphs;
the blow-up check of simulated states."""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..core.errors import ModelInputError
from ..core.validation import not_allowed, one_line


def initial_state(model, x0, angles0=None):
    """The full initial state [q; q̇] from what the user gave.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    x0 : array_like or None
        None (static equilibrium at ``angles0``), ``n_joints`` joint angles (static
        equilibrium there), ``nq`` coordinates (at rest) or the ``nx`` values of the state.
    angles0 : array_like, optional
        Joint angles of the equilibrium when ``x0`` is None (default zeros).

    Returns
    -------
    ndarray (nx,)

    Raises
    ------
    ModelInputError
        If ``x0`` is not numbers, not finite, or of another length.
    """
    if x0 is None:
        return model.static_equilibrium(angles0).x.copy()
    try:
        v = np.atleast_1d(np.asarray(x0, dtype=float)).ravel()
    except (TypeError, ValueError):
        raise not_allowed("x0", x0, "must be numbers") from None
    if not np.all(np.isfinite(v)):
        raise ModelInputError("x0 contains NaN or infinite values")
    if v.size == model.n_joints:
        return model.static_equilibrium(v).x.copy()
    if v.size in (model.nq, model.nx):
        return np.concatenate([v, np.zeros(model.nx - v.size)])
    raise ModelInputError(f"x0 has {v.size} values: give {model.n_joints} joint angles, "
                          f"{model.nq} coordinates q, or the full state of {model.nx} values")


def vector_function(fn, n, what):
    """A user callable wrapped so that it returns a float vector of length n.

    Parameters
    ----------
    fn : callable
        The user's function.
    n : int
        Values it must return (a single value is repeated n times).
    what : str
        How it is called, for messages (e.g. ``"controller(t, x)"``).

    Returns
    -------
    callable
        Same arguments as ``fn``; raises ModelInputError for another count.
    """
    def wrapped(*args):
        out = np.atleast_1d(np.asarray(fn(*args), dtype=float)).ravel()
        out = np.repeat(out, n) if out.size == 1 else out
        if out.size != n:
            raise ModelInputError(f"{what} returned {out.size} values; the model needs {n}")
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


class _GraphMotion:
    """A prescribed joint motion as a CasADi Function t → [θ; θ̇; θ̈], evaluated inside the
    integrator (no Python callback); ``label``, ``error`` and ``bad_t`` as the integrators
    expect of a callback."""

    label, error, bad_t = "joint_motion function", None, None

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, t):
        return self.fn(t)


class _SplineMotion(_GraphMotion):
    """Prescribed joint motion from samples: a C² cubic spline through the angles (CasADi's
    B-spline interpolant), its rates and accelerations by AD; the last pose is held after the
    last sample."""

    label = "joint_motion samples"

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
        super().__init__(ca.Function("joint_motion", [t], [out]))


def motion_input(joint_motion, nu):
    """A prescribed joint motion in any form :func:`~flexarm_ocp.simulation.driver.simulate`
    accepts.

    Parameters
    ----------
    joint_motion : casadi.Function, callable or tuple
        A casadi.Function t -> [θ; θ̇; θ̈], a Python ``joint_motion(t) -> (angles, rates,
        accelerations)`` or samples ``(times, angles)``.
    nu : int
        Number of joints.

    Returns
    -------
    numeric : callable
        t -> flat ndarray [θ; θ̇; θ̈] (3 nu values).
    callback : object
        The motion for the integrators' graphs: a :class:`PyFunction` for a Python callable,
        else an in-graph motion with a ``fn`` attribute (casadi.Function of t).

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
        numeric = vector_function(flat, 3 * nu, "joint_motion(t)")
        return numeric, PyFunction("joint_motion(t)", numeric, 0, 3 * nu)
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
    cb = _GraphMotion(ca.Function("joint_motion", [t], [ca.vertcat(*[ca.vec(o) for o in out])]))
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
    extra = np.asarray([e for e in extra if 0 < e < T], float)
    if extra.size:
        extra = extra[np.abs(extra[:, None] - grid[None, :]).min(axis=1) > 1e-9 * T]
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
    rows, lim, names = [], [], []
    for i, (s, lm, link) in enumerate(zip(model.elastic_slices, model.links, model.arm.links)):
        D = np.zeros((lm.basis.shape[0] // 2, model.nq))
        D[:, s] = lm.basis[0::2]
        rows.append(D)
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
        return i, (f"state blew up at t = {times[i]:.6g} s: nodal deflection {names[k]} = "
                   f"{w[i, k]:.3g} m exceeds {lim[k]:.3g} m")
    return check


class PyFunction(ca.Callback):
    """A Python callable (t) or (t, x) -> flat vector inside a CasADi graph.

    Derivatives are forward differences.  After a NaN or an exception every later call returns
    NaN, so that the integrator stops at once instead of retrying smaller steps; the exception
    is kept in ``error`` and the time in ``bad_t``.

    Parameters
    ----------
    label : str
        How the callable is called, for messages (e.g. ``"torque(t, x)"``).
    fn : callable
        fn(t) or fn(t, x) -> flat vector of ``n_out`` values.
    n_x : int
        Length of x; 0 for fn(t).
    n_out : int
        Length of the output.
    """

    def __init__(self, label, fn, n_x, n_out):
        ca.Callback.__init__(self)
        self._fn, self._nx, self._nout = fn, n_x, n_out
        self.function = fn   # called directly by integrators that run in Python (radau5)
        self.label, self.error, self.bad_t = label, None, None
        self.construct("user_" + label.split("(")[0], {"enable_fd": True, "fd_method": "forward"})

    # the ca.Callback interface
    def get_n_in(self):
        """int: 2 inputs (t, x), or 1 (t)."""
        return 2 if self._nx else 1

    def get_n_out(self):
        """int: one output."""
        return 1

    def get_sparsity_in(self, i):
        """Sparsity of input ``i``: dense t (i = 0) and x (i = 1).

        Parameters
        ----------
        i : int
            Input index.

        Returns
        -------
        casadi.Sparsity
        """
        return ca.Sparsity.dense(1 if i == 0 else self._nx, 1)

    def get_sparsity_out(self, i):
        """Sparsity of the (single, dense) output.

        Parameters
        ----------
        i : int
            Output index (0).

        Returns
        -------
        casadi.Sparsity
        """
        return ca.Sparsity.dense(self._nout, 1)

    def eval(self, arg):
        """The callable's value at (t[, x]); NaN from the first failure on.

        Parameters
        ----------
        arg : list of casadi.DM
            [t] or [t, x].

        Returns
        -------
        list of casadi.DM
        """
        if self.bad_t is None:
            t = float(arg[0])
            try:
                out = self._fn(t, *((np.array(arg[1]).ravel(),) if self._nx else ()))
                if np.all(np.isfinite(out)):
                    return [ca.DM(out)]
            except Exception as exc:
                self.error = exc
            self.bad_t = t
        return [ca.DM.nan(self._nout, 1)]
