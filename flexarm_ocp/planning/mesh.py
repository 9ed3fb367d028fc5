"""Mesh refinement of the collocation grid: each interval's error, and where to split.

The estimate (docs/formulation.md §F8, Mesh refinement) is that of the ph methods of
Patterson, Hager and Rao (GPOPS-II): compare each interval's collocation polynomial X(t) with
the dynamics integrated on more points.  Here the dynamics are integrated from the interval's
start state X(t_k) with the interval's own torque τ(t) = τ_k + u_k (t − t_k), by classical RK4
with substeps that resolve the planning model's highest frequency (ω h_sub ≤ 0.3), and the
two are compared at d + 2 Gauss–Legendre points and the interval's end.  (Integrating the
dynamics along the polynomial itself, the quadrature form of the ph estimate, underestimated
the error 3–40× on intervals where a planned mode has ω h near π: the difference between the
two trajectories feeds back through such a mode within the interval.)

A state error moves the arm's tip by a length: an error (δq_m, δq̇_m) of a clamped mode of
frequency ω_m starts a free vibration of tip amplitude at most |φ_m(L)| (|δq_m| + |δq̇_m|/ω_m)
(the planning model's modes have unit modal mass), and a joint-angle error δθ_j moves it by
R_j |δθ_j| (R_j: the reach beyond joint j).  Each interval's error is the largest sum of these
over its test points, in metres — the units of the residual vibration.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .grid import lagrange_weights, mesh_times
from .systems import tip_deflection_rows

__all__ = ["MeshError", "acceleration_function", "amplitude_weights", "interval_errors",
           "refined_fractions", "MAX_SPLIT"]

#: most subintervals an interval is split into in one round
MAX_SPLIT = 4
#: the split aims at tolerance / SAFETY, as the order estimate is only asymptotic
SAFETY = 1.5
#: the re-integration's substeps keep ω_max h_sub below this (RK4's phase error per substep
#: is then about 0.3⁵/120 ≈ 2e-5 of the amplitude)
SUBSTEP_PHASE = 0.3


@dataclass(frozen=True)
class MeshError:
    """The discretisation error of a solved plan, interval by interval.

    Attributes
    ----------
    per_interval : ndarray (N,)
        Each interval's local error as a tip length (m).
    largest : float
        The largest of them (m), what the refinement bounds.
    tolerance : float
        The bound asked for (m).
    """

    per_interval: np.ndarray
    largest: float
    tolerance: float

    @property
    def met(self):
        """Whether every interval is within the tolerance."""
        return bool(self.largest <= self.tolerance)


def acceleration_function(system):
    """The accelerations of an implicit second-order system, a = M(q)⁻¹ (B τ − f(q, q̇)).

    Parameters
    ----------
    system : System
        Its ``residual(q, q̇, a, τ) = M a + f − B τ`` is linear in a.

    Returns
    -------
    casadi.Function
        (q, q̇, τ) → a.
    """
    nq, nu = system.nq, system.nu
    q, dq, a, tau = (ca.SX.sym(n, k) for n, k in (("q", nq), ("dq", nq), ("a", nq),
                                                   ("tau", nu)))
    r = system.residual(q, dq, a, tau)
    M = ca.jacobian(r, a)
    r0 = ca.substitute(r, a, ca.DM.zeros(nq))
    return ca.Function("accelerations", [q, dq, tau], [-ca.solve(M, r0)])


def amplitude_weights(pm):
    """What a unit error of each state entry (q, q̇) moves the tip by, per entry.

    Parameters
    ----------
    pm : FlexibleArmModel
        The planning model (modal coordinates, unit modal mass).

    Returns
    -------
    wq, wv : ndarray (nq,)
        Elastic coordinate m: |φ_m(L)| and |φ_m(L)|/ω_m; joint j: the reach beyond it (m/rad)
        and 0 (a rate error is carried into the angles by the next intervals' own errors).
    """
    nq = pm.nq
    wq, wv = np.zeros(nq), np.zeros(nq)
    rows, _, _ = tip_deflection_rows(pm, np.full(len(pm.arm.links), np.inf))
    phi = np.zeros(nq) if rows is None else np.max(np.abs(rows), axis=0)
    for sl, lm in zip(pm.elastic_slices, pm.links):
        omega = np.sqrt(np.maximum(np.diag(lm.K), 0.0))
        idx = np.arange(nq)[sl]
        wq[idx] = phi[idx]
        wv[idx] = phi[idx] / np.maximum(omega, 1e-9)
    lengths = [link.length for link in pm.arm.links]
    for i, j in enumerate(pm.joint_indices):
        wq[j] = sum(lengths[i:])
    return wq, wv


def interval_errors(tr, sol, accelerations, weights, omega_max):
    """Each interval's discretisation error as a tip length (module docstring).

    Parameters
    ----------
    tr : Transcription
        The solved transcription (torque as a state).
    sol : dict
        Its physical solution (:meth:`Transcription.unpack`).
    accelerations : casadi.Function
        (q, q̇, τ) → a of the planning model (:func:`acceleration_function`).
    weights : (ndarray, ndarray)
        :func:`amplitude_weights` of the planning model.
    omega_max : float
        The planning model's highest frequency (rad/s): the substeps of the re-integration
        resolve it (ω h_sub ≤ :data:`SUBSTEP_PHASE`).

    Returns
    -------
    ndarray (N,)
        Metres.
    """
    N, d = tr.settings.intervals, tr.settings.degree
    nq = tr.system.nq
    x, _ = np.polynomial.legendre.leggauss(d + 2)
    s = np.concatenate([(x + 1) / 2, [1.0]])          # test points, then the interval's end
    L = np.array([lagrange_weights(tr.c, si)[0] for si in s])       # (d + 3, d + 1)
    tb, h = _interval_lengths(tr, sol["T"])
    pts = np.concatenate([sol["X"][:-1, None, :], sol["Xc"]], axis=1)   # (N, d + 1, nxs)
    Xs = np.einsum("lj,kjn->kln", L, pts)                           # (N, d + 3, nxs)
    steps = max(2, int(np.ceil(omega_max * h.max() / SUBSTEP_PHASE)))
    march = _substeps(accelerations, nq, sol["X"].shape[1] - 2 * nq, s, steps).map(N)
    X0 = sol["X"][:-1]
    ref = np.array(march(X0[:, :2 * nq].T, X0[:, 2 * nq:].T, sol["U"].T, h[None, :]))
    ref = ref.T.reshape(N, s.size, 2 * nq)
    err = np.abs(ref - Xs[:, :, :2 * nq])                          # (N, d + 3, 2 nq)
    wq, wv = weights
    return np.max(err[:, :, :nq] @ wq + err[:, :, nq:] @ wv, axis=1)


def _substeps(accelerations, nq, nu, s, steps):
    """(x0, τ0, u, h) → the states at the fractions ``s`` of [0, h]: classical RK4 on
    (q, q̇) with τ(t) = τ0 + u t, ``steps`` substeps between consecutive fractions."""
    x0, tau0, u, h = (ca.SX.sym(n, k) for n, k in (("x0", 2 * nq), ("tau0", nu), ("u", nu),
                                                   ("h", 1)))

    def f(x, t):
        return ca.vertcat(x[nq:], accelerations(x[:nq], x[nq:], tau0 + u * t))

    x, t, out, prev = x0, 0, [], 0.0
    for si in s:
        dt = (si - prev) * h / steps
        for _ in range(steps):
            k1 = f(x, t)
            k2 = f(x + dt / 2 * k1, t + dt / 2)
            k3 = f(x + dt / 2 * k2, t + dt / 2)
            k4 = f(x + dt * k3, t + dt)
            x, t = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + dt
        out.append(x)
        prev = si
    return ca.Function("substeps", [x0, tau0, u, h], [ca.vertcat(*out)])


def refined_fractions(fractions, errors, tolerance, degree):
    """The next mesh: every interval whose error exceeds the tolerance split into equal parts.

    The local error of collocation with d points is of order h^{d+1} inside the interval,
    so an interval of error e split into n parts leaves about e/n^{d+1} in each:
    n = ⌈(S e / tolerance)^{1/(d+1)}⌉ with the safety factor S = :data:`SAFETY` (so that one
    round usually suffices), between 2 and :data:`MAX_SPLIT`.

    Parameters
    ----------
    fractions : ndarray (N,)
        The mesh (each interval's share of T).
    errors : ndarray (N,)
        :func:`interval_errors` (m).
    tolerance : float
        The bound on each interval's error (m).
    degree : int
        Collocation points per interval d.

    Returns
    -------
    ndarray
        The new fractions (unchanged when no interval exceeds the tolerance).
    """
    out = []
    for f, e in zip(np.asarray(fractions, float), errors):
        if e <= tolerance:
            out.append([f])
            continue
        n = int(np.clip(np.ceil((SAFETY * e / tolerance) ** (1.0 / (degree + 1))), 2,
                        MAX_SPLIT))
        out.append([f / n] * n)
    return np.concatenate(out)


def _interval_lengths(tr, T):
    """Boundaries and lengths of the transcription's intervals for duration T."""
    tb, _ = mesh_times(T, tr.fractions, tr.c)
    return tb, np.diff(tb)
