"""Static equilibrium under gravity and small-vibration modes about it.

About an equilibrium q* (q̇ = 0, holding torque τ* constant) the linearized equations are

    M(q*) δq̈ + K δq = 0,    K = ∂²V/∂q² (q*),

because the velocity-dependent terms of f vanish with their first derivatives at q̇ = 0.  The
natural frequencies solve the symmetric-definite generalized eigenproblem K φ = ω² M φ.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from ..core.errors import FlexarmError, FlexarmWarning, ModelInputError
from ..core.validation import not_allowed, vector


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

    @property
    def unstable(self):
        """int: How many listed modes are unstable (negative frequencies: the effective
        stiffness K_eff has that many negative eigenvalues in the listed directions)."""
        return int(np.count_nonzero(self.frequencies < 0))

    @property
    def note(self):
        """str: One line explaining the negative frequencies ("" when there are none)."""
        n = self.unstable
        if not n:
            return ""
        f = float(-self.frequencies_hz[0])
        return (f"configuration unstable: the effective stiffness K_eff = ∂²V/∂q² has {n} "
                f"negative eigenvalue{'s' * (n != 1)} ({n} negative frequenc"
                f"{'ies' if n != 1 else 'y'}); a negative frequency -f is no vibration but an "
                f"exponential divergence at rate 2πf (the fastest: -{f:.4g} Hz, e-folding time "
                f"{1 / (2 * np.pi * f):.3g} s)")


#: Newton's method for the static equilibrium: the most iterations per gravity load, the
#: backward error at which it stops, and the largest it accepts (when round-off stalls it)
NEWTON_ITERATIONS = 40
NEWTON_TOLERANCE = 1e-14
NEWTON_ACCEPT = 1e-9


def _balance(model):
    """(z, θ, λ) -> (r, H, r_g): the elastic rows r = ∂(V_e + λV_g)/∂w of the potential's
    gradient at q = [θ, z], their Jacobian H and the gravity part r_g = λ ∂V_g/∂w (built once)."""
    cache = model.cache("model")
    if "elastic_balance" not in cache:
        e = model.elastic_indices
        z, th, lam = ca.SX.sym("z", e.size), ca.SX.sym("theta", model.n_joints), ca.SX.sym("lam")
        energies = ca.Function("V", [model.q], [model.gravity_energy, model.elastic_energy])
        Vg, Ve = energies(model.compose(th, z))
        rg = lam * ca.gradient(Vg, z)
        r = ca.gradient(Ve, z) + rg
        cache["elastic_balance"] = ca.Function("elastic_balance", [z, th, lam],
                                               [r, ca.jacobian(r, z), rg])
    return cache["elastic_balance"]


def _newton(balance, z, angles, load, floor):
    """Newton's method on r(z) = 0 with symmetric diagonal scaling (the rows of a fine mesh's
    stiffness differ by (elements/L)² between deflections and slopes, and its condition number
    grows like elements⁴) and a backtracking line search on the scaled residual.

    Converged when the componentwise backward error ω = max_i |r_i| / (|H||z| + |r_g| + f₀)_i,
    the residual relative to the forces it balances (f₀ = ``floor``, a small force of the arm,
    keeps it meaningful where they vanish, e.g. a link pointing straight up), reaches
    :data:`NEWTON_TOLERANCE` or stops decreasing below :data:`NEWTON_ACCEPT` (round-off).
    Returns (z, ω, Newton steps, ok)."""
    def evaluate(z):
        r, H, rg = (np.array(v) for v in balance(z, angles, load))
        r, rg = r.ravel(), rg.ravel()
        scale = np.abs(H) @ np.abs(z) + np.abs(rg) + floor
        with np.errstate(divide="ignore", invalid="ignore"):
            omega = float(np.max(np.where(r == 0, 0.0, np.abs(r) / scale), initial=0.0))
        return r, H, omega if np.isfinite(omega) else np.inf

    r, H, omega = evaluate(z)
    best = (omega, z)
    stalled = steps = 0
    while steps < NEWTON_ITERATIONS:
        if omega <= NEWTON_TOLERANCE or stalled >= 3 or not np.isfinite(omega):
            break
        steps += 1
        d = np.abs(np.diag(H))
        d = 1.0 / np.sqrt(np.where(d > 0, d, 1.0))
        try:
            step = d * scipy.linalg.solve(d[:, None] * H * d[None, :], -d * r,
                                          check_finite=True)
        except (np.linalg.LinAlgError, ValueError):
            break
        merit = np.linalg.norm(d * r)
        t = 1.0
        while True:   # backtrack until the scaled residual decreases
            z_new = z + t * step
            r_new, H_new, omega_new = evaluate(z_new)
            if np.linalg.norm(d * r_new) < merit or t < 1 / 64:
                break
            t /= 2
        z, r, H, omega = z_new, r_new, H_new, omega_new
        stalled = stalled + 1 if omega > 0.5 * best[0] else 0
        if omega < best[0]:
            best = (omega, z)
    omega, z = best
    return z, omega, steps, omega <= NEWTON_ACCEPT


def static_equilibrium(model, angles=None):
    """Static equilibrium at given joint angles under gravity.

    Solves ∂V/∂w = 0 for the elastic coordinates w with the joint angles held, by Newton's
    method with the exact Hessian from the undeformed links (its first step is the linear
    static solution K⁻¹f), scaled and damped (:func:`_newton`); where that fails, by
    continuation in the gravity load (fractions of g, each solution the next start).  Then it
    reads the holding torques τ = ∂V/∂θ.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    angles : float or array_like, optional
        Joint angles (rad), one per joint; zeros by default.

    Returns
    -------
    Equilibrium

    Raises
    ------
    FlexarmError
        If Newton's method does not converge even with continuation, with its residual.
    """
    angles = np.zeros(model.n_joints) if angles is None else vector(
        angles, model.n_joints, "angles", broadcast=False)
    balance = _balance(model)
    arm = model.arm
    weight = arm.gravity * (sum(k.mass_per_length * k.length + k.hub_mass for k in arm.links)
                            + arm.payload.mass)
    floor = 1e-3 * weight + 1e-300   # a thousandth of the arm's weight (N, or N m)
    start = np.zeros(model.elastic_indices.size)
    z, omega, its, ok = _newton(balance, start, angles, 1.0, floor)
    done, step, total = 0.0, 0.5, its
    while not ok and step >= 1 / 64:   # continuation in the gravity load
        load = min(1.0, done + step)
        z_try, omega, its, ok_try = _newton(balance, start, angles, load, floor)
        total += its
        if ok_try:
            done, start, step = load, z_try, min(2 * step, 1.0 - load) or step
            z, ok = z_try, load == 1.0
        else:
            step /= 2
    if not ok:
        raise FlexarmError(
            f"no static equilibrium found at angles {angles.tolist()} rad: Newton's method did "
            f"not converge in {total} iterations (elastic force residual {omega:.2g} relative "
            f"to the forces it balances; with continuation in gravity it carried "
            f"{100 * done:.0f} % of the load): the links may sag or buckle too far at these "
            "angles")
    q = model.angles_to_q(angles)
    q[model.elastic_indices] = z
    grad = np.array(model.potential_gradient(q)).ravel()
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
        Its :attr:`~ModalResult.note` explains negative frequencies; they also raise a
        :class:`~flexarm_ocp.core.errors.FlexarmWarning` with that line.
    """
    clamped, gravity = _flag(clamped, "clamped"), _flag(gravity, "gravity")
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
    res = ModalResult(frequencies=freqs[order], shapes=shapes[:, order], q=q, clamped=clamped)
    if res.unstable:
        angles = np.round(q[model.joint_indices], 6).tolist()
        warnings.warn(f"{model.arm.name} at angles {angles} rad: {res.note}", FlexarmWarning,
                      stacklevel=3)
    return res


