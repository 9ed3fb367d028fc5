"""Static equilibrium under gravity and small-vibration modes about it.

About an equilibrium q* (q̇ = 0, holding torque τ* constant) the linearized equations are

    M(q*) δq̈ + K δq = 0,    K = ∂²V/∂q² (q*),

because the velocity-dependent terms of f vanish with their first derivatives at q̇ = 0.  The
natural frequencies solve the symmetric-definite generalized eigenproblem K φ = ω² M φ.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from ..core.errors import FlexarmError, ModelInputError
from ..core.validation import vector


@dataclass(frozen=True)
class Equilibrium:
    """A static equilibrium of the arm.

    Attributes
    ----------
    angles : ndarray (n_joints,)
        Joint angles (rad).
    q : ndarray (nq,)
        Coordinates: the joint angles and the elastic coordinates that balance gravity.
    x : ndarray (nx,)
        State [q; 0].
    tau : ndarray (n_joints,)
        Holding torques (N m) that keep the joints at ``angles``.
    """

    angles: np.ndarray
    q: np.ndarray
    x: np.ndarray
    tau: np.ndarray


@dataclass(frozen=True)
class ModalResult:
    """Natural frequencies and mode shapes about a configuration.

    Attributes
    ----------
    frequencies : ndarray
        Natural frequencies in rad/s, ascending, rigid (joint) modes excluded.  A negative value
        -sqrt(|λ|) marks an unstable direction (λ < 0), e.g. a link balanced upright.
    shapes : ndarray (nq, k)
        Mode shapes over all coordinates, mass-normalised (Φᵀ M Φ = I); joint entries are zero
        for clamped modes.
    q : ndarray (nq,)
        The configuration linearized about.
    clamped : bool
        Whether the joints were held fixed.
    """

    frequencies: np.ndarray
    shapes: np.ndarray
    q: np.ndarray
    clamped: bool

    @property
    def frequencies_hz(self):
        """Natural frequencies in Hz."""
        return self.frequencies / (2 * np.pi)


def _equilibrium_solver(model):
    cache = model.cache("model")
    solver = cache.get("equilibrium_rootfinder")
    if solver is None:
        elastic = model.elastic_indices
        z = ca.SX.sym("z", elastic.size)
        th = ca.SX.sym("theta", model.n_joints)
        q = model.compose(th, z)
        grad = model.potential_gradient(q)
        G = ca.Function("elastic_balance", [z, th], [grad[elastic]])
        solver = ca.rootfinder("static_equilibrium", "newton", G,
                               {"abstol": 1e-12, "max_iter": 50, "error_on_fail": False})
        cache["equilibrium_rootfinder"] = (solver, elastic)
        return solver, elastic
    return solver


def static_equilibrium(model, angles=None):
    """Static equilibrium at given joint angles under gravity.

    Solves ∂V/∂w = 0 for the elastic coordinates w with the joint angles held (a CasADi Newton
    rootfinder with the exact Jacobian), then reads the holding torques τ = ∂V/∂θ.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    angles : float or array_like, optional
        Joint angles (rad), one per joint; zeros by default.

    Returns
    -------
    Equilibrium
    """
    angles = np.zeros(model.n_joints) if angles is None else vector(
        angles, model.n_joints, "angles", broadcast=False)
    solver, elastic = _equilibrium_solver(model)
    z = np.array(solver(np.zeros(elastic.size), angles)).ravel()
    q = model.angles_to_q(angles)
    q[elastic] = z
    grad = np.array(model.potential_gradient(q)).ravel()
    scale = max(1.0, float(np.max(np.abs(grad[model.joint_indices]))))
    if not np.all(np.isfinite(z)) or np.max(np.abs(grad[elastic]), initial=0.0) > 1e-8 * scale:
        raise FlexarmError(f"no static equilibrium found at angles {angles.tolist()} rad: "
                           "the elastic links cannot carry the gravity load there")
    x = np.concatenate([q, np.zeros(model.nq)])
    return Equilibrium(angles=angles, q=q, x=x, tau=grad[model.joint_indices].copy())


def modal_analysis(model, clamped=False, angles=None, gravity=True):
    """Natural frequencies and mode shapes about a static configuration.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    clamped : bool, optional
        Hold every joint fixed (clamped-free links) instead of leaving the joints free
        (hub inertia only, no servo stiffness).  With free joints the ``n_joints`` joint
        modes — at zero frequency without gravity, pendulum-like with it — are excluded.
    angles : float or array_like, optional
        Joint angles of the configuration (rad); zeros by default.
    gravity : bool, optional
        If True (default) linearize about the static equilibrium under gravity (sag and
        gravity stiffness included).  If False, about the undeformed arm with elastic
        stiffness only, as in classical beam theory.

    Returns
    -------
    ModalResult
    """
    if gravity and model.arm.gravity > 0:
        q = static_equilibrium(model, angles).q
        use_gravity = True
    else:
        q = model.angles_to_q(np.zeros(model.n_joints) if angles is None else angles)
        use_gravity = False
    M, K_all, K_el = (np.array(m) for m in model.modal_matrices(q))
    K = K_all if use_gravity else K_el
    K = 0.5 * (K + K.T)
    M = 0.5 * (M + M.T)
    if clamped:
        idx = model.elastic_indices
    else:
        idx = np.arange(model.nq)
    check_mass_matrix(model, M[np.ix_(idx, idx)])
    lam, vec = scipy.linalg.eigh(K[np.ix_(idx, idx)], M[np.ix_(idx, idx)])
    if not clamped:
        # the joint modes are the n_joints eigenvalues nearest zero
        drop = np.argsort(np.abs(lam))[:model.n_joints]
        keep = np.setdiff1d(np.arange(lam.size), drop)
        lam, vec = lam[keep], vec[:, keep]
    shapes = np.zeros((model.nq, lam.size))
    shapes[idx, :] = vec  # eigh returns M-orthonormal vectors
    freqs = np.sign(lam) * np.sqrt(np.abs(lam))
    order = np.argsort(freqs)
    return ModalResult(frequencies=freqs[order], shapes=shapes[:, order], q=q, clamped=clamped)


def spinning_frequencies(model, rate, angles=None):
    """Natural frequencies of the elastic motion while joint 1 spins at a constant rate.

    Joint 1 turns at ``rate`` (prescribed, e.g. by a stiff servo); the other joints are locked
    at ``angles``.  The relative equilibrium w* of the elastic coordinates solves
    f_e(w*, q̇ = [Ω, 0, …]) = 0 (the elastic rows of M a + f with a = 0), and the frequencies
    are those of M_ee δẅ + (∂f_e/∂ẇ) δẇ + (∂f_e/∂w) δw = 0.  Without geometric stiffening
    the effective stiffness is K − Ω² M (centrifugal softening: ω² = ω₀² − Ω² for one link);
    with it, K + Ω² (A₁ − M), the Southwell form ω² ≈ ω₀² + (K_s − 1) Ω² for bending in the
    plane of rotation.

    Parameters
    ----------
    model : FlexibleArmModel
        A model of an arm without gravity (``arm.gravity == 0``).
    rate : float
        Spin rate Ω of joint 1 (rad/s).
    angles : array_like, optional
        Joint angles (the locked joints' angles matter; joint 1's does not).

    Returns
    -------
    ndarray
        Frequencies in rad/s, ascending by magnitude; an unstable (divergent) mode is reported
        as −|λ| where λ is its real growth rate.
    """
    if model.arm.gravity != 0:
        raise FlexarmError("spinning_frequencies needs an arm without gravity "
                           "(use arm.replace(gravity=0.0))")
    if not np.isfinite(rate):
        raise FlexarmError(f"rate = {rate!r}: must be a finite number (rad/s)")
    elastic = model.elastic_indices
    ne = elastic.size
    q0 = model.angles_to_q(np.zeros(model.n_joints) if angles is None else angles)
    dq0 = np.zeros(model.nq)
    dq0[model.joint_indices[0]] = rate
    z = ca.SX.sym("z", ne)
    dz = ca.SX.sym("dz", ne)
    q = ca.SX(ca.DM(q0))
    q[elastic] = z
    dq = ca.SX(ca.DM(dq0))
    dq[elastic] = dz
    x = ca.vertcat(q, dq)
    resid = model.implicit_dynamics(x, ca.DM.zeros(model.nq), ca.DM.zeros(model.n_joints))
    fe = resid[elastic]
    G = ca.Function("relative_equilibrium", [z], [ca.substitute(fe, dz, ca.DM.zeros(ne))])
    solver = ca.rootfinder("spin_eq", "newton", G, {"abstol": 1e-12, "error_on_fail": False})
    zs = np.array(solver(np.zeros(ne))).ravel()
    lin = ca.Function("lin", [z, dz], [ca.jacobian(fe, z), ca.jacobian(fe, dz)])
    K, C = (np.array(m) for m in lin(zs, np.zeros(ne)))
    qs = q0.copy()
    qs[elastic] = zs
    M = model.mass_at(qs)[np.ix_(elastic, elastic)]
    A = np.block([[np.zeros((ne, ne)), np.eye(ne)],
                  [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
    lam = np.linalg.eigvals(A)
    out = []
    for l in lam:
        if l.imag > 1e-9 * max(1.0, abs(l)):
            out.append(abs(l))
        elif abs(l.imag) <= 1e-9 * max(1.0, abs(l)) and l.real > 1e-9:
            out.append(-l.real)  # divergent direction
    out = np.array(out)
    return out[np.argsort(np.abs(out))]


def check_mass_matrix(model, M):
    """Raise a clear error when the mass matrix M is not positive definite.

    That happens only with the second-order foreshortening (``geometric_stiffening=True``)
    for a link without hub inertia under a large static sag (see :mod:`flexarm_ocp.model.lagrangian`).

    Parameters
    ----------
    model : FlexibleArmModel
    M : ndarray
        Mass matrix (or a principal block of it).

    Raises
    ------
    ModelInputError
    """
    try:
        np.linalg.cholesky(0.5 * (M + M.T))
    except np.linalg.LinAlgError:
        hint = ("with geometric_stiffening=True the foreshortening is kept to second order, "
                "which fails for a link without hub inertia under a large static sag; use "
                "geometric_stiffening='exact' (CLI: --stiffening exact)"
                if getattr(model, "geometric_stiffening", False)
                and not getattr(model, "exact_foreshortening", False)
                else "check the arm's masses and inertias")
        raise ModelInputError("the mass matrix at this configuration is not positive "
                              f"definite: {hint}") from None
