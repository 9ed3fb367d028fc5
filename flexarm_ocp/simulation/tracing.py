"""Python callables of :func:`~flexarm_ocp.simulation.driver.simulate` traced into CasADi.

A ``torque(t, x)``, a plain continuous ``controller(t, x)`` or a ``joint_motion(t)`` written
with arithmetic, numpy functions of scalars (``np.sin``, ``np.where``, ``np.clip``,
``np.dot`` …) or casadi operations also evaluates on CasADi symbols: t is a scalar symbol, x a
numpy array of scalar symbols (so ``K @ x``, ``x[:n]``, ``np.sin(x)`` work as on numbers).  Its
expression then runs inside the integrator like a ``casadi.Function``, instead of a call back
into Python at every evaluation of the dynamics.  :func:`trace` calls the
callable once on symbols and accepts the expression only if it equals the direct numeric call
at a few probe points; otherwise (Python branches on values, ``float(t)``, numpy-only calls,
an exception) the caller falls back to the Python callback and warns once
(:func:`slow_warning`).
"""
from __future__ import annotations

import re
import warnings

import casadi as ca
import numpy as np

from ..core.errors import FlexarmWarning
from ..core.validation import one_line

#: relative and absolute agreement required of the traced expression at the probe points
RTOL, ATOL = 1e-9, 1e-12


def _column(items, n_out):
    """The callable's flattened symbolic output as an SX column of n_out entries (a single
    value is repeated)."""
    parts = []
    for v in items:
        if isinstance(v, ca.MX):
            raise TypeError("MX expressions are not traced")
        if isinstance(v, (ca.SX, ca.DM)):
            parts.append(ca.vec(ca.SX(v)))
        else:
            parts.append(ca.SX(np.asarray(v, dtype=float).reshape(-1, 1)))
    col = ca.vertcat(*parts) if parts else ca.SX(0, 1)
    if col.numel() == 1 and n_out > 1:
        col = ca.repmat(col, n_out, 1)
    if col.numel() != n_out:
        raise ValueError(f"it gives {col.numel()} values on symbols, {n_out} expected")
    return col


def trace(fn, numeric, n_x, n_out, probes, name):
    """The callable as a casadi.Function, if its symbolic evaluation is faithful.

    Parameters
    ----------
    fn : callable
        The user's ``fn(t)`` (``n_x`` = 0) or ``fn(t, x)``; may return nested sequences (the
        angles, rates and accelerations of a joint motion), flattened in order.
    numeric : callable
        The direct numeric call, same arguments, returning the flat float vector (n_out,).
    n_x : int
        Length of x; 0 for fn(t).
    n_out : int
        Values returned.
    probes : list of tuple
        Arguments (t,) or (t, x) at which the expression must equal ``numeric``.
    name : str
        Name of the casadi.Function.

    Returns
    -------
    function : casadi.Function or None
        t -> column (n_x = 0) or (t, x) -> column; None when the callable does not trace.
    reason : str or None
        Why it does not trace (one line).
    """
    t = ca.SX.sym("t")
    args = [t] + ([ca.SX.sym("x", n_x)] if n_x else [])
    # x as a numpy array of scalar symbols, so that numpy code written for x (K @ x, x[:n],
    # np.sin(x)) applies as it does to numbers
    given = [t] + ([np.array([args[1][i] for i in range(n_x)], dtype=object)] if n_x else [])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # casadi's notice on numpy functions of symbols
        try:
            out = fn(*given)
            col = _column(_flatten(out), n_out)
            F = ca.Function(name, args, [col])
        except Exception as exc:   # any failure on symbols means: call it from Python
            return None, _why(exc)
    for p in probes:
        try:
            direct = np.asarray(numeric(*p), float).ravel()
        except Exception as exc:   # let the callback path meet it where it happens
            return None, one_line(f"{type(exc).__name__} at t = {p[0]:g} s: {exc}")[:120]
        with np.errstate(all="ignore"):
            got = np.array(F(*p), dtype=float).ravel()
            scale = ATOL * (1.0 + np.max(np.abs(direct), initial=0.0))
            same = np.allclose(got, direct, rtol=RTOL, atol=scale, equal_nan=True)
        if not same:
            return None, f"its value on CasADi symbols differs from the direct call at t = {p[0]:g} s"
    return F, None


def _why(exc):
    """One short line for a failure on symbols, without CasADi's source locations."""
    text = one_line(str(exc))
    if "truth value" in text:
        return "it branches on the value of t or x (if, and, or, max, min)"
    text = re.sub(r"\S*\.(?:cpp|hpp|py):\d+:?\s*", "", text)
    return f"{type(exc).__name__}: {text}"[:120]


def _flatten(out):
    """(angles, rates, accelerations) or any nesting of sequences -> one flat list."""
    if isinstance(out, (tuple, list)) or isinstance(out, np.ndarray) and out.dtype == object:
        return [v for o in (out.ravel() if isinstance(out, np.ndarray) else out)
                for v in _flatten(o)]
    return [out]


def slow_warning(what, reason, stacklevel=2):
    """Warn once that a callable runs as a Python callback, and how to make it fast.

    Parameters
    ----------
    what : str
        How it is called, e.g. ``"torque(t, x)"``.
    reason : str
        Why it did not trace.
    stacklevel : int, optional
        Of the warning, counted from the caller.
    """
    warnings.warn(one_line(
        f"{what} does not evaluate on CasADi symbols ({reason}), so it is called from Python at "
        "every evaluation of the dynamics (typically 5-40x slower): write it with arithmetic, "
        "numpy functions of scalars or casadi operations (np.where or ca.if_else instead of "
        "if, ca.fmax instead of max), or give samples (times, values)"), FlexarmWarning,
        stacklevel=stacklevel + 1)
