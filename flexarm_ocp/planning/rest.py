"""An instance's rest at the goal: its static equilibrium, the linearization there, the residual
energy of a final state and the tip vibration that follows (docs/formulation.md §F11)."""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla


@dataclass
class RestData:
    """An instance's static equilibrium at the goal and its linearization there (A: the
    state matrix of the free arm under the held torque, damping and joint friction included)."""

    q_eq: np.ndarray
    M: np.ndarray
    K: np.ndarray
    c: np.ndarray
    omega: np.ndarray
    phi: np.ndarray
    A: np.ndarray

    def tip_flexibility(self) -> float:
        """cᵀ K⁻¹ c over the elastic coordinates: static tip deflection per unit tip load.

        Returns
        -------
        float
        """
        e = np.abs(self.c) > 0
        Ke = self.K[np.ix_(e, e)]
        return float(self.c[e] @ np.linalg.solve(Ke, self.c[e]))

    def energy(self, q, dq) -> float:
        """Residual energy E of a state (J).

        Parameters
        ----------
        q, dq : ndarray (nq,)

        Returns
        -------
        float
        """
        d = q - self.q_eq
        return float(0.5 * d @ self.K @ d + 0.5 * dq @ self.M @ dq)

    def amplitude(self, q, dq) -> float:
        """Undamped peak bound of the tip vibration after the move: Σ_i |cᵀφ_i| A_i over the
        vibration modes, A_i = (ξ_i² + (ξ̇_i/ω_i)²)^½ with ξ = Φᵀ M Δq (m).

        Parameters
        ----------
        q, dq : ndarray (nq,)

        Returns
        -------
        float
        """
        xi, dxi = self.phi.T @ self.M @ (q - self.q_eq), self.phi.T @ self.M @ dq
        vib = self.omega > 1e-6 * max(np.max(self.omega, initial=0.0), 1e-300)
        A = np.hypot(xi[vib], dxi[vib] / self.omega[vib])
        return float(np.sum(np.abs(self.c @ self.phi[:, vib]) * A))

    def peak_after(self, q, dq, hold, dt=1e-3) -> float:
        """Peak |w(t) − w*| of the linearized free response over ``hold`` seconds after the
        move (what the replay measures; a joint still turning at the end is slowed by joint
        friction, which loads the link — the undamped modal bound misses that).

        Parameters
        ----------
        q, dq : ndarray (nq,)
            State at the end of the move.
        hold : float
            Seconds after the move.
        dt : float, optional
            Sampling step (s).

        Returns
        -------
        float
        """
        nq = q.size
        x = np.concatenate([q - self.q_eq, dq])
        step = sla.expm(self.A * dt)
        peak = abs(self.c @ x[:nq])
        for _ in range(int(np.ceil(hold / dt))):
            x = step @ x
            peak = max(peak, abs(self.c @ x[:nq]))
        return float(peak)


def rest_data(pm, goal):
    """:class:`RestData` of a planning model at the goal angles.

    Parameters
    ----------
    pm : FlexibleArmModel
        An instance's planning model (modal coordinates).
    goal : ndarray (n_joints,)
        Goal angles (rad).

    Returns
    -------
    RestData
    """
    eq = pm.static_equilibrium(goal)
    q, dq = ca.SX.sym("q", pm.nq), ca.SX.sym("dq", pm.nq)
    z = ca.DM.zeros(pm.nq)
    r = pm.implicit_dynamics(ca.vertcat(q, dq), z, ca.DM(eq.tau))
    jac = ca.Function("KD", [q, dq], [ca.jacobian(r, q), ca.jacobian(r, dq)])
    K_full, D = (np.array(v) for v in jac(eq.q, z))
    K = 0.5 * (K_full + K_full.T)
    lam, V = np.linalg.eigh(K)
    K = (V * np.maximum(lam, 0.0)) @ V.T        # positive semidefinite part
    M = np.asarray(pm.mass_at(eq.q))
    defl = pm.tip(ca.vertcat(q, z))[2]           # the tip's elastic deflection at rest
    c = np.array(ca.Function("c", [q], [ca.gradient(defl, q)])(eq.q)).ravel()
    w2, phi = sla.eigh(K, M)                    # M-normalised: Φᵀ M Φ = I
    n = pm.nq
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K_full, -Minv @ D]])
    return RestData(q_eq=np.asarray(eq.q, float), M=M, K=K, c=c,
                    omega=np.sqrt(np.maximum(w2, 0.0)), phi=phi, A=A)
