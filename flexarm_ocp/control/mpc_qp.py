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

import time

import casadi as ca
import numpy as np
import scipy.linalg

from ..core.errors import ModelInputError
from .mpc_realtime import DAQPSolver, daqp_available, silenced

__all__ = ["zoh", "CondensedQP", "QPSolver", "QP_SOLVERS", "SOLVER_NAMES", "LinearEngine",
           "make_solver", "plugin", "available", "silenced"]

#: CasADi conic plugins accepted for the condensed QP, with their options (names checked
#: against ``casadi.doc_conic``); 'qpoases' is the default, see docs/formulation.md §F12
QP_SOLVERS = {
    "qpoases": {"printLevel": "none", "hessian_type": "posdef", "error_on_fail": False},
    "casadi-daqp": {"error_on_fail": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "polish": True,
                      "max_iter": 20000}, "error_on_fail": False},
    "proxqp": {"proxqp": {"eps_abs": 1e-9}, "error_on_fail": False},
    "qrqp": {"print_iter": False, "print_header": False, "error_on_fail": False},
}

#: every accepted solver name: 'daqp' (the daqp package, dense dual active set, the default)
#: and the CasADi conics
SOLVER_NAMES = ("daqp",) + tuple(QP_SOLVERS)


def plugin(name):
    """The CasADi conic plugin of a solver name of :data:`QP_SOLVERS`.

    Parameters
    ----------
    name : str

    Returns
    -------
    str
    """
    return "daqp" if name == "casadi-daqp" else name


