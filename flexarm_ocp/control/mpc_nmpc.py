"""Nonlinear MPC by the real-time iteration (docs/formulation.md §F12): one Gauss–Newton SQP
step per sample on the multiple-shooting problem of the nonlinear reduced model.

Each sample is split in two phases around the measurement:

* **preparation** (after the last torque was applied, before the next measurement): with
  the guess (ζ̄_k, Δ̄_k) shifted from the last solution, ζ̄_0 the predicted next state, the
  prediction intervals (:mod:`~flexarm_ocp.control.mpc_intervals`: RK4 with exact Jacobians
  per interval, or the exponential integrator with the sample's linearization where RK4
  would not fit the period) give the end states F(x̄_k, τ̄_k) and the sensitivities
  A_k, B_k; the QP in the deviations d_k = ζ_k − ζ̄_k,
  w_k = Δ_k − Δ̄_k, with the linearized dynamics d_{k+1} = Φ_k d_k + Γ_k w_k + c_k (c_k the
  shooting defects), is condensed with d_0 left free: its Hessian and constraint matrix are
  handed to the QP solver, its gradient and bounds are kept as affine maps of d_0 (same
  cost, hard and soft constraints as linear MPC; the cost is a linear least-squares one, so
  the Hessian is the Gauss–Newton one);
* **feedback** (the measurement known): d_0 = ζ_0 − ζ̄_0, the gradient and bounds from their
  maps, one QP solve; the full step is taken and Δ_0 applied.

The intervals write into preallocated NumPy buffers (``Function.buffer``), so no dense
matrix is converted between CasADi and NumPy per sample.
"""
from __future__ import annotations

import time

import numpy as np

from .mpc_intervals import choose_integrator
from .mpc_qp import make_solver

__all__ = ["RTIEngine"]


