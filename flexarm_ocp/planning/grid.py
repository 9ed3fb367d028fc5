"""The collocation grid's pieces: the points and their matrices, the mesh (each interval's share
of the duration) and its times, the Lagrange basis between the points."""
from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["collocation_matrices", "mesh_fractions", "mesh_times", "lagrange_weights"]


def collocation_matrices(degree, scheme):
    """Collocation points, derivative matrix, end weights and quadrature weights.

    Parameters
    ----------
    degree : int
        Number of collocation points d per interval.
    scheme : {"radau", "legendre"}
        Point family.

    Returns
    -------
    c : ndarray (d + 1,)
        Points, c[0] = 0.
    C : ndarray (d + 1, d + 1)
        C[j, r] = dL_j/dc at c_r.
    D : ndarray (d + 1,)
        L_j(1).
    W : ndarray (d,)
        Quadrature weights of the collocation points (exact to degree 2d − 2 for Radau).
    """
    c = np.concatenate([[0.0], ca.collocation_points(degree, scheme)])
    d = degree
    C = np.zeros((d + 1, d + 1))
    D = np.zeros(d + 1)
    for j in range(d + 1):
        p = np.poly1d([1.0])
        for r in range(d + 1):
            if r != j:
                p *= np.poly1d([1.0, -c[r]]) / (c[j] - c[r])
        D[j] = p(1.0)
        dp = np.polyder(p)
        C[j] = dp(c)
    W = np.zeros(d)
    for j in range(1, d + 1):
        p = np.poly1d([1.0])
        for r in range(1, d + 1):
            if r != j:
                p *= np.poly1d([1.0, -c[r]]) / (c[j] - c[r])
        P = np.polyint(p)
        W[j - 1] = P(1.0) - P(0.0)
    return c, C, D, W


def mesh_fractions(intervals, fractions=None):
    """Each interval's share of the duration: uniform, or a refined mesh's, checked.

    Parameters
    ----------
    intervals : int
        N.
    fractions : array_like (N,), optional
        Positive shares (normalised to sum 1); None: 1/N each.

    Returns
    -------
    ndarray (N,)
    """
    if fractions is None:
        return np.full(int(intervals), 1.0 / int(intervals))
    f = np.asarray(fractions, dtype=float).ravel()
    if f.size != intervals or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise ValueError(f"a mesh needs {intervals} positive interval fractions")
    return f / f.sum()


def mesh_times(T, fractions, c):
    """Interval boundaries and collocation times of a mesh over [0, T].

    Parameters
    ----------
    T : float
        Duration (s).
    fractions : ndarray (N,)
        Each interval's share of T (:func:`mesh_fractions`).
    c : ndarray (d + 1,)
        Collocation points with c[0] = 0 (:func:`collocation_matrices`).

    Returns
    -------
    tb : ndarray (N + 1,)
        Boundaries, tb[0] = 0 and tb[N] = T.
    tc : ndarray (N, d)
        Collocation times tb[k] + c_r h_k.
    """
    h = T * np.asarray(fractions, dtype=float)
    tb = np.concatenate([[0.0], np.cumsum(h)])
    tb[-1] = T
    return tb, tb[:-1, None] + h[:, None] * np.asarray(c)[None, 1:]


def lagrange_weights(c, tau):
    """Lagrange basis on the points ``c`` evaluated at ``tau``, with its derivatives.

    Parameters
    ----------
    c : ndarray (n,)
        Interpolation points (e.g. an interval's start and collocation points).
    tau : float
        Where to evaluate.

    Returns
    -------
    L, dL : ndarray (n,)
        Basis values and their derivatives with respect to tau.
    """
    n = c.size
    L = np.ones(n)
    dL = np.zeros(n)
    for j in range(n):
        others = [r for r in range(n) if r != j]
        terms = [(tau - c[r]) / (c[j] - c[r]) for r in others]
        L[j] = np.prod(terms)
        s = 0.0
        for m, r in enumerate(others):
            s += np.prod([t for k, t in enumerate(terms) if k != m]) / (c[j] - c[r])
        dL[j] = s
    return L, dL
