"""Input parsing of :func:`flexarm_ocp.simulate.simulate`: initial state, torque samples and
their hold, prescribed joint motion (callable or spline samples), with one-line errors; Python
callables inside CasADi graphs; the blow-up check of simulated states."""
from __future__ import annotations

import math
from numbers import Real

import casadi as ca
import numpy as np

from ..core.errors import ModelInputError


def _err(msg):
    return ModelInputError(" ".join(str(msg).split()))


def _positive(v, what):
    if isinstance(v, bool) or not isinstance(v, Real) or not math.isfinite(v) or v <= 0:
        raise _err(f"{what} = {v!r} is not allowed: must be a finite number > 0")
    return float(v)



def _initial_state(model, x0, angles0=None):
    if x0 is None:
        return model.static_equilibrium(angles0).x.copy()
    try:
        v = np.atleast_1d(np.asarray(x0, dtype=float)).ravel()
    except (TypeError, ValueError):
        raise _err(f"x0 = {x0!r} is not allowed: must be numbers") from None
    if not np.all(np.isfinite(v)):
        raise _err("x0 contains NaN or infinite values")
    if v.size == model.n_joints:
        return model.static_equilibrium(v).x.copy()
    if v.size in (model.nq, model.nx):
        return np.concatenate([v, np.zeros(model.nx - v.size)])
    raise _err(f"x0 has {v.size} values: give {model.n_joints} joint angles, {model.nq} "
               f"coordinates q, or the full state of {model.nx} values")


def _vector_fn(fn, n, what):
    """Wrap a user callable so that it returns a float vector of length n."""
    def wrapped(*args):
        out = np.atleast_1d(np.asarray(fn(*args), dtype=float)).ravel()
        out = np.repeat(out, n) if out.size == 1 else out
        if out.size != n:
            raise _err(f"{what} returned {out.size} values; the model needs {n}")
        return out
    return wrapped


def _checked(fn, args, what):
    out = fn(*args)
    if not np.all(np.isfinite(out)):
        raise _err(f"{what} returned NaN or infinite values at t = {args[0]:g} s")
    return out


def _torque_samples(torque, nu, hold):
    """(times, values) of the torque: constant, or samples (times, values)."""
    if not (isinstance(torque, tuple) and len(torque) == 2):
        try:
            c = np.atleast_1d(np.asarray(0.0 if torque is None else torque, float)).ravel()
        except (TypeError, ValueError):
            raise _err(f"torque = {torque!r} is not allowed: give a number, one per joint, "
                       "(times, values) samples or a callable torque(t, x)") from None
        c = np.repeat(c, nu) if c.size == 1 else c
        if c.size != nu or not np.all(np.isfinite(c)):
            raise _err(f"torque = {c.tolist()} is not allowed: give one finite value per "
                       f"joint ({nu})")
        return np.zeros(1), c[None, :]
    times, vals = _sample_table(torque, "torque = (times, values): values")
    vals = np.repeat(vals, nu, axis=1) if vals.shape[1] == 1 else vals
    if vals.shape[1] != nu or times.size == 0:
        raise _err(f"torque samples have {vals.shape[1]} values per time; the model has {nu} "
                   "joints")
    _check_samples(times, vals, "torque")
    return times, vals


def _sample_table(pair, what):
    """(times, values) as a float vector and a float table with one row per time."""
    try:
        times = np.asarray(pair[0], dtype=float).ravel()
        return times, np.asarray(pair[1], dtype=float).reshape(times.size, -1)
    except (TypeError, ValueError):
        raise _err(f"{what} must have one row (of one value per joint) per time") from None


def _check_samples(times, values, what):
    """Samples must be finite with strictly increasing times."""
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(values))):
        raise _err(f"{what} samples contain NaN or infinite values")
    if np.any(np.diff(times) <= 0):
        raise _err(f"{what} sample times must be strictly increasing")


class _GraphMotion:
    """A prescribed joint motion as a CasADi Function t → [θ; θ̇; θ̈], evaluated inside the
    integrator (no Python callback); ``label``, ``error`` and ``bad_t`` as the runner expects
    of a callback."""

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


def _motion_function(fn, nu):
    """(numeric joint_motion(t), in-graph callback) from a casadi.Function of t."""
    if fn.n_in() != 1 or fn.numel_in(0) != 1 or sum(fn.numel_out(i)
                                                    for i in range(fn.n_out())) != 3 * nu:
        raise _err(f"joint_motion = {fn.name()!r}: a casadi.Function must map t (one input) "
                   f"to {3 * nu} values (angles, rates, accelerations of {nu} joint(s))")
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
        raise _err("joint_motion samples must be (times, angles): angles one row per time")
    times, angles = _sample_table(samples, "joint_motion = (times, angles): angles")
    if angles.shape[1] != nu or times.size < 4:
        raise _err(f"joint_motion samples: need at least 4 times and {nu} angle(s) per time "
                   f"(got {times.size} times, {angles.shape[1]} per time)")
    _check_samples(times, angles, "joint_motion")
    if times[0] > 0:
        raise _err(f"joint_motion samples must start at t <= 0 (first time {times[0]:g})")
    cb = _SplineMotion(times, angles)
    return _numeric(cb), cb


def _interval_torque(t, times, vals, hold):
    """Affine torque τ0 + σ t on each interval of the grid t (samples are breakpoints)."""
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


def _merge(grid, extra):
    """Grid with breakpoints added inside (0, T); returns it and the mask of output times."""
    T = grid[-1]
    extra = np.asarray([e for e in extra if 0 < e < T], float)
    if extra.size:
        extra = extra[np.abs(extra[:, None] - grid[None, :]).min(axis=1) > 1e-9 * T]
    order = np.argsort(np.concatenate([grid, extra]), kind="stable")
    mask = np.concatenate([np.ones(grid.size, bool), np.zeros(extra.size, bool)])[order]
    return np.concatenate([grid, extra])[order], mask


def _blowup_check(model, max_deflection):
    """check(X, times) -> (index, message) of the first non-finite sample or of the first with
    a nodal deflection (nodal values basis·w of each link) beyond the limit; None if none."""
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


class _PyFunction(ca.Callback):
    """A Python callable (t) or (t, x) -> flat vector inside a CasADi graph (derivatives by
    forward differences).  After a NaN or an exception every later call returns NaN, so that
    the integrator stops at once instead of retrying smaller steps; the exception is kept."""

    def __init__(self, label, fn, n_x, n_out):
        ca.Callback.__init__(self)
        self._fn, self._nx, self._nout = fn, n_x, n_out
        self.label, self.error, self.bad_t = label, None, None
        self.construct("user_" + label.split("(")[0], {"enable_fd": True, "fd_method": "forward"})

    def get_n_in(self):
        return 2 if self._nx else 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(1 if i == 0 else self._nx, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self._nout, 1)

    def eval(self, arg):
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
