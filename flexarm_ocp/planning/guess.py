"""Initial guess and scaling of the flexible plan: the rigid plan plus its quasi-static deflection."""
from __future__ import annotations

import numpy as np

from .collocation import Scales
from .grid import collocation_matrices, mesh_fractions, mesh_times
from .sampling import plan_state
from .systems import quasi_static_fill


def flexible_guess(pm, rigid, req, T, warm_start=None, to_user=None):
    """Physical initial guess on the flexible collocation grid.

    Parameters
    ----------
    pm : FlexibleArmModel
        Planning model (modal coordinates).
    rigid : Outcome
        Rigid-arm plan on the same grid (N, d).
    req : Request
        The request.
    T : float
        Duration of the guess.
    warm_start : PlanResult, optional
        An earlier plan; when given its trajectory, mapped onto [0, T], is the guess: its own
        variables when it was solved on this grid in these coordinates, else its collocation
        polynomials resampled onto this grid.
    to_user : ndarray (nq_user, nq), optional
        Planning → user coordinates of ``pm``; needed when the warm start was planned with
        other planning coordinates (another mode count): its states are carried over through
        the user coordinates (least squares onto this basis).

    Returns
    -------
    guess : dict
        ``T, X, Xc, A, U`` (physical, planning coordinates).
    info : dict
        ``tip_ref``: size of the guess's tip deflection (for the tip objective).
    """
    nq = pm.nq
    c = collocation_matrices(req.degree, req.scheme)[0]
    tb, tc = mesh_times(T, mesh_fractions(req.intervals, req.mesh), c)
    if warm_start is not None and _same_grid(warm_start, req, nq, to_user):
        return _warm_same_grid(pm, warm_start, T)
    if warm_start is not None:
        return _warm_resampled(pm, warm_start, req, T, tb, tc, to_user)
    return _quasi_static_guess(pm, rigid, req, T, tb, tc)


def _warm_same_grid(pm, warm_start, T):
    """A warm start's own variables, for the same grid and coordinates, mapped onto [0, T]."""
    nq = pm.nq
    # the same grid and coordinates: take the solution's own variables (its accelerations
    # solve the dynamics; differentiated polynomials would not), mapped in time:
    # q(t) = q_w(s t) with s = T_w/T, so rates and the torque rate scale by s, accelerations
    # by s²
    sol, sc = warm_start.solver_outcome.sol, warm_start.duration / T
    X, Xc = sol["X"].copy(), sol["Xc"].copy()
    for Y in (X, Xc):
        Y[..., nq:2 * nq] *= sc
    guess = dict(T=T, X=X, Xc=Xc, A=sol["A"] * sc**2, U=sol["U"] * sc)
    return guess, {"tip_ref": _tip_size(pm, X)}


def _warm_resampled(pm, warm_start, req, T, tb, tc, to_user):
    """A warm start's collocation polynomials resampled onto this grid over [0, T] (through
    the user coordinates when its planning coordinates differ)."""
    N, d, nq = req.intervals, req.degree, pm.nq
    h = np.diff(tb)[:, None]
    Tw = warm_start.duration
    sc = Tw / T
    Xb, _ = plan_state(warm_start, tb * sc)
    Xcc, Ac = plan_state(warm_start, tc.ravel() * sc)
    nw = warm_start.planning_model.nq
    if nw != nq or (to_user is not None and not np.array_equal(warm_start.coordinate_map,
                                                                to_user)):
        P = np.linalg.pinv(to_user) @ warm_start.coordinate_map   # warm planning → this one
        Xb, Xcc = (np.hstack([X[:, :nw] @ P.T, X[:, nw:2 * nw] @ P.T, X[:, 2 * nw:]])
                   for X in (Xb, Xcc))
        Ac = Ac @ P.T
    Xb[:, nq:2 * nq] *= sc   # q(t) = q_w(s t): rates scale by s, accelerations by s²
    Xcc[:, nq:2 * nq] *= sc
    Ac = Ac * sc**2
    U = np.diff(Xb[:, 2 * nq:], axis=0) / h
    guess = dict(T=T, X=Xb, Xc=Xcc.reshape(N, d, -1), A=Ac.reshape(N, d, nq), U=U)
    return guess, {"tip_ref": _tip_size(pm, Xb)}


