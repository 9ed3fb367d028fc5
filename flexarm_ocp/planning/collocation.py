"""Direct collocation of a second-order implicit system, solved by IPOPT through CasADi.

The system is M(q) a + f(q, q̇) − B τ = 0 with the accelerations a as algebraic variables
(docs/formulation.md §F8).  Per interval k of length h = T/N the differential state is X = (q, q̇, τ) — the
torque is a state driven by its rate u (piecewise constant), so planned torques are continuous
and piecewise linear, and ∫τ̇² and torque-rate limits are direct — or X = (q, q̇) with a
piecewise-constant τ (used for the rigid-arm minimum-time bound, whose optimum is bang-bang).

Collocation with the points 0 = c₀ < c₁ < … < c_d ≤ 1 (Radau IIA — stiffly accurate, L-stable,
so unresolved stiff modes are damped rather than amplified — or Gauss-Legendre):

    Σ_j C[j, r] X_{k,j} = h F(X_{k,r}, a_{k,r}, u_k),   R(q_{k,r}, q̇_{k,r}, a_{k,r}, τ_{k,r}) = 0,
    X_{k+1} = Σ_j D[j] X_{k,j},

with C the derivative matrix of the Lagrange basis and D its end values.  Every variable is
scaled by its natural size and every constraint row by its natural magnitude, so IPOPT sees
numbers of order one whatever the arm.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .derivatives import constraint_jacobian, lagrangian_hessian, objective_gradient
from .grid import collocation_matrices, mesh_fractions, mesh_times
from .terminal import terminal_indices


@dataclass
class System:
    """What the transcription needs to know about the dynamics.

    Attributes
    ----------
    nq, nu : int
        Coordinates and torques.
    residual : casadi.Function
        (q, dq, a, tau) -> M a + f − B tau, SX inside.
    tip : casadi.Function or None
        q -> tip elastic deflection (for the ∫ tip² objective).
    """

    nq: int
    nu: int
    residual: ca.Function
    tip: ca.Function | None = None


@dataclass
class Scales:
    """Natural sizes of the variables and of the residual rows (physical = scale × scaled)."""

    q: np.ndarray
    dq: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    u: np.ndarray
    residual: np.ndarray
    T: float


@dataclass
class Settings:
    """Transcription and objective settings (see :func:`flexarm_ocp.planning.plan`)."""

    intervals: int = 100
    degree: int = 3
    scheme: str = "radau"
    torque_state: bool = True
    free_time: bool = False
    w_time: float = 0.0
    w_effort: float = 1.0
    w_rate: float = 1e-4
    w_tip: float = 0.0
    w_elastic: float = 0.0
    elastic: np.ndarray = None   # indices of the elastic coordinates (for w_elastic)
    T_ref: float = 1.0
    tau_ref: np.ndarray = None
    tip_ref: float = 1.0
    # path bounds on linear maps of q (the links' tip deflections, docs/formulation.md §F8):
    # rows (n_b, nq), their scales (n_b,) and bounds (n_b,) in the same units (inf: none)
    deflection_rows: np.ndarray = None
    deflection_scale: np.ndarray = None
    deflection_bound: np.ndarray = None
    # the mesh: each interval's share of the duration (N,), summing to 1; None: uniform (T/N)
    fractions: np.ndarray = None


@dataclass
class Layout:
    """Where each piece of the decision vector sits (in scaled units)."""

    n: int
    X: list = field(default_factory=list)   # (N+1) slices of boundary states
    Xc: list = field(default_factory=list)  # N lists of d slices
    A: list = field(default_factory=list)   # N lists of d slices
    U: list = field(default_factory=list)   # N slices
    T: slice | None = None
    S: slice | None = None                  # extra variables of a terminal term


class Transcription:
    """The collocation NLP of one system, built once and solvable many times.

    Parameters
    ----------
    system : System
        Dynamics.
    scales : Scales
        Variable and residual scales.
    settings : Settings
        Grid and objective.
    terminal : Terminal, optional
        A cost and constraints on the final state and extra variables
        (:mod:`flexarm_ocp.planning.terminal`).
    """

    def __init__(self, system, scales, settings, terminal=None):
        self.system, self.scales, self.settings = system, scales, settings
        self.terminal = terminal
        s = settings
        self.c, self.C, self.D, self.W = collocation_matrices(s.degree, s.scheme)
        nq, nu = system.nq, system.nu
        self.nxs = 2 * nq + (nu if s.torque_state else 0)
        self.fractions = mesh_fractions(s.intervals, s.fractions)
        self._build()

    # ---------------------------------------------------------------- helpers
    def state_scale(self):
        """Scale of the differential state X = (q, q̇[, τ]), physical = scale × scaled.

        Returns
        -------
        ndarray (nxs,)
            ``scales.q``, ``scales.dq`` and, with the torque as a state, ``scales.tau``
            stacked; nxs = 2 nq (+ nu).
        """
        sc = self.scales
        parts = [sc.q, sc.dq] + ([sc.tau] if self.settings.torque_state else [])
        return np.concatenate(parts)

    def _interval_function(self):
        """One interval's constraints and cost, in scaled variables."""
        sys_, sc, s = self.system, self.scales, self.settings
        nq, nu, d, nxs = sys_.nq, sys_.nu, s.degree, self.nxs
        xs_scale = self.state_scale()
        X0 = ca.SX.sym("X0", nxs)
        Xc = ca.SX.sym("Xc", nxs, d)
        Ac = ca.SX.sym("Ac", nq, d)
        U = ca.SX.sym("U", nu)
        T = ca.SX.sym("T")
        frac = ca.SX.sym("F")            # the interval's share of T (a constant of the mesh)
        h = T * sc.T * frac
        Xall = [X0 * xs_scale] + [Xc[:, j] * xs_scale for j in range(d)]
        u = U * (sc.u if s.torque_state else sc.tau)
        g_col, g_dyn, g_path = [], [], []
        cost = 0
        tau_ref = s.tau_ref
        for r in range(1, d + 1):
            xr = Xall[r]
            q, dq = xr[:nq], xr[nq:2 * nq]
            tau = xr[2 * nq:] if s.torque_state else u
            a = Ac[:, r - 1] * sc.a
            deriv = sum(self.C[j, r] * Xall[j] for j in range(d + 1))
            rhs = ca.vertcat(dq, a, u) if s.torque_state else ca.vertcat(dq, a)
            g_col.append((deriv - h * rhs) / (xs_scale * sc.T * frac))
            g_dyn.append(sys_.residual(q, dq, a, tau) / sc.residual)
            if s.deflection_rows is not None:   # linear in q: rows of the dynamics block
                g_path.append(ca.mtimes(ca.DM(s.deflection_rows), q) / s.deflection_scale)
            L = s.w_effort * ca.sumsqr(tau / tau_ref)
            if s.torque_state:
                L += s.w_rate * ca.sumsqr(u * s.T_ref / tau_ref)
            if s.w_elastic > 0 and s.elastic is not None and len(s.elastic):
                # regularisation: mean square of the scaled elastic coordinates and rates
                e = list(s.elastic)
                L += s.w_elastic * (ca.sumsqr(xr[e] / sc.q[e])
                                    + ca.sumsqr(dq[e] / sc.dq[e])) / len(e)
            if s.w_tip > 0 and sys_.tip is not None:
                L += s.w_tip * (sys_.tip(q) / s.tip_ref) ** 2
            cost += self.W[r - 1] * h * L / s.T_ref
        X_end = sum(self.D[j] * Xall[j] for j in range(d + 1)) / xs_scale
        return ca.Function("interval", [X0, Xc, Ac, U, T, frac],
                           [ca.vertcat(*g_col), ca.vertcat(*g_dyn, *g_path), X_end, cost])

    # ------------------------------------------------------------------ build
    def _build(self):
        s = self.settings
        N, d, nq, nu, nxs = s.intervals, s.degree, self.system.nq, self.system.nu, self.nxs
        n_int = nxs * d + nq * d + nu
        n_s = self.terminal.n_s if self.terminal is not None else 0
        n = (N + 1) * nxs + N * n_int + 1 + n_s
        w = ca.MX.sym("w", n)
        lay = Layout(n=n)
        k = 0
        for _ in range(N + 1):
            lay.X.append(slice(k, k + nxs))
            k += nxs
        for _ in range(N):
            lay.Xc.append(slice(k, k + nxs * d))
            k += nxs * d
            lay.A.append(slice(k, k + nq * d))
            k += nq * d
            lay.U.append(slice(k, k + nu))
            k += nu
        lay.T = slice(k, k + 1)
        lay.S = slice(k + 1, k + 1 + n_s)
        self.layout = lay
        self._interval = self._interval_function()
        F = self._interval.map(N)
        X0 = ca.horzcat(*[w[lay.X[i]] for i in range(N)])
        XN = ca.horzcat(*[w[lay.X[i + 1]] for i in range(N)])
        Xc = ca.horzcat(*[ca.reshape(w[lay.Xc[i]], nxs, d) for i in range(N)])
        Ac = ca.horzcat(*[ca.reshape(w[lay.A[i]], nq, d) for i in range(N)])
        U = ca.horzcat(*[w[lay.U[i]] for i in range(N)])
        T = w[lay.T]
        g_col, g_dyn, X_end, cost = F(X0, Xc, Ac, U, ca.repmat(T, 1, N),
                                      ca.DM(self.fractions).T)
        g = [ca.vec(g_col), ca.vec(g_dyn), ca.vec(X_end - XN)]
        J = ca.sum2(cost)
        self._time_cost_rate = s.w_time * self.scales.T / s.T_ref if s.free_time else 0.0
        J += self._time_cost_rate * T
        self.ng_intervals = sum(v.numel() for v in g)
        if self.terminal is not None:
            cost_t, h_t = self.terminal.function(w[lay.X[N]], w[lay.S])
            J += cost_t
            g.append(h_t)
        self.w = w
        self.J = J
        self.g = ca.vertcat(*g)
        self.ng = self.g.shape[0]

    def hessian(self):
        """The exact Hessian of the Lagrangian, assembled interval by interval (once).

        Returns
        -------
        casadi.Function
            (x, p, lam_f, lam_g) → upper triangle of ∇²(lam_f J + lam_gᵀ g); see
            :mod:`flexarm_ocp.planning.derivatives`.
        """
        if getattr(self, "_hessian", None) is None:
            self._hessian = lagrangian_hessian(self._interval, self.layout, self.fractions,
                                               self.layout.n, self.ng, self._terminal_part())
        return self._hessian

    def jacobian(self):
        """The constraints and their Jacobian, assembled interval by interval (once).

        Returns
        -------
        casadi.Function
            (x, p) → (g, ∂g/∂x); see :mod:`flexarm_ocp.planning.derivatives`.
        """
        if getattr(self, "_jacobian", None) is None:
            self._jacobian = constraint_jacobian(
                self._interval, self.layout, self.fractions, self.layout.n,
                ca.Function("g", [self.w], [self.g]), self._terminal_part())
        return self._jacobian

    def gradient(self):
        """The objective and its gradient, assembled interval by interval (once).

        Returns
        -------
        casadi.Function
            (x, p) → (f, ∇f); see :mod:`flexarm_ocp.planning.derivatives`.
        """
        if getattr(self, "_gradient", None) is None:
            self._gradient = objective_gradient(
                self._interval, self.layout, self.fractions, self.layout.n,
                ca.Function("f", [self.w], [self.J, ca.MX(self._time_cost_rate)]),
                self._terminal_part())
        return self._gradient

    def _terminal_part(self):
        """(terminal, its global input indices, its first constraint row) or None."""
        if self.terminal is None:
            return None
        return self.terminal, terminal_indices(self.layout), self.ng_intervals

    def constraint_bounds(self):
        """Lower and upper bounds of the constraint rows: zero for the collocation, dynamics
        and continuity rows, ± the bounds of the path rows (the links' tip deflections, when
        set) and the terminal term's own bounds for its rows.

        Returns
        -------
        lbg, ubg : ndarray (ng,)
        """
        lbg, ubg = np.zeros(self.ng), np.zeros(self.ng)
        s = self.settings
        if s.deflection_rows is not None:
            # the dynamics block holds, per interval, d residuals then d path rows
            n_col = s.intervals * s.degree * self.nxs
            nq, d, nb = self.system.nq, s.degree, len(s.deflection_bound)
            per = d * (nq + nb)
            bound = np.tile(np.asarray(s.deflection_bound, float) / s.deflection_scale, d)
            for k in range(s.intervals):
                lo = n_col + k * per + d * nq
                lbg[lo:lo + d * nb], ubg[lo:lo + d * nb] = -bound, bound
        if self.terminal is not None:
            lbg[self.ng_intervals:] = self.terminal.h_lo
            ubg[self.ng_intervals:] = self.terminal.h_hi
        return lbg, ubg

    def solver(self, opts=None):
        """Create (once) the IPOPT solver of this NLP.

        Parameters
        ----------
        opts : dict, optional
            Extra options for ``casadi.nlpsol``.

        Returns
        -------
        casadi.Function
        """
        opts = dict(opts or {})
        key = repr(sorted(opts.items()))
        cache = getattr(self, "_solvers", {})
        if key not in cache:
            base = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                    "ipopt.tol": 1e-8, "ipopt.constr_viol_tol": 1e-8,
                    "ipopt.max_iter": 1000, "ipopt.mu_strategy": "adaptive",
                    # the NLP is scaled by construction; MUMPS's own row/column scaling and
                    # permutation make its KKT solves inaccurate here (IPOPT then stalls
                    # with inertia corrections), so they are switched off
                    "ipopt.mumps_permuting_scaling": 0, "ipopt.mumps_scaling": 0}
            base["hess_lag"] = self.hessian()
            base["jac_g"] = self.jacobian()
            base["grad_f"] = self.gradient()
            base.update(opts)
            cache[key] = ca.nlpsol("plan", "ipopt", {"x": self.w, "f": self.J, "g": self.g},
                                   base)
            self._solvers = cache
        return cache[key]

    # ------------------------------------------------------------- unpacking
    def time_grid(self, T):
        """Times of interval boundaries (N+1,) and of collocation points (N, d).

        Parameters
        ----------
        T : float
            Duration of the motion (s).

        Returns
        -------
        tb : ndarray (N + 1,)
            Interval boundaries (s): k T/N on a uniform mesh, T Σ_{i<k} F_i on a refined one.
        tc : ndarray (N, d)
            Collocation times tb[k] + c_r h_k, r = 1 … d (s).
        """
        return mesh_times(T, self.fractions, self.c)

    def unpack(self, wopt):
        """Split a (scaled) solution vector into physical arrays.

        Parameters
        ----------
        wopt : array_like (layout.n,)
            Decision vector in scaled units, e.g. the ``x`` of an IPOPT solution.

        Returns
        -------
        dict
            T, X (N+1, nxs), Xc (N, d, nxs), A (N, d, nq), U (N, nu), all physical, and S:
            the terminal term's extra variables (empty without one).
        """
        lay, s = self.layout, self.settings
        N, d, nq, nxs = s.intervals, s.degree, self.system.nq, self.nxs
        w = np.asarray(wopt, dtype=float).ravel()
        xs = self.state_scale()
        X = np.array([w[lay.X[i]] for i in range(N + 1)]) * xs
        Xc = np.array([w[lay.Xc[i]].reshape(d, nxs) for i in range(N)]) * xs
        A = np.array([w[lay.A[i]].reshape(d, nq) for i in range(N)]) * self.scales.a
        uscale = self.scales.u if s.torque_state else self.scales.tau
        U = np.array([w[lay.U[i]] for i in range(N)]) * uscale
        T = float(w[lay.T][0]) * self.scales.T
        return {"T": T, "X": X, "Xc": Xc, "A": A, "U": U, "S": w[lay.S].copy()}

    def pack(self, T, X, Xc, A, U, S=None):
        """Inverse of :meth:`unpack`: physical arrays to a scaled decision vector.

        Parameters
        ----------
        T : float
            Duration (s).
        X : array_like (N + 1, nxs)
            States (q, q̇[, τ]) at the interval boundaries.
        Xc : array_like (N, d, nxs)
            States at the collocation points.
        A : array_like (N, d, nq)
            Accelerations at the collocation points.
        U : array_like (N, nu)
            Piecewise-constant control per interval: the torque rate (N m/s) with the torque
            as a state, else the torque (N m).
        S : array_like (n_s,), optional
            The terminal term's extra variables; default its ``s_guess``.

        Returns
        -------
        ndarray (layout.n,)
            The decision vector in scaled units.
        """
        lay, s = self.layout, self.settings
        N = s.intervals
        w = np.zeros(lay.n)
        xs = self.state_scale()
        uscale = self.scales.u if s.torque_state else self.scales.tau
        for i in range(N + 1):
            w[lay.X[i]] = X[i] / xs
        for i in range(N):
            w[lay.Xc[i]] = (Xc[i] / xs).ravel()
            w[lay.A[i]] = (A[i] / self.scales.a).ravel()
            w[lay.U[i]] = U[i] / uscale
        w[lay.T] = T / self.scales.T
        if self.terminal is not None:
            w[lay.S] = self.terminal.s_guess if S is None or np.size(S) == 0 else S
        return w
