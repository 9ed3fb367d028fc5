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
from .inputs import PyFunction


def chunk_length(n):
    """Intervals per integrator call: a sixteenth of the run, so that a blow-up is caught early
    and a failure is replayed over a short span only.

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
        if X is None:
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
        if Xi is None:
            return (np.array(X).reshape(-1, x0.size),
                    f"integrator failed between t = {t[i]:.6g} s and t = {t[i + 1]:.6g} s: {why}")
        X.append(Xi[0])
    return np.array(X).reshape(-1, x0.size), None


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
            States at the intervals' ends; None on failure.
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
        self.compiled_used |= self.compiled and not isinstance(callback, PyFunction)
        return self._run(F, x0, U, kind, callback)

    @abstractmethod
    def _build(self, kind, K, callback):
        """The integrator function of a kind over K output intervals (each subclass's own)."""

    @abstractmethod
    def _run(self, F, x0, U, kind, callback):
        """Call a built function on (x0, U): (states, None) or (None, why it failed)."""