def modal_summary(model, res, count=6, gravity=True):
    """The figures of a modal analysis as a JSON-ready dict (the keys of ``flexarm modes --json``).

    Parameters
    ----------
    model : FlexibleArmModel
        The model analysed.
    res : ModalResult
        Its :func:`modal_analysis`.
    count : int, optional
        How many frequencies to list.
    gravity : bool, optional
        Whether gravity was asked for (reported as applied only where the arm has some).

    Returns
    -------
    dict
    """
    arm, k = model.arm, min(count, res.frequencies.size)
    return {"arm": arm.name, "elements": list(arm.n_elements), "clamped": bool(res.clamped),
            "stiffening": model.stiffening, "modes": model.modes,
            "angles_rad": [float(a) for a in res.q[model.joint_indices]],
            "gravity": bool(gravity and arm.gravity > 0),
            "frequencies_hz": [float(f) for f in res.frequencies_hz[:k]],
            "frequencies_rad_s": [float(f) for f in res.frequencies[:k]],
            "unstable": int(res.unstable), "note": res.note}


def _flag(value, what):
    """A yes/no argument: a bool (or numpy bool), else one clear error."""
    if not isinstance(value, (bool, np.bool_)):
        raise not_allowed(what, value, "must be True or False")
    return bool(value)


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
    rate = float(vector(rate, 1, "rate", needs="give one rate (rad/s)")[0])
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