def available(name):
    """Whether a solver name can be used here (package installed, plugin in this CasADi).

    Parameters
    ----------
    name : str

    Returns
    -------
    bool
    """
    if name == "daqp":
        return daqp_available()
    return name in QP_SOLVERS and ca.has_conic(plugin(name))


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
        zero (qrqp cycled from some dual warm starts).

    Attributes
    ----------
    solve_times : list of float
        Wall time of each solve (s).
    """

    def __init__(self, H, A, solver="qpoases", shift=None, warm_start=True):
        if solver not in QP_SOLVERS:
            raise ModelInputError(f"solver = {solver!r} is not allowed: use one of "
                                  + ", ".join(QP_SOLVERS))
        if not ca.has_conic(plugin(solver)):
            raise ModelInputError(f"solver = {solver!r} is not available in this CasADi "
                                  "build; try 'qpoases'")
        self.n, self.m = H.shape[0], A.shape[0]
        self._H = ca.DM(H)
        self._A = ca.DM(A) if self.m else ca.DM(0, self.n)
        spA = ca.Sparsity.dense(self.m, self.n)
        self._spH, self._spA = ca.Sparsity.dense(self.n, self.n), spA
        with silenced():
            self._conic = ca.conic("mpc_qp", plugin(solver),
                                   {"h": ca.Sparsity.dense(self.n, self.n), "a": spA},
                                   dict(QP_SOLVERS[solver]))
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


def make_solver(H, A, name, shift=None, warm_start=True, max_iter=500):
    """The QP solver of a name: :class:`~flexarm_ocp.control.mpc_realtime.DAQPSolver` for
    ``'daqp'``, else a CasADi conic (:class:`QPSolver`; ``'casadi-daqp'`` is CasADi's DAQP
    plugin).

    Parameters
    ----------
    H, A : ndarray
        Hessian and constraint matrix.
    name : str
        ``'daqp'`` or a key of :data:`QP_SOLVERS`.
    shift : ndarray of int, optional
        Warm-start shift of a CasADi solver.
    warm_start : bool, optional
        Hot/warm start from the last solve.
    max_iter : int, optional
        DAQP's iteration cap.

    Returns
    -------
    DAQPSolver or QPSolver
    """
    if name == "daqp":
        return DAQPSolver(H, A, max_iter=max_iter, warm_start=warm_start)
    return QPSolver(H, A, name, shift=shift, warm_start=warm_start)


class LinearEngine:
    """The condensed QP of linear MPC for one :class:`~flexarm_ocp.control.mpc_problem.MPCProblem`:
    fixed Hessian and constraint matrix, gradient and bounds per sample.

    The variables are v = [Δ_0..Δ_{N−1}; slacks]; the rows are the torque bounds on
    δτ_k = δτ_{−1} + Σ_{j≤k} Δ_j (when any is finite), then C ζ + s ≥ lower and
    C ζ − s ≤ upper for the scaled soft outputs.

    Parameters
    ----------
    problem : MPCProblem
        The problem (``kind='linear'``).

    Attributes
    ----------
    problem : MPCProblem
    qp : CondensedQP
        The condensed prediction.
    H, A : ndarray
        Hessian (with the slacks' small quadratic term) and constraint matrix.
    lbx, ubx : ndarray
        Simple bounds: the torque-rate bounds on the increments, slacks >= 0.
    shift : ndarray of int
        Warm start x0 = v[shift] from the last solution.
    slack_gradient : ndarray (N·ns,)
        Gradient of the slacks (the L1 penalties).
    torque_rows : bool
        Whether the first N·nu rows of ``A`` bound the torque.
    lo_tau, hi_tau : ndarray (N·nu,)
        Bounds of δτ_k over the horizon.
    lo_soft, hi_soft : ndarray (N·ns,)
        Scaled soft bounds over the horizon.
    solver : QPSolver
        The QP solver with its warm start.
    reference : callable or None
        The tracked plan's reference.
    """

    def __init__(self, problem):
        p = self.problem = problem
        N, T = p.horizon, p.control_period
        Phi, Gam, Qa, Rd = p.augmented()
        C, lo, hi = p.scaled_soft()
        nu, na = Gam.shape[1], Gam.shape[0]
        self.qp = CondensedQP(Phi, Gam, Qa, Rd, p.design.S, N, C)
        q = self.qp
        ns = q.ns
        n = N * nu + N * ns
        H = np.zeros((n, n))
        H[:N * nu, :N * nu] = q.H
        penalty = np.asarray(p.soft_penalty, dtype=float)
        if ns:
            H[N * nu:, N * nu:] = np.diag(np.tile(2e-3 * penalty, N))
        self.slack_gradient = np.tile(penalty, N)
        lo_tau, hi_tau = p.torque_bounds
        rows = []
        self.torque_rows = p.has_torque_bounds
        if self.torque_rows:
            rows.append(np.hstack([q.Lsum, np.zeros((N * nu, N * ns))]))
        if ns:
            CT = q.Cbar @ q.Theta
            I = np.eye(N * ns)
            rows += [np.hstack([CT, I]), np.hstack([CT, -I])]
        A = np.vstack(rows) if rows else np.zeros((0, n))
        self.lo_tau, self.hi_tau = np.tile(lo_tau, N), np.tile(hi_tau, N)
        self.lo_soft, self.hi_soft = np.tile(lo, N), np.tile(hi, N)
        r = np.tile(np.asarray(p.torque_rate, dtype=float) * T, N)
        self.lbx = np.concatenate([-r, np.zeros(N * ns)])
        self.ubx = np.concatenate([r, np.full(N * ns, np.inf)])
        shift = np.concatenate([np.minimum(np.arange(N * nu) + nu, N * nu - nu
                                           + np.arange(N * nu) % nu),
                                N * nu + np.minimum(np.arange(N * ns) + ns, N * ns - ns
                                                    + np.arange(N * ns) % ns)])
        self.H, self.A, self.shift = H, A, shift.astype(int)
        self.nu, self.ns, self.na, self.N, self.T = nu, ns, na, N, T
        self.reference = p.reference
        self.solver = make_solver(H, A, p.solver, shift=self.shift, warm_start=p.warm_start,
                                  max_iter=p.max_iter)
        self._dense = not isinstance(self.solver, QPSolver)
        self._prepare_maps()

    def _prepare_maps(self):
        """One matrix W and offset w0 with [g; lower; upper] = W ζ0 + w0 (lower, upper of
        [v; A v]), and the buffer they are evaluated into (no allocation per sample)."""
        m = self.affine_maps()
        n, na = self.H.shape[0], self.qp.na
        zero = np.zeros((n, na))
        self._W = np.vstack([m["g_map"], zero, m["lba_map"], zero, m["uba_map"]])
        self._w0 = np.concatenate([m["g_offset"], self.lbx, m["lba_offset"], self.ubx,
                                   m["uba_offset"]])
        self._rows = (n, 2 * n + self.A.shape[0])
        self._buf = np.empty(self._w0.size)
        self._z0 = np.empty(na)

    @property
    def solve_times(self):
        """list of float: wall time of each QP solve (s) since the last reset."""
        return self.solver.solve_times

    def reset(self):
        """Forget the warm start and the timings."""
        self.solver.reset()

    @property
    def timed_out(self):
        """bool: whether the last solve stopped at the time limit or the iteration cap."""
        return bool(getattr(self.solver, "stopped", False))

    def prepare(self, t_next, prev):
        """Nothing to prepare: the condensed QP is fixed (the real-time iteration
        relinearizes here).

        Parameters
        ----------
        t_next : float
            Time of the next sample (s).
        prev : ndarray
            δτ applied now.
        """

    def step(self, t, dx, prev, time_left=None):
        """One sample: the QP for ζ0 = [dx; prev], solved from the shifted warm start.

        Parameters
        ----------
        t : float
            Sample time (s).
        dx : ndarray (nx,)
            Prediction-model state minus the goal state.
        prev : ndarray (nu,)
            δτ held over the last period.
        time_left : float, optional
            Seconds the solver may take (DAQP stops there and reports failure).

        Returns
        -------
        delta : ndarray (N, nu)
            The optimal torque increments Δ_0..Δ_{N−1} (Δ_0 is applied).
        ok : bool
            The solver's success flag.
        slack : float
            Largest scaled slack.
        """
        N, nu, ns, na = self.N, self.nu, self.ns, self.na
        z0, buf = self._z0, self._buf
        z0[:na - nu] = dx
        z0[na - nu:] = prev
        np.matmul(self._W, z0, out=buf)
        buf += self._w0
        n, k = self._rows
        g, lower, upper = buf[:n], buf[n:k], buf[k:]
        if self.reference is not None:
            q = self.qp
            zref, dref = self.reference(t, N)
            g[:N * nu] -= q.G @ zref.ravel() + 2.0 * (q.Rbar @ dref.ravel())
        if self._dense:
            v, ok = self.solver.solve(g, lower, upper, time_limit=time_left)
        else:
            v, ok = self.solver.solve(g, lower[:n], upper[:n], lower[n:], upper[n:])
        slack = float(np.max(v[N * nu:])) if ns and ok else 0.0
        return v[:N * nu].reshape(N, nu), ok, slack

    def affine_maps(self):
        """The QP's gradient and row bounds as affine maps of ζ0 (regulation, no reference).

        g = g_map ζ0 + g_offset, lba = lba_map ζ0 + lba_offset, uba = uba_map ζ0 +
        uba_offset; rows without a bound have a zero map and an infinite offset.

        Returns
        -------
        dict
            ``H``, ``A``, ``g_map``, ``g_offset``, ``lba_map``, ``lba_offset``, ``uba_map``,
            ``uba_offset``, ``lbx``, ``ubx``, ``shift``.
        """
        q, N, nu, ns = self.qp, self.N, self.nu, self.ns
        na, nv = q.na, self.H.shape[0]
        g_map = np.zeros((nv, na))
        g_map[:N * nu] = q.F
        g_off = np.concatenate([np.zeros(N * nu), self.slack_gradient])
        lmaps, lo, umaps, hi = [], [], [], []
        if self.torque_rows:
            held = np.zeros((N * nu, na))
            held[:, na - nu:] = -np.tile(np.eye(nu), (N, 1))
            lmaps.append(held)
            umaps.append(held)
            lo.append(self.lo_tau)
            hi.append(self.hi_tau)
        if ns:
            M = -(q.Cbar @ q.Omega)
            zero = np.zeros_like(M)
            lmaps += [M, zero]
            umaps += [zero, M]
            lo += [self.lo_soft, np.full(N * ns, -np.inf)]
            hi += [np.full(N * ns, np.inf), self.hi_soft]

        def stack(parts):
            return np.vstack(parts) if parts else np.zeros((0, na))

        def flat(parts):
            return np.concatenate(parts) if parts else np.zeros(0)
        return {"H": self.H, "A": self.A, "g_map": g_map, "g_offset": g_off,
                "lba_map": stack(lmaps), "lba_offset": flat(lo), "uba_map": stack(umaps),
                "uba_offset": flat(hi), "lbx": self.lbx, "ubx": self.ubx, "shift": self.shift}
