"""The chunked march of :func:`~flexarm_ocp.simulation.driver.simulate`: a grid of output
intervals marched K intervals per call of an integrator from
:mod:`flexarm_ocp.simulation.integrators` (docs/formulation.md §F9), and :class:`March`, the
interface every integrator offers it.

Column j of a chunk's input U is [h_j, c, τ0, σ]: interval j is [c + h_j j, c + h_j (j+1)] with
the torque τ0 + σ t; h_j = 0 marks a padding interval, whose state is kept.
"""
from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod

import numpy as np

from ..core.interrupt import check as check_interrupt
from .console import captured, first_line
from .callables import compilable


def chunk_length(n):
    """Intervals per integrator call: a sixteenth of the run, so that a blow-up is caught early,
    a failure is replayed over a short span only and progress is reported 16 times.  (Not
    bounded in wall time: where a chunk ends changes the result at the tolerance, and the
    result should not depend on the machine; Ctrl-C is noticed inside CasADi's calls.)

    Parameters
    ----------
    n : int
        Intervals of the run.

    Returns
    -------
    int
    """
    return max(1, min(n, math.ceil(n / 16)))


def march_chunks(integrator, kind, K, t, x0, tau0, slope, check, callback=None, embed=None):
    """March the grid ``t`` chunk by chunk of K intervals.

    Stops at an integrator failure (the failing chunk is replayed interval by interval to say
    where) or at the first state ``check`` refuses.

    Parameters
    ----------
    integrator : March
        The integrator.
    kind : {'input', 'callback', 'joint'}
        What drives the arm.
    K : int
        Intervals per integrator call.
    t : ndarray (N + 1,)
        The grid.
    x0 : array_like
        State at t[0].
    tau0, slope : ndarray (N, n_joints)
        Torque τ0 + σ t on each interval (kind 'input').
    check : callable
        check(X, times) -> None or (index, message) of the first bad state.
    callback : object, optional
        The in-graph torque or joint motion (kinds 'callback' and 'joint').
    embed : callable, optional
        Full states from the integrated ones, for ``check``.

    Returns
    -------
    X : ndarray
        States at t[0], t[1], … up to the end or to the last good sample.
    failure : str or None
        When and why the march stopped early.
    """
    N, nu, h = t.size - 1, integrator.model.n_joints, np.diff(t)
    rows, k, failure = [np.asarray(x0, float)], 0, None
    F = integrator.build(kind, K, callback)
    while k < N and failure is None:
        n = min(K, N - k)
        U = np.zeros((2 + 2 * nu, K))
        U[0, :n] = h[k:k + n]
        U[1, :] = t[k + n]  # padding intervals: h = 0, time frozen at the chunk end
        U[1, :n] = t[k:k + n] - h[k:k + n] * np.arange(n)
        U[2:2 + nu, :n], U[2 + nu:, :n] = tau0[k:k + n].T, slope[k:k + n].T
        X, why = integrator.run(F, rows[-1], U, kind, callback)
        check_interrupt()   # a Ctrl-C that CasADi turned into a failed call
        if X is not None and why is not None:   # the integrator kept the intervals before
            i = min(len(X), n - 1)              # the failing step: replay from there on
            last = X[i - 1] if i else rows[-1]
            R, failure = _replay(integrator, kind, callback, U[:, i:n], t[k + i:k + n + 1], last)
            X = np.vstack([X[:i], R]) if i else R
        elif X is None and K == 1:   # nothing to replay: the interval is known
            X, failure = np.zeros((0, rows[-1].size)), _between(t[k], t[k + 1], why)
        elif X is None:
            X, failure = _replay(integrator, kind, callback, U[:, :n], t[k:k + n + 1], rows[-1])
        X = X[:n]
        bad = check(embed(X) if embed else X, t[k + 1:k + 1 + X.shape[0]])
        if bad is not None:
            X, failure = X[:bad[0]], bad[1]
        rows.extend(X)
        k += n
    return np.array(rows), failure


def _replay(integrator, kind, callback, U, t, x0):
    """Interval by interval over a chunk whose call failed: (states up to the failing interval,
    when and why it failed)."""
    F1, X = integrator.build(kind, 1, callback), []
    for i in range(U.shape[1]):
        Ui = U[:, i:i + 1].copy()
        Ui[1] = t[i]  # the one-interval integrator starts at s = 0
        Xi, why = integrator.run(F1, X[-1] if X else x0, Ui, kind, callback)
        check_interrupt()
        if Xi is None or why is not None:
            return np.array(X).reshape(-1, x0.size), _between(t[i], t[i + 1], why)
        X.append(Xi[0])
    return np.array(X).reshape(-1, x0.size), None


def _between(a, b, why):
    """The failure message of the interval [a, b]."""
    return f"integrator failed between t = {a:.6g} s and t = {b:.6g} s: {why}"


