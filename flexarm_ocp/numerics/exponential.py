"""The matrix functions of exponential integrators (docs/formulation.md §F12, Exponential
prediction): for a square L and a step h,

    E = e^{hL},   Ψ1 = ∫_0^h e^{sL} ds = h φ1(hL),   Ψ2 = ∫_0^h (h − s) e^{sL} ds = h² φ2(hL),

by scaling and squaring: h is halved s times until ‖(h/2^s) L‖₁ ≤ 1/2, the three are summed
from their Taylor series there, and doubled back with

    E(2t) = E(t)²,   Ψ1(2t) = Ψ1(t) + E(t) Ψ1(t),   Ψ2(2t) = t Ψ1(t) + Ψ2(t) + E(t) Ψ2(t)

(the doubling of Ψ2 splits its integral at t).  L is first balanced, D⁻¹ L D with D diagonal
in powers of 2 (LAPACK's gebal, exact in floating point): a flexible arm's Jacobian mixes
modal amplitudes and rates whose scales differ by 10⁵, so that ‖hL‖₁ is 10⁵ times its
spectral radius and would need 17 more halvings than the balanced matrix.  On the small
matrices of a prediction model (16 × 16) this is about 0.1 ms, against 1 ms for scipy's
``expm`` of the 3n × 3n block matrix whose first block row holds the same three.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg

__all__ = ["phi_functions"]

#: Taylor terms summed at ‖tL‖₁ ≤ 1/2: the first neglected term of φ2, A^13/15!, is below 1e-16
TERMS = 13


def phi_functions(L, h, balancing=None):
    """E = e^{hL}, Ψ1 = h φ1(hL) and Ψ2 = h² φ2(hL) of a square matrix.

    Parameters
    ----------
    L : ndarray (n, n)
        The matrix (e.g. the Jacobian of a vector field).
    h : float
        The step (> 0).
    balancing : ndarray (n,), optional
        The diagonal D of the balancing, if already computed
        (``scipy.linalg.matrix_balance(L, permute=False, separate=True)[1][0]``).

    Returns
    -------
    E, Psi1, Psi2 : ndarray (n, n)
        The exponential and the two integrals of the module docstring; for L = 0 they are
        I, h I and h²/2 I.
    """
    L = np.asarray(L, dtype=float)
    n = L.shape[0]
    if balancing is None:
        L, (d, _) = scipy.linalg.matrix_balance(L, permute=False, separate=True)
    else:
        d = np.asarray(balancing, dtype=float)
        L = L * (d[None, :] / d[:, None])              # D⁻¹ L D
    norm = float(np.abs(L).sum(axis=0).max()) * h
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    t = h / 2.0**s
    A = t * L
    # φ2(A) = Σ A^k/(k+2)! by Horner; φ1 = I + A φ2 and e^A = I + A φ1 (‖A‖₁ ≤ 1/2)
    eye = np.eye(n)
    p2 = eye / math.factorial(TERMS + 2)
    for k in range(TERMS - 1, -1, -1):
        p2 = A @ p2 + eye / math.factorial(k + 2)
    p1 = eye + A @ p2
    E, P1, P2 = eye + A @ p1, t * p1, t * t * p2
    for _ in range(s):
        P2 = t * P1 + P2 + E @ P2
        P1 = P1 + E @ P1
        E = E @ E
        t *= 2.0
    back = d[:, None] / d[None, :]                   # D X D⁻¹
    return E * back, P1 * back, P2 * back
