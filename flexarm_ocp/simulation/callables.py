"""The callbacks of :func:`~flexarm_ocp.simulation.driver.simulate`'s graphs: a Python callable
called back from CasADi (:class:`PyFunction`), or a CasADi Function inside the graph
(:class:`InGraph`: a joint motion given as a casadi.Function or samples, or a Python callable
traced by :mod:`.tracing`).  :func:`python_input` chooses for a Python callable.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..numerics.fastcall import FastFunction
from .console import user_output
from .tracing import slow_warning, trace


def compilable(callback):
    """Whether a graph with this callback may be compiled to C.

    Parameters
    ----------
    callback : object or None
        An in-graph callback, a :class:`PyFunction` or None (no callback).

    Returns
    -------
    bool
    """
    return callback is None or bool(callback.compilable)


class InGraph:
    """A casadi.Function evaluated inside the integrator's graph, with the attributes the
    integrators expect of a callback (``label``, ``error``, ``bad_t``, ``compilable``).

    Parameters
    ----------
    fn : casadi.Function
        t -> column, or (t, x) -> column.
    label : str
        How it is called, for messages.
    compilable : bool, optional
        Whether the graph may be compiled (False for a traced user callable: it would be
        compiled anew on every run).
    """

    error, bad_t = None, None

    def __init__(self, fn, label, compilable=True):
        self.fn, self.label, self.compilable = fn, label, compilable
        self._fast = None

    def __call__(self, *args):
        """The Function on symbols or numbers.

        Parameters
        ----------
        *args
            t, or t and x.

        Returns
        -------
        casadi.MX or casadi.DM
        """
        return self.fn(*args)

    def function(self, *args):
        """The numeric value as a flat ndarray (for the integrators that run in Python).

        Parameters
        ----------
        *args : float or ndarray
            t, or t and x.

        Returns
        -------
        ndarray
        """
        if self._fast is None:
            self._fast = FastFunction(self.fn)
        return np.ravel(self._fast(*args))


def python_input(fn, numeric, n_x, n_out, what, probes, stacklevel=2, warn=True):
    """The callback of a Python callable: traced into the graph when it traces faithfully
    (:func:`~flexarm_ocp.simulation.tracing.trace`), else called back from CasADi with one
    :class:`~flexarm_ocp.core.errors.FlexarmWarning` saying how to make it fast.

    Parameters
    ----------
    fn : callable
        The user's callable, fn(t) or fn(t, x).
    numeric : callable
        Its checked numeric wrapper (flat float vector of n_out values).
    n_x : int
        Length of x (0 for fn(t)).
    n_out : int
        Values it returns.
    what : str
        How it is called, e.g. ``"torque(t, x)"``.
    probes : list of tuple
        Arguments at which the traced expression must equal the direct call.
    stacklevel : int, optional
        Of the warning, counted from the caller.
    warn : bool, optional
        Warn when it does not trace (False: the integrator calls Python directly anyway).

    Returns
    -------
    InGraph or PyFunction
    """
    F, reason = trace(fn, numeric, n_x, n_out, probes, "user_" + what.split("(")[0])
    if F is not None:
        return InGraph(F, what, compilable=False)
    if warn:
        slow_warning(what, reason, stacklevel + 1)
    return PyFunction(what, numeric, n_x, n_out)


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

    #: a Python call cannot be compiled to C
    compilable = False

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
                with user_output():   # the user's prints show, CasADi's are captured
                    out = self._fn(t, *((np.array(arg[1]).ravel(),) if self._nx else ()))
                if np.all(np.isfinite(out)):
                    return [ca.DM(out)]
            except Exception as exc:
                self.error = exc
            self.bad_t = t
        return [ca.DM.nan(self._nout, 1)]
