"""Cubic Hermite Euler-Bernoulli beam elements and link-level assembly (numeric, numpy).

A link of length L is split into n equal elements of length l = L/n.  The transverse deflection
of element j is y(x) = sum_k phi_k(x) u_k with the cubic Hermite shape functions (DESIGN §1)

    phi_1 = 1 - 3x²/l² + 2x³/l³,  phi_2 = x - 2x²/l + x³/l²,
    phi_3 = 3x²/l² - 2x³/l³,      phi_4 = -x²/l + x³/l²,

and nodal coordinates (deflection, slope).  The link is clamped at its own base, so the first
node's two coordinates are removed and the link has 2n free coordinates
(w_2, w'_2, …, w_tip, w'_tip).

Every integral the model needs is a polynomial in x, so Gauss-Legendre quadrature with enough
points gives it exactly; this module precomputes those integrals once, numerically, and the
symbolic model (``model.py``) only forms quadratic forms with them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# 5 Gauss points integrate polynomials up to degree 9 exactly; the highest degree used here is
# (x * phi)^2 -> degree 8 and phi''^2 -> degree 2.
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(5)


def shape_functions(x, l):
    """Cubic Hermite shape functions and their first two derivatives.

    Parameters
    ----------
    x : array_like
        Local abscissae in [0, l].
    l : float
        Element length.

    Returns
    -------
    phi, dphi, ddphi : ndarray, shape (len(x), 4)
        phi_k(x), dphi_k/dx and d²phi_k/dx² for k = 1..4.
    """
    x = np.atleast_1d(np.asarray(x, dtype=float))
    s = x / l
    phi = np.stack([1 - 3 * s**2 + 2 * s**3,
                    l * (s - 2 * s**2 + s**3),
                    3 * s**2 - 2 * s**3,
                    l * (-s**2 + s**3)], axis=1)
    dphi = np.stack([(-6 * s + 6 * s**2) / l,
                     1 - 4 * s + 3 * s**2,
                     (6 * s - 6 * s**2) / l,
                     -2 * s + 3 * s**2], axis=1)
    ddphi = np.stack([(-6 + 12 * s) / l**2,
                      (-4 + 6 * s) / l,
                      (6 - 12 * s) / l**2,
                      (-2 + 6 * s) / l], axis=1)
    return phi, dphi, ddphi


def _gauss(l):
    """Gauss-Legendre points and weights mapped onto [0, l]."""
    return 0.5 * l * (_GAUSS_X + 1.0), 0.5 * l * _GAUSS_W


def element_mass(l):
    """Consistent mass matrix ∫ phi phiᵀ dx of one element (per unit mass per length).

    Parameters
    ----------
    l : float
        Element length.

    Returns
    -------
    ndarray, shape (4, 4)
        Equals l/420 [[156, 22l, 54, -13l], [22l, 4l², 13l, -3l²], …] (exact quadrature).
    """
    xg, wg = _gauss(l)
    phi, _, _ = shape_functions(xg, l)
    return (phi * wg[:, None]).T @ phi


def element_stiffness(l):
    """Bending stiffness matrix ∫ phi'' phi''ᵀ dx of one element (per unit EI).

    Parameters
    ----------
    l : float
        Element length.

    Returns
    -------
    ndarray, shape (4, 4)
        Equals 1/l³ [[12, 6l, -12, 6l], [6l, 4l², -6l, 2l²], …].
    """
    xg, wg = _gauss(l)
    _, _, dd = shape_functions(xg, l)
    return (dd * wg[:, None]).T @ dd


def element_geometric(l):
    """Geometric stiffness matrix ∫ phi' phi'ᵀ dx of one element.

    Parameters
    ----------
    l : float
        Element length.

    Returns
    -------
    ndarray, shape (4, 4)
        Equals 1/(30 l) [[36, 3l, -36, 3l], [3l, 4l², -3l, -l²], …].
    """
    xg, wg = _gauss(l)
    _, d, _ = shape_functions(xg, l)
    return (d * wg[:, None]).T @ d


@dataclass(frozen=True)
class LinkMatrices:
    """Precomputed integrals of one clamped link, in its free coordinates w (length 2n).

    With X the abscissa along the undeformed link, w(X) = N(X) w the deflection, and rho the
    mass per length:

    Attributes
    ----------
    length, rho, n_elements : float, float, int
        Link data.
    mass : float
        rho L.
    first_moment : float
        rho ∫ X dX = rho L²/2.
    second_moment : float
        rho ∫ X² dX = rho L³/3 (rotary inertia of the undeformed link about its base).
    a : ndarray (2n,)
        rho ∫ N dX, so that rho ∫ w dX = a·w.
    b : ndarray (2n,)
        rho ∫ X N dX, so that rho ∫ X w dX = b·w.
    M : ndarray (2n, 2n)
        rho ∫ Nᵀ N dX, the consistent mass matrix.
    K : ndarray (2n, 2n)
        EI ∫ N''ᵀ N'' dX, the bending stiffness matrix.
    G : ndarray (2n, 2n)
        ∫ N'ᵀ N' dX, the geometric stiffness matrix (unit axial force).
    """

    length: float
    rho: float
    EI: float
    n_elements: int
    mass: float
    first_moment: float
    second_moment: float
    a: np.ndarray
    b: np.ndarray
    M: np.ndarray
    K: np.ndarray
    G: np.ndarray

    @property
    def n_dof(self) -> int:
        """Number of free nodal coordinates, 2 n."""
        return 2 * self.n_elements

    def element_dofs(self, j):
        """Indices into w of element j's four nodal coordinates (-1 for the clamped base node).

        Parameters
        ----------
        j : int
            Element index, 0-based from the base.

        Returns
        -------
        ndarray of int, shape (4,)
        """
        return np.arange(2 * j - 2, 2 * j + 2)

    def interpolation(self, X):
        """Matrices mapping w to the deflection and slope at abscissae X.

        Parameters
        ----------
        X : array_like
            Abscissae along the undeformed link, in [0, L].

        Returns
        -------
        N, dN : ndarray, shape (len(X), 2n)
            w(X) = N @ w and w'(X) = dN @ w.
        """
        X = np.clip(np.atleast_1d(np.asarray(X, dtype=float)), 0.0, self.length)
        l = self.length / self.n_elements
        j = np.minimum((X / l).astype(int), self.n_elements - 1)
        phi, dphi, _ = shape_functions(X - j * l, l)
        N = np.zeros((X.size, self.n_dof))
        dN = np.zeros((X.size, self.n_dof))
        for p in range(X.size):
            dofs = self.element_dofs(j[p])
            keep = dofs >= 0
            N[p, dofs[keep]] = phi[p, keep]
            dN[p, dofs[keep]] = dphi[p, keep]
        return N, dN


def link_matrices(length, rho, EI, n_elements):
    """Assemble the integrals of one link clamped at its base.

    Parameters
    ----------
    length : float
        Link length L (m).
    rho : float
        Mass per length (kg/m).
    EI : float
        Bending stiffness (N m²).
    n_elements : int
        Number of equal Hermite elements, >= 1.

    Returns
    -------
    LinkMatrices
    """
    n = int(n_elements)
    l = length / n
    nd = 2 * (n + 1)  # all nodal coordinates before clamping
    a = np.zeros(nd)
    b = np.zeros(nd)
    M = np.zeros((nd, nd))
    K = np.zeros((nd, nd))
    G = np.zeros((nd, nd))
    xg, wg = _gauss(l)
    phi, _, _ = shape_functions(xg, l)
    a_e = wg @ phi
    xphi_e = (wg * xg) @ phi
    Me, Ke, Ge = element_mass(l), element_stiffness(l), element_geometric(l)
    for j in range(n):
        s = slice(2 * j, 2 * j + 4)
        a[s] += a_e
        b[s] += xphi_e + j * l * a_e  # ∫ (x0 + x) phi dx with x0 = j l
        M[s, s] += Me
        K[s, s] += Ke
        G[s, s] += Ge
    keep = slice(2, nd)  # clamp u_1 = u_2 = 0
    return LinkMatrices(length=float(length), rho=float(rho), EI=float(EI), n_elements=n,
                        mass=rho * length, first_moment=rho * length**2 / 2,
                        second_moment=rho * length**3 / 3,
                        a=rho * a[keep], b=rho * b[keep], M=rho * M[keep, keep],
                        K=EI * K[keep, keep], G=G[keep, keep])
