"""Real-time pieces of :func:`~flexarm_ocp.control.mpc.mpc`: the solver settings
(:class:`MPCSolver`), the dense dual active-set QP solver (:class:`DAQPSolver`, the default)
and the per-step time budget with its fallback (:class:`Deadline`).

DAQP (a dual active-set method on the condensed QP, hot-started from the last working set)
solves the lab rig's 100-variable, 150-row QP in tens of microseconds once the active set
settles; the measured comparison with qpOASES, HPIPM and the others is in
benchmarks/README.md and docs/validation.md §V32.
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from ..core.errors import ModelInputError

__all__ = ["MPCSolver", "DAQPSolver", "Deadline", "daqp_available", "silenced"]


@contextlib.contextmanager
def silenced():
    """Discard what C code writes to descriptor 1 (qpOASES prints its licence banner there
    once per process, which would corrupt a report on stdout).

    Yields
    ------
    None
    """
    try:
        out = sys.stdout.fileno()
        sys.stdout.flush()
    except (AttributeError, OSError, ValueError):   # no descriptor (captured): nothing to do
        yield
        return
    saved, null = os.dup(out), os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, out)
    try:
        yield
    finally:
        with contextlib.suppress(Exception):
            ctypes.CDLL(None).fflush(None)
        os.dup2(saved, out)
        os.close(saved)
        os.close(null)


def daqp_available():
    """Whether the ``daqp`` package imports.

    Returns
    -------
    bool
    """
    try:
        import daqp  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass(frozen=True)
class MPCSolver:
    """The QP solver of :func:`~flexarm_ocp.control.mpc.mpc` and the per-step time budget.

    Parameters
    ----------
    qp : str, optional
        ``'daqp'`` (dense dual active set, the default when the ``daqp`` package is
        installed) or a CasADi conic of :data:`~flexarm_ocp.control.mpc_qp.QP_SOLVERS`
        (``'qpoases'``, ``'casadi-daqp'``, ``'osqp'``, ``'proxqp'``, ``'qrqp'``).
    deadline : float, optional
        Time budget of one controller call (s); None: the control period.  A call whose QP
        would not finish inside it applies the fallback (the previous plan's next move,
        else the clipped LQR law) and is counted.
    max_iter : int, optional
        Active-set iteration cap of ``'daqp'`` per sample (default 500); reaching it applies
        the fallback.
    warm_start : bool, optional
        Start each QP from the last solution or working set (default).
    integrator : {'auto', 'rk4', 'exponential'}, optional
        How NMPC-RTI (``kind='nmpc'``) predicts one period and its sensitivities: ``'rk4'``,
        RK4 substeps (ω_max h ≤ 1) with the exact Jacobians of every interval;
        ``'exponential'``, the second-order exponential integrator ETD2RK with the
        linearization at the sample's predicted state (exact for linear dynamics at any
        mode frequency, two model evaluations per interval; the QP's sensitivities are that
        linearization's, so the iteration converges more slowly far from it);
        ``'auto'`` (default): RK4 where its estimated cost fits a quarter of the period.
        Linear MPC ignores it.
    """

    qp: str | None = None
    deadline: float | None = None
    max_iter: int = 500
    warm_start: bool = True
    integrator: str = "auto"

    def name(self):
        """The QP solver's name, the default filled in.

        Returns
        -------
        str
        """
        if self.qp is not None:
            return self.qp
        return "daqp" if daqp_available() else "qpoases"


class DAQPSolver:
    """min ½ vᵀ H v + gᵀ v s.t. lower ≤ [v; A v] ≤ upper, solved by DAQP, hot-started.

    The workspace is set up once; each solve updates the gradient and the bounds only (the
    real-time iteration also replaces H and A, :meth:`set_matrices`).

    Parameters
    ----------
    H, A : ndarray
        Hessian (n × n, positive definite) and constraint matrix (m × n).
    max_iter : int, optional
        Iteration cap per solve.
    warm_start : bool, optional
        Keep the working set between solves (default); False: start each from empty.

    Attributes
    ----------
    n, m : int
        Variables and constraint rows.
    solve_times : list of float
        Wall time of each solve (s).
    iterations : int
        Active-set iterations of the last solve.
    stopped : bool
        Whether the last solve stopped at the iteration cap or the time limit.
    """

    #: DAQP's exit flags that mean a usable solution (optimal, soft-optimal)
    OK = (1, 2)
    #: constraint violation accepted (DAQP's default 1e-6 would leave the active set, and the
    #: torques, uncertain at that level)
    PRIMAL_TOL = 1e-10
    #: its flags of a solve stopped by the iteration cap or the time limit (the working set
    #: is kept for the next sample)
    LIMITS = (-4, -7)

    def __init__(self, H, A, max_iter=500, warm_start=True):
        try:
            import daqp  # a compiled dependency: loaded when a DAQP controller is built
        except ImportError as exc:      # pragma: no cover - daqp is a dependency
            raise ModelInputError("solver 'daqp' needs the daqp package (pip install "
                                  "daqp); or give qp='qpoases'") from exc
        self._daqp = daqp
        self.H = np.ascontiguousarray(H, dtype=float)
        self.A = np.ascontiguousarray(A, dtype=float).reshape(-1, self.H.shape[0])
        self.n, self.m = self.H.shape[0], self.A.shape[0]
        self.max_iter = int(max_iter)
        self.warm_start = bool(warm_start)
        self._sense = np.zeros(self.n + self.m, dtype=np.int32)
        self.solve_times = []
        self.iterations = 0
        self.stopped = False
        self.reset()

    def _setup(self):
        z = np.zeros(self.n + self.m)
        self._model = self._daqp.Model()
        self._model.setup(self.H, np.zeros(self.n), self.A, z + np.inf, z - np.inf,
                          self._sense.copy())
        self._model.settings = {"iter_limit": self.max_iter, "time_limit": 0.0,
                                "primal_tol": self.PRIMAL_TOL}
        self._limited = False

    def reset(self):
        """Forget the working set and the timings."""
        self._setup()
        self.solve_times = []

    def set_matrices(self, H, A):
        """Replace the Hessian and the constraint matrix (same sizes).

        Parameters
        ----------
        H, A : ndarray
        """
        self.H = np.ascontiguousarray(H, dtype=float)
        self.A = np.ascontiguousarray(A, dtype=float).reshape(self.m, self.n)
        if self.m:
            self._model.update(H=self.H, A=self.A)
        else:                           # no constraint rows: only the Hessian
            self._model.update(H=self.H)

    def solve(self, g, lower, upper, time_limit=None):
        """One solve from the last working set.

        Parameters
        ----------
        g : ndarray (n,)
            Gradient.
        lower, upper : ndarray (n + m,)
            Bounds of [v; A v] (±inf: none).
        time_limit : float, optional
            Stop after this long (s) and report failure; None: no limit.

        Returns
        -------
        v : ndarray (n,)
        ok : bool
            Whether DAQP reports an optimal solution.
        """
        t0 = time.perf_counter()
        mdl = self._model
        if not self.warm_start:
            self._setup()
            mdl = self._model
        if time_limit is not None:
            mdl.settings = {"time_limit": max(float(time_limit), 1e-7)}
        elif self._limited:
            mdl.settings = {"time_limit": 0.0}
        self._limited = time_limit is not None
        mdl.update(f=g, bupper=upper, blower=lower)
        v, _, flag, info = mdl.solve()
        self.iterations = int(info["iterations"])
        self.stopped = flag in self.LIMITS
        self.solve_times.append(time.perf_counter() - t0)
        ok = flag in self.OK
        if not ok and flag not in self.LIMITS:   # infeasible, cycling: start afresh
            self._setup()
        return np.asarray(v), ok


class Deadline:
    """The per-step time budget of an MPC controller and its fallback bookkeeping.

    A call measures its time from its start; the engine's solver gets what is left
    (:meth:`left`).  A call that cannot solve in time applies the previous plan's next
    increment (while the plan lasts), else the clipped LQR law.

    Parameters
    ----------
    budget : float
        Seconds per call.
    horizon : int
        N, the length of a plan.

    Attributes
    ----------
    budget : float
    fallbacks : int
        Calls that applied the fallback because the QP did not finish in time (or hit its
        iteration cap).
    overruns : int
        Calls that took longer than the budget.
    """

    def __init__(self, budget, horizon):
        self.budget = float(budget)
        self.horizon = int(horizon)
        self.reset()

    def reset(self):
        """Forget the plan and the counts."""
        self._plan, self._age = None, 0
        self.fallbacks = 0
        self.overruns = 0

    def left(self, t0):
        """Seconds left of the budget of the call that started at ``t0``.

        Parameters
        ----------
        t0 : float
            ``time.perf_counter()`` at the start of the call.

        Returns
        -------
        float
        """
        return self.budget - (time.perf_counter() - t0)

    def planned(self, increments):
        """Remember the plan of a successful solve.

        Parameters
        ----------
        increments : ndarray (N, nu)
            Δ_0..Δ_{N−1} of the solution.
        """
        self._plan, self._age = np.array(increments, dtype=float), 0

    def fallback(self):
        """The increment of the previous plan for this sample, or None when it is used up.

        Returns
        -------
        ndarray or None
        """
        self.fallbacks += 1
        if self._plan is None:
            return None
        self._age += 1
        if self._age >= self._plan.shape[0]:
            self._plan = None
            return None
        return self._plan[self._age]

    def finished(self, seconds):
        """Count an overrun when a call took longer than the budget.

        Parameters
        ----------
        seconds : float
            The call's wall time.
        """
        if seconds > self.budget:
            self.overruns += 1