class RTIEngine:
    """The real-time-iteration engine of an :class:`~flexarm_ocp.control.mpc.MPCController`.

    Parameters
    ----------
    problem : MPCProblem
        The problem (``kind='nmpc'``): prediction model, its goal, the torque-rate-weighted
        LQR (weights, terminal cost), limits, soft outputs, penalties, solver, reference.

    Attributes
    ----------
    problem : MPCProblem
    intervals : RK4Intervals or ExponentialIntervals
        The prediction intervals.
    integrator : str
        Their name, 'rk4' or 'exponential'.
    substeps : int
        RK4 steps per control period (ω_max h <= 1 for the fastest mode of the prediction
        model); 1 for the exponential integrator.
    solve_times : list of float
        Wall time of each feedback phase (gradient and bounds from d_0, one QP).
    prepare_times : list of float
        Wall time of each preparation phase (integration, linearization, condensing).
    linearizations : int
        Preparations since :meth:`reset` that took new sensitivities and handed a new QP
        matrix to the solver (every one with RK4; with the exponential integrator those
        where its held linearization moved, the others update the QP's vectors only).
    """

    def __init__(self, problem):
        p = self.problem = problem
        pred, design = p.prediction_model, p.design
        nx, nu, N, T = pred.nx, pred.n_joints, p.horizon, p.control_period
        self.nx, self.nu, self.na, self.N, self.T = nx, nu, nx + nu, N, T
        w_max = float(np.abs(np.linalg.eigvals(np.asarray(design.sys.A))).max())
        self.intervals = choose_integrator(pred, T, N, w_max, p.integrator)
        self.integrator, self.substeps = self.intervals.name, self.intervals.substeps
        self.ns = p.n_soft
        self.reference = p.reference
        C, lo, hi = p.scaled_soft()
        lo_tau, hi_tau = p.torque_bounds
        self._setup_numbers(np.asarray(p.x_prediction, float), np.asarray(p.tau_eq, float),
                            design, C, lo, hi, lo_tau, hi_tau, np.asarray(p.torque_rate, float),
                            np.asarray(p.soft_penalty, float))
        self._ready = False
        self._linearize(0.0, set_solver=False)       # at the goal: a valid Hessian
        self.solver = make_solver(self._H, self._A, p.solver, warm_start=p.warm_start,
                                  max_iter=p.max_iter)
        self._dense = hasattr(self.solver, "set_matrices")
        self._at_goal = True           # the solver holds the goal's linearization already
        self.reset()

    def _setup_numbers(self, x_eq, tau0, design, C, lo, hi, lo_tau, hi_tau, rate, penalty):
        """The constant parts of the QP and the preallocated arrays of the preparation."""
        N, nx, nu, na, ns, T = self.N, self.nx, self.nu, self.na, self.ns, self.T
        self._x_eq, self._tau0 = x_eq, tau0
        self._C = np.asarray(C, float).reshape(ns, na)
        Qa = np.block([[design.Q * T, np.zeros((nx, nu))], [np.zeros((nu, nx)), design.R * T]])
        self._Qs = np.stack([Qa] * (N - 1) + [np.asarray(design.S)])   # (N, na, na)
        self._rd = np.tile(1.0 / design.torque_rate_tolerance**2 / T, N)  # diag of R̄
        nt = N * nu if np.any(np.isfinite(np.r_[lo_tau, hi_tau])) else 0
        fc, n = N * nu, N * nu + N * ns
        m = nt + 2 * N * ns
        self.n, self.m, self._nt = n, m, nt
        self._M = np.zeros((N + 1, na, fc + 1 + na))  # per step [Θ rows | free | Θ0 rows]
        self._M[0, :, fc + 1:] = np.eye(na)          # d_0 itself
        self._powers = np.zeros((N + 1, na, na))     # Φ^i of constant sensitivities
        self._powers[0] = np.eye(na)
        self._condensed = False                      # H, A, G0, L0 hold the solver's Φ, Γ
        self.linearizations = 0
        self._G = np.zeros((N + 1, na, nu))          # Φ^i Γ, and a zero block
        k, j = np.indices((N, N))
        self._toeplitz = np.where(j <= k, k - j, N)  # block (k, j) of Θ: Φ^{k−j} Γ or zero
        self._Phi = np.zeros((N, na, na))
        self._Phi[:, nx:, nx:] = np.eye(nu)
        self._Gam = np.zeros((N, na, nu))
        self._Gam[:, nx:, :] = np.eye(nu)
        self._Z, self._D = np.zeros((N + 1, na)), np.zeros((N, nu))
        self._Zr, self._Dr = np.zeros((N, na)), np.zeros((N, nu))
        pen = np.tile(penalty, N)
        H = np.zeros((n, n))
        H[fc:, fc:] = np.diag(2e-3 * pen)
        A, L0 = np.zeros((m, n)), np.zeros((m, na))
        lower, upper = np.zeros(n + m), np.zeros(n + m)
        upper[fc:n] = np.inf                           # slacks >= 0
        if nt:
            A[:nt, :fc] = np.kron(np.tril(np.ones((N, N))), np.eye(nu))
            L0[:nt, nx:] = np.tile(np.eye(nu), (N, 1))
        if ns:
            I = np.eye(N * ns)
            A[nt:nt + N * ns, fc:] = I
            A[nt + N * ns:, fc:] = -I
            upper[n + nt:n + nt + N * ns] = np.inf
            lower[n + nt + N * ns:] = -np.inf
        self._H, self._A, self._L0, self._lo, self._hi = H, A, L0, lower, upper
        self._g, self._G0 = np.concatenate([np.zeros(fc), pen]), np.zeros((n, na))
        self._rate = np.tile(rate * T, N)
        self._lo_tau, self._hi_tau = np.tile(lo_tau, N), np.tile(hi_tau, N)
        self._lo_s, self._hi_s = np.tile(lo, N), np.tile(hi, N)

    def _condense(self, c):
        """The rows of d_1..d_N = Θ w + f + Θ0 d_0 into ``_M`` (c: the shooting defects)."""
        M, Phi, Gam, nu, fc = self._M, self._Phi, self._Gam, self.nu, self.N * self.nu
        for k in range(self.N):      # d_{k+1} = Φ_k d_k + Γ_k w_k + c_k
            np.matmul(Phi[k], M[k], out=M[k + 1])
            M[k + 1, :, k * nu:(k + 1) * nu] = Gam[k]
            M[k + 1, :, fc] += c[k]
        return M[1:]

    def _condense_constant(self, c):
        """:meth:`_condense` for sensitivities the same at every interval (the exponential
        integrator's): Θ is block Toeplitz, Θ_kj = Φ^{k−j} Γ, Θ0 row k is Φ^{k+1}, and the
        free column f_{k+1} = Σ_{j≤k} Φ^{k−j} c_j; the powers by doubling, f by a
        Hillis–Steele scan (log₂ N batched products instead of N)."""
        M, N, fc = self._M, self.N, self.N * self.nu
        Phi, Gam = self._Phi[0], self._Gam[0]
        P = self._powers
        b = 1
        while b <= N:                                # P[b:2b] = Φ^b P[0:b]
            Pb = P[b - 1] @ Phi
            P[b:2 * b] = np.matmul(Pb, P[:min(b, N + 1 - b)])
            b *= 2
        G = np.matmul(P[:N], Gam)                    # Φ^i Γ
        self._G[:N] = G
        T = self._G[self._toeplitz]                  # (N, N, na, nu), zero above the diagonal
        M[1:, :, :fc] = T.transpose(0, 2, 1, 3).reshape(N, self.na, fc)
        M[1:, :, fc + 1:] = P[1:N + 1]
        return self._free_column(c)

    def _free_column(self, c):
        """The free column of :meth:`_condense_constant` alone, Φ and its powers kept."""
        M, N, fc, P = self._M, self.N, self.N * self.nu, self._powers
        f = np.array(c, dtype=float)
        s = 1
        while s < N:                                 # f_k += Φ^s f_{k−s}
            f[s:] += f[:-s] @ P[s].T
            s *= 2
        M[1:, :, fc] = f
        return M[1:]

    def _linearize(self, t, set_solver=True):
        """Preparation at the guess (ζ̄, Δ̄) in ``_Z``, ``_D`` for the sample at time t:
        integrate and linearize the N intervals, condense, and hand H and A to the solver."""
        N, nx, na, ns, n, nt = self.N, self.nx, self.na, self.ns, self.n, self._nt
        Z, D, fc = self._Z, self._D, self.N * self.nu
        if self.reference is not None:
            zr, dr = self.reference(t, N)
            self._Zr[:] = zr
            self._Dr[:] = dr
        taus = Z[:N, nx:] + D
        iv = self.intervals
        np.add(self._x_eq, Z[:N, :nx], out=iv.xin)
        np.add(self._tau0, taus, out=iv.uin)
        iv()
        c = np.hstack([iv.xn - self._x_eq - Z[1:, :nx], taus - Z[1:, nx:]])
        held = not iv.changed and self._condensed  # the same Φ, Γ: only the free column
        if held:
            Mk = self._free_column(c)
        else:
            self.linearizations += 1
            self._Phi[:, :nx, :nx] = iv.A
            self._Phi[:, :nx, nx:] = iv.B
            self._Gam[:, :nx, :] = iv.B
            constant = iv.name == "exponential"
            Mk = self._condense_constant(c) if constant else self._condense(c)
        H, g, lo, hi = self._H, self._g, self._lo, self._hi
        qz = np.einsum("kij,kj->ki", self._Qs, Z[1:] - self._Zr).reshape(-1)
        rd = self._rd * (D - self._Dr).reshape(-1)
        if held:                                      # H, G0, A, L0 as they were
            Th = self._Th
            qf = np.einsum("kij,kj->ki", self._Qs, Mk[:, :, fc]).reshape(-1)
            g[:fc] = 2.0 * (Th.T @ (qf + qz) + rd)
        else:
            QM = np.matmul(self._Qs, Mk).reshape(N * na, -1)
            Th = Mk[:, :, :fc].reshape(N * na, fc)
            TQM = Th.T @ QM                           # [ΘᵀQΘ | ΘᵀQ f | ΘᵀQ Θ0]
            H[:fc, :fc] = 2.0 * TQM[:, :fc]
            H[np.arange(fc), np.arange(fc)] += 2.0 * self._rd
            g[:fc] = 2.0 * (TQM[:, fc] + Th.T @ qz + rd)
            self._G0[:fc] = 2.0 * TQM[:, fc + 1:]
        lo[:fc] = -self._rate - D.reshape(-1)
        hi[:fc] = self._rate - D.reshape(-1)
        if nt:
            base = (Z[0, nx:] + np.cumsum(D, axis=0)).reshape(-1)
            lo[n:n + nt] = self._lo_tau - base
            hi[n:n + nt] = self._hi_tau - base
        if ns:
            r1, r2 = nt + N * ns, nt + 2 * N * ns
            y = ((Mk[:, :, fc] + Z[1:]) @ self._C.T).reshape(-1)
            if not held:
                CM = np.matmul(self._C, Mk)            # (N, ns, columns of M)
                CT = CM[:, :, :fc].reshape(N * ns, fc)
                CT0 = CM[:, :, fc + 1:].reshape(N * ns, na)
                self._A[nt:r1, :fc], self._A[r1:r2, :fc] = CT, CT
                self._L0[nt:r1], self._L0[r1:r2] = CT0, CT0
            lo[n + nt:n + r1] = self._lo_s - y
            hi[n + r1:n + r2] = self._hi_s - y
        if not held:
            self._Th, self._Th0 = Th, Mk[:, :, fc + 1:].reshape(N * na, na)
        self._zbar = (Z[1:] + Mk[:, :, fc]).reshape(-1)
        if set_solver and self._dense and not held:
            self.solver.set_matrices(H, self._A)
        self._condensed = True
        self._ready = True

    def reset(self):
        """Forget the trajectory guess, the warm start and the timings, and prepare the first
        sample at the goal (the guess every RTI starts from: the goal held over the horizon),
        so the first sample is a feedback phase like every other, not a preparation too."""
        self._last = None
        self.solver.reset()
        if not self._at_goal:          # (skipped when the solver holds the goal's QP already)
            self._Z[:] = 0.0
            self._D[:] = 0.0
            self._linearize(0.0)
            self._at_goal = True
        self._ready = True
        self.solve_times, self.prepare_times = [], []
        self.linearizations = 0
        self.timed_out = False

    def prepare(self, t_next, prev):
        """Preparation phase for the sample at ``t_next``: shift the last solution into the
        guess and linearize and condense about it (before the measurement).

        Parameters
        ----------
        t_next : float
            Time of the next sample (s).
        prev : ndarray (nu,)
            δτ applied now (the next sample's held torque).
        """
        t0 = time.perf_counter()
        N, na, nu = self.N, self.na, self.nu
        Z, D = self._Z, self._D
        self._at_goal = False
        if self._last is not None:                   # a fresh solution: Z = ζ_1..ζ_N, ζ_N
            d0, w = self._last
            zn = (self._zbar + self._Th0 @ d0 + self._Th @ w).reshape(N, na)
            dn = D + w.reshape(N, nu)
            Z[:N] = zn
            Z[N] = zn[-1]
            D[:N - 1] = dn[1:]
            D[N - 1] = 0.0
        elif self._ready:                            # no new solution: shift the guess
            Z[:N] = Z[1:].copy()
            D[:N - 1] = D[1:].copy()
            D[N - 1] = 0.0
        Z[0, self.nx:] = prev
        self._last = None
        if self._ready:
            self._linearize(t_next)
            self.prepare_times.append(time.perf_counter() - t0)

    def step(self, t, dx, prev, time_left=None):
        """Feedback phase: one QP for the measured deviation state (after a failed QP the next
        sample also prepares, from a constant guess at its state).

        Parameters
        ----------
        t : float
            Sample time (s).
        dx : ndarray (nx,)
            Prediction-model state minus the goal state.
        prev : ndarray (nu,)
            Torque deviation held over the last period.
        time_left : float, optional
            Seconds the QP solver may take.

        Returns
        -------
        delta : ndarray (N, nu)
            The planned torque increments; the first is applied.
        ok : bool
            Whether the QP was solved.
        slack : float
            Largest normalised slack.
        """
        N, nu, n, nx = self.N, self.nu, self.n, self.nx
        if not self._ready:
            self._at_goal = False
            self._Z[:, :nx] = dx
            self._Z[:, nx:] = prev
            self._D[:] = 0.0
            self._linearize(t)
        t0 = time.perf_counter()
        d0 = np.concatenate([dx, prev]) - self._Z[0]
        g = self._g + self._G0 @ d0
        shift = self._L0 @ d0
        lower, upper = self._lo.copy(), self._hi.copy()
        lower[n:] -= shift
        upper[n:] -= shift
        if self._dense:
            v, ok = self.solver.solve(g, lower, upper, time_limit=time_left)
            self.timed_out = not ok and self.solver.stopped
        else:
            v, ok = self.solver.solve(g, lower[:n], upper[:n], lower[n:], upper[n:],
                                      H=self._H, A=self._A)
            self.timed_out = False
        self.solve_times.append(time.perf_counter() - t0)
        if not ok:
            if not self.timed_out:
                self._ready = False                  # start again from the next state
            return np.zeros((N, nu)), False, 0.0
        w = v[:N * nu]
        self._last = (d0, w)
        slack = float(np.max(v[N * nu:])) if self.ns else 0.0
        return (self._D + w.reshape(N, nu)), True, slack
