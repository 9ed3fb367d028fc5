"""The condensed quadratic program of linear MPC (docs/formulation.md §F12), and its solver.

The prediction is the torque-rate-augmented sampled linearization of
:func:`flexarm_ocp.control.design.lqr`: ζ_k = [δx_k; δτ_{k−1}], input Δ_k = δτ_k − δτ_{k−1},

    ζ_{k+1} = Φ ζ_k + Γ Δ_k,     J = Σ_{k<N} (ζ_kᵀ Q_a ζ_k + Δ_kᵀ R_Δ Δ_k) + ζ_Nᵀ S ζ_N.

Eliminating the states (condensing) leaves the inputs Δ_0..Δ_{N−1} and one slack per soft
output and step as the only variables: Z = Ω ζ_0 + Θ Δ for the stacked ζ_1..ζ_N, a dense
Hessian fixed once (only the gradient and the constraint bounds change with ζ_0), which suits
a dense active-set solver with warm start.

:class:`CondensedQP` builds the matrices once; :class:`QPSolver` wraps a CasADi ``conic``
with the fixed Hessian and constraint matrix and warm-starts it from the shifted last solution.
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import time

import casadi as ca
import numpy as np
import scipy.linalg

from ..core.errors import ModelInputError

__all__ = ["zoh", "CondensedQP", "QPSolver", "QP_SOLVERS"]

#: CasADi conic plugins accepted for the condensed QP, with their options (names checked
#: against ``casadi.doc_conic``); 'qpoases' is the default, see docs/formulation.md §F12
QP_SOLVERS = {
    "qpoases": {"printLevel": "none", "hessian_type": "posdef", "error_on_fail": False},
    "daqp": {"error_on_fail": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "polish": True,
                      "max_iter": 20000}, "error_on_fail": False},
    "proxqp": {"proxqp": {"eps_abs": 1e-9}, "error_on_fail": False},
    "qrqp": {"print_iter": False, "print_header": False, "error_on_fail": False},
}


def zoh(A, B, period):
    """Exact zero-order-hold discretization by one matrix exponential.

    Parameters
    ----------
    A, B : ndarray
        Continuous-time ẋ = A x + B u.
    period : float
        Sampling period (s).

    Returns
    -------
    Ad, Bd : ndarray
        x_{k+1} = Ad x_k + Bd u_k.
    """
    n, m = A.shape[0], B.shape[1]
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * period)
    return E[:n, :n], E[:n, n:]


@contextlib.contextmanager
def _silenced():
    """Discard what C code writes to descriptor 1 (qpOASES prints its licence banner there
    once per process, which would corrupt a report on stdout)."""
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


class CondensedQP:
    """Condensed MPC matrices of the augmented prediction (see the module docstring).

    Parameters
    ----------
    Phi, Gam : ndarray
        Augmented transition (na × na) and input (na × nu) matrices.
    Qa, Rd, S : ndarray
        Stage state weight, increment weight and terminal weight.
    horizon : int
        N.
    soft_rows : ndarray (ns, na)
        Outputs y = C ζ under soft bounds (may have 0 rows).

    Attributes
    ----------
    H : ndarray
        Hessian on the increments (without slacks), ½ vᵀ H v convention.
    F : ndarray
        Gradient g = F ζ_0 (regulation about ζ = 0).
    G : ndarray
        Gradient of the reference: g = F ζ_0 − G z_ref for stacked references ζ_1..ζ_N.
    Omega, Theta : ndarray
        Z = Omega ζ_0 + Theta Δ.
    Rbar : ndarray
        blockdiag(R_Δ, ..., R_Δ).
    """

    def __init__(self, Phi, Gam, Qa, Rd, S, horizon, soft_rows):
        na, nu = Gam.shape
        N = int(horizon)
        powers = [np.eye(na)]
        for _ in range(N):
            powers.append(Phi @ powers[-1])
        Omega = np.vstack(powers[1:])
        Theta = np.zeros((N * na, N * nu))
        blocks = [powers[i] @ Gam for i in range(N)]
        for k in range(N):          # row block k is ζ_{k+1}
            for j in range(k + 1):
                Theta[k * na:(k + 1) * na, j * nu:(j + 1) * nu] = blocks[k - j]
        Qbar = scipy.linalg.block_diag(*([Qa] * (N - 1) + [S]))
        Rbar = scipy.linalg.block_diag(*([Rd] * N))
        TQ = Theta.T @ Qbar
        self.H = 2.0 * (TQ @ Theta + Rbar)
        self.H = 0.5 * (self.H + self.H.T)
        self.F = 2.0 * TQ @ Omega
        self.G = 2.0 * TQ
        self.Omega, self.Theta, self.Rbar = Omega, Theta, Rbar
        self.na, self.nu, self.N = na, nu, N
        C = np.atleast_2d(np.asarray(soft_rows, dtype=float)).reshape(-1, na)
        self.ns = C.shape[0]
        self.Cbar = scipy.linalg.block_diag(*([C] * N)) if self.ns else np.zeros((0, N * na))
        # rows of the torque deviation δτ_k = δτ_{-1} + Σ_{j<=k} Δ_j, k = 0..N-1
        self.Lsum = np.kron(np.tril(np.ones((N, N))), np.eye(nu))

    def soft_prediction(self, zeta0):
        """Free response of the soft outputs over the horizon, stacked (N·ns,).

        Parameters
        ----------
        zeta0 : ndarray (na,)
            Initial augmented state.

        Returns
        -------
        ndarray
        """
        return self.Cbar @ (self.Omega @ zeta0)


class QPSolver:
    """min ½ vᵀ H v + gᵀ v s.t. lbx ≤ v ≤ ubx, lba ≤ A v ≤ uba, H and A fixed, warm-started.

    Parameters
    ----------
    H, A : ndarray
        Fixed Hessian (n × n, positive definite) and constraint matrix (m × n).
    solver : str
        A key of :data:`QP_SOLVERS` available in this CasADi build.
    shift : ndarray of int, optional
        Warm start x0 = v[shift] from the last solution v (default: v itself).
    warm_start : bool, optional
        Start each solve from the last solution and its multipliers (default); False: from
        zero (qrqp cycles from some dual warm starts, docs/validation.md §V36).

    Attributes
    ----------
    solve_times : list of float
        Wall time of each solve (s).
    """

    def __init__(self, H, A, solver="qpoases", shift=None, warm_start=True):
        if solver not in QP_SOLVERS:
            raise ModelInputError(f"solver = {solver!r} is not allowed: use one of "
                                  + ", ".join(QP_SOLVERS))
        if not ca.has_conic(solver):
            raise ModelInputError(f"solver = {solver!r} is not available in this CasADi "
                                  "build; try 'qpoases'")
        self.n, self.m = H.shape[0], A.shape[0]
        self._H = ca.DM(H)
        self._A = ca.DM(A) if self.m else ca.DM(0, self.n)
        spA = ca.Sparsity.dense(self.m, self.n)
        self._spH, self._spA = ca.Sparsity.dense(self.n, self.n), spA
        with _silenced():
            self._conic = ca.conic("mpc_qp", solver, {"h": ca.Sparsity.dense(self.n, self.n),
                                                      "a": spA}, dict(QP_SOLVERS[solver]))
            self._conic(h=self._H, a=self._A, g=np.zeros(self.n))   # the first call prints
        self.solver = solver
        self.shift = None if shift is None else np.asarray(shift, dtype=int)
        self.warm_start = bool(warm_start)
        self.solve_times = []
        self.reset()

    def reset(self):
        """Forget the warm start and the timings."""
        self._x = np.zeros(self.n)
        self._lx = np.zeros(self.n)
        self._la = np.zeros(self.m)
        self.solve_times = []

    def solve(self, g, lbx, ubx, lba, uba, H=None, A=None):
        """Solve one QP from the shifted previous solution.

        Parameters
        ----------
        g, lbx, ubx : ndarray (n,)
            Gradient and simple bounds.
        lba, uba : ndarray (m,)
            Bounds of A v.
        H, A : ndarray, optional
            This sample's Hessian and constraint matrix, instead of the fixed ones (the
            real-time iteration relinearizes every sample).

        Returns
        -------
        v : ndarray (n,)
        ok : bool
            The solver's success flag.
        """
        t0 = time.perf_counter()
        r = self._conic(h=self._H if H is None else ca.DM(self._spH, H.ravel(order="F")),
                        a=self._A if A is None else ca.DM(self._spA, A.ravel(order="F")), g=g,
                        lbx=lbx, ubx=ubx, lba=lba, uba=uba, x0=self._x, lam_x0=self._lx,
                        lam_a0=self._la)
        self.solve_times.append(time.perf_counter() - t0)
        v = np.asarray(r["x"]).ravel()
        ok = bool(self._conic.stats().get("success", True)) and np.all(np.isfinite(v))
        if ok and self.warm_start:
            self._x = v if self.shift is None else v[self.shift]
            self._lx = np.asarray(r["lam_x"]).ravel()
            self._la = np.asarray(r["lam_a"]).ravel()
        return v, ok