class March(ABC):
    """What every integrator offers :func:`~flexarm_ocp.simulation.marching.march_chunks`;
    subclasses build and call.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    method : str
        A key of :data:`~flexarm_ocp.simulation.integrators.METHODS`.
    rtol, atol : float
        Tolerances of the adaptive methods.
    sub : int
        Fixed steps per output interval (1 for the adaptive methods).
    limits : ndarray, optional
        Clip the torque to ±limits (None: unlimited).
    compiled : bool, optional
        Evaluate the equations as compiled C.

    Attributes
    ----------
    steps : int
        Integrator steps taken so far.
    build_time : float
        Seconds spent building integrators.
    compiled_used : bool
        Whether compiled code was built for this run.
    """

    #: march functions kept in the model's cache (None: no bound)
    cache_bound = None
    #: most fixed steps per output interval (None: no bound)
    max_substeps = None
    #: capture what the integrator prints (CasADi's solvers; :mod:`.console`)
    captures_output = True
    #: a Python callable is called back from CasADi (slow: worth a warning when it does not
    #: trace); False for the integrators that run in Python and call it directly
    slow_callbacks = True

    def __init__(self, model, method, rtol, atol, sub, limits=None, compiled=False):
        self.model, self.method, self.rtol, self.atol, self.sub = model, method, rtol, atol, sub
        self.limits, self.compiled = limits, compiled
        self.steps, self.build_time, self.compiled_used = 0, 0.0, False

    @staticmethod
    def fixed_step(method):
        """Whether ``method`` takes fixed steps (``step_size``); False here (adaptive).

        Parameters
        ----------
        method : str
            A method name of :data:`~flexarm_ocp.simulation.integrators.METHODS`.

        Returns
        -------
        bool
        """
        return False

    @staticmethod
    def check_allowed(model, torque, controller, control_period, joint_motion):
        """Refuse inputs this integrator cannot run (every input is allowed here).

        Parameters
        ----------
        model : FlexibleArmModel
            The model.
        torque, controller, control_period, joint_motion : object
            As given to :func:`~flexarm_ocp.simulation.driver.simulate`.

        Raises
        ------
        ModelInputError
            If the inputs cannot be run.
        """

    def chunk(self, n):
        """Intervals per integrator call for a run of n intervals (:func:`chunk_length`).

        Parameters
        ----------
        n : int
            Intervals of the run.

        Returns
        -------
        int
        """
        return chunk_length(n)

    def build(self, kind, K, callback=None):
        """The march function over K output intervals (cached per model for kind 'input').

        Parameters
        ----------
        kind : {'input', 'callback', 'joint'}
            What drives the arm.
        K : int
            Output intervals per call.
        callback : object, optional
            The in-graph torque (kind 'callback') or joint motion (kind 'joint').

        Returns
        -------
        casadi.Function
            (x0, u) -> xf in the chunk layout of :mod:`flexarm_ocp.simulation.marching`.
        """
        key = (kind, K, self.method, self.rtol, self.atol, self.sub, self.limits is None,
               self.compiled)
        cache = self.model.cache("simulation")
        if kind == "input" and key in cache:
            return cache[key]
        t0 = time.perf_counter()
        F = self._build(kind, K, callback)
        if kind == "input":
            if (self.cache_bound is not None and
                    sum(isinstance(k, tuple) for k in cache) >= self.cache_bound):
                del cache[next(k for k in cache if isinstance(k, tuple))]
            cache[key] = F
        self.build_time += time.perf_counter() - t0
        return F

    def run(self, F, x0, U, kind, callback=None):
        """Call a march function from :meth:`build` on one chunk.

        Parameters
        ----------
        F : casadi.Function
            From :meth:`build` with the same ``kind`` and ``callback``.
        x0 : ndarray
            State at the chunk's start.
        U : ndarray (2 + 2 n_joints, K)
            Inputs of the chunk's intervals.
        kind : {'input', 'callback', 'joint'}
            As for :meth:`build`.
        callback : object, optional
            As for :meth:`build`.

        Returns
        -------
        X : ndarray (K, n) or None
            States at the intervals' ends; on failure None, or the states of the intervals
            completed before the failing step (the march replays the rest one by one).
        reason : str or None
            Why it failed.

        Raises
        ------
        Exception
            What a Python callback raised.
        """
        if callback is not None:
            callback.bad_t = None
        # compiled code runs whenever it was asked for and no Python callable is inside (also
        # when the compiled integrator comes from the model's cache, built by an earlier run)
        self.compiled_used |= bool(self.compiled) and compilable(callback)
        if not self.captures_output:
            return self._run(F, x0, U, kind, callback)
        with captured() as out:   # CasADi's diagnostics: folded into the reason on failure
            X, why = self._run(F, x0, U, kind, callback)
        said = first_line(out.getvalue())
        if why is not None and said and said not in why:
            why = f"{why} ({said})"
        return X, why

    @abstractmethod
    def _build(self, kind, K, callback):
        """The integrator function of a kind over K output intervals (each subclass's own)."""

    @abstractmethod
    def _run(self, F, x0, U, kind, callback):
        """Call a built function on (x0, U): (states, None) or (None, why it failed)."""
