"""Sampling a plan between its knots: the collocation polynomials of a solved plan, linear
interpolation of a move given by its profile (e.g. a shaped move)."""
from __future__ import annotations

import numpy as np

from .grid import lagrange_weights


def plan_state(plan, times):
    """Planning-coordinate state (q, q̇, τ) and acceleration of a plan at arbitrary times.

    Parameters
    ----------
    plan : PlanResult
        A solved plan (its collocation solution) or a move built from a profile (its knots,
        in the user's coordinates; accelerations by differencing the rates).
    times : array_like
        Times (s), clipped to [0, T].

    Returns
    -------
    X : ndarray (len(times), 2 nq + n_joints)
    A : ndarray (len(times), nq)
    """
    T = plan.duration
    times = np.clip(np.atleast_1d(np.asarray(times, float)), 0.0, T)
    nq = plan.planning_model.nq
    if plan.solver_outcome is None:                  # a profile: linear between its knots
        knots = np.hstack([plan.x, plan.tau])
        X = np.column_stack([np.interp(times, plan.t, col) for col in knots.T])
        acc = np.gradient(plan.x[:, nq:2 * nq], plan.t, axis=0)
        A = np.column_stack([np.interp(times, plan.t, col) for col in acc.T])
        return X, A
    sol = plan.solver_outcome.sol
    return collocation_state(sol, plan.t_knots, plan.collocation_points, times)


def collocation_state(sol, t_knots, c, times):
    """States and accelerations of a collocation solution at any times of [0, T].

    Parameters
    ----------
    sol : dict
        ``X`` (N + 1, nx) and ``Xc`` (N, d, nx) with x = (q, q̇, τ), physical.
    t_knots : ndarray (N + 1,)
        The interval boundaries (any mesh).
    c : ndarray (d + 1,)
        Collocation points, c[0] = 0.
    times : ndarray
        Times, within [0, T].

    Returns
    -------
    X : ndarray (len(times), nx)
    A : ndarray (len(times), nq)
        The derivative of the q̇ polynomial.
    """
    N = sol["X"].shape[0] - 1
    nq = sol["Xc"].shape[2] // 2 if "A" not in sol else sol["A"].shape[2]
    ks = np.clip(np.searchsorted(t_knots, times, side="right") - 1, 0, N - 1)
    Xs, As = [], []
    for t, k in zip(times, ks):
        h = t_knots[k + 1] - t_knots[k]
        L, dL = lagrange_weights(c, (t - t_knots[k]) / h)
        pts = np.vstack([sol["X"][k], sol["Xc"][k]])
        Xs.append(L @ pts)
        As.append((dL @ pts)[nq:2 * nq] / h)
    return np.array(Xs), np.array(As)