def _quasi_static_guess(pm, rigid, req, T, tb, tc):
    """The rigid plan with its quasi-static deflection and its torques (clipped to the limits)."""
    N, d, n, nq = req.intervals, req.degree, pm.n_joints, pm.nq
    h = np.diff(tb)[:, None]
    R = rigid.sol
    th_b, dth_b = R["X"][:, :n], R["X"][:, n:2 * n]
    th_c, dth_c = R["Xc"][:, :, :n].reshape(-1, n), R["Xc"][:, :, n:2 * n].reshape(-1, n)
    ath_c = R["A"].reshape(-1, n)
    # boundary accelerations: the interval's last point (exact for Radau's end points); at
    # t = 0 the arm starts at rest under its holding torque, so θ̈(0) = 0
    ath_b = np.vstack([np.zeros(n), R["A"][:, -1]])
    t_all = np.concatenate([tb, tc.ravel()])
    # Radau's last point of an interval is the next boundary: work on the distinct times
    t_u, first, back = np.unique(np.round(t_all, 12), return_index=True, return_inverse=True)
    th = np.vstack([th_b, th_c])[first]
    dth = np.vstack([dth_b, dth_c])[first]
    ath = np.vstack([ath_b, ath_c])[first]
    q, dq, a, _ = (v[back] for v in quasi_static_fill(pm, th, dth, ath, t_u))
    # torques: the rigid plan's (smooth, and exactly the holding torque at t = 0); the
    # inverse dynamics of the quasi-static guess would carry the noise of differentiating
    # the elastic coordinates twice
    tau = np.vstack([R["X"][:, 2 * n:], R["Xc"][:, :, 2 * n:].reshape(-1, n)])
    nb = N + 1
    X = np.hstack([q[:nb], dq[:nb], tau[:nb]])
    Xc = np.hstack([q[nb:], dq[nb:], tau[nb:]]).reshape(N, d, -1)
    A = a[nb:].reshape(N, d, nq)
    lim = req.torque_limit
    X[:, 2 * nq:] = np.clip(X[:, 2 * nq:], -lim, lim)
    Xc[:, :, 2 * nq:] = np.clip(Xc[:, :, 2 * nq:], -lim, lim)
    U = np.diff(X[:, 2 * nq:], axis=0) / h
    return dict(T=T, X=X, Xc=Xc, A=A, U=U), {"tip_ref": _tip_size(pm, q[:nb])}


def flexible_scales(pm, guess, req, T, eq_start):
    """Natural sizes of every variable and residual row, from the guess and the arm itself.

    Joint angles scale with the move, elastic (modal) coordinates with their quasi-static
    amplitude along the guess (floored at 1e-3 of the largest), rates and accelerations with
    the move's time scale, torques with the torque limits, and each residual row with
    Σ_j |M_ij| a_j + Σ_j |K_ij| q_j (+ the torque scale on joint rows) at the start
    (docs/formulation.md §F8, Scaling).

    Parameters
    ----------
    pm : FlexibleArmModel
        Planning model (modal coordinates).
    guess : dict
        Physical initial guess ``T, X, Xc, A, U`` of :func:`flexible_guess` (torque as a
        state: X (N + 1, 2 nq + n_joints), Xc (N, d, 2 nq + n_joints), A (N, d, nq)).
    req : Request
        The request (start and goal angles, torque limits).
    T : float
        Duration of the guess (s); sets the time scale ω = 2π/T and the duration scale.
    eq_start : Equilibrium
        Static equilibrium at the start angles (its ``q`` is included in the coordinate
        sizes and is where M and K are evaluated).

    Returns
    -------
    Scales
        Scales of q, q̇, a, τ, the torque rate u (4 τ̄/T), the residual rows and T.
    """
    nq, n = pm.nq, pm.n_joints
    j = pm.joint_indices
    el = pm.elastic_indices
    X, Xc, A = guess["X"], guess["Xc"], guess["A"]
    allq = np.vstack([X[:, :nq], Xc[:, :, :nq].reshape(-1, nq), eq_start.q[None]])
    alldq = np.vstack([X[:, nq:2 * nq], Xc[:, :, nq:2 * nq].reshape(-1, nq)])
    alla = A.reshape(-1, nq)
    dth = np.abs(req.goal - req.start)
    w = 2 * np.pi / T
    qs = np.max(np.abs(allq), axis=0)
    qs[j] = np.maximum(dth, 0.05)
    big = np.max(qs[el]) if el.size else 1.0
    qs[el] = np.maximum(qs[el], 1e-3 * big) + 1e-12
    dqs = np.maximum(np.max(np.abs(alldq), axis=0), qs * w)
    dqs[j] = np.maximum(2 * dth / T, 0.05)
    acs = np.maximum(np.max(np.abs(alla), axis=0), qs * w**2)
    acs[j] = np.maximum(6 * dth / T**2, 0.05)
    taus = np.max(np.abs(np.vstack([X[:, 2 * nq:], Xc[:, :, 2 * nq:].reshape(-1, n)])), axis=0)
    lim = req.torque_limit
    taus = np.where(np.isfinite(lim), lim, np.maximum(taus, 1e-3))
    M, K, _ = (np.array(m) for m in pm.modal_matrices(eq_start.q))
    res = np.abs(M) @ acs + np.abs(K) @ qs
    res[j] += taus
    return Scales(q=qs, dq=dqs, a=acs, tau=taus, u=4 * taus / T, residual=res, T=T)


def _same_grid(warm_start, req, nq, to_user):
    """Whether a warm start was solved on this collocation grid in these coordinates."""
    o, r = warm_start.solver_outcome, warm_start.request
    if o is None or r is None or warm_start.planning_model.nq != nq:
        return False
    if to_user is not None and not np.array_equal(warm_start.coordinate_map, to_user):
        return False
    return (r.intervals, r.degree, r.scheme) == (req.intervals, req.degree, req.scheme) \
        and np.array_equal(o.transcription.fractions, mesh_fractions(req.intervals, req.mesh)) \
        and o.sol["A"].shape[2] == nq


def _tip_size(pm, X):
    """Largest |tip deflection| over the rows of X (each starting with q)."""
    nq = pm.nq
    _, tip = pm.tip_samples(np.hstack([X[:, :nq], np.zeros((len(X), nq))]))
    return float(np.max(np.abs(tip)))
