"""Cubic Hermite Euler-Bernoulli beam elements and link-level assembly (numeric, numpy).

A link of length L is split into n equal elements of length l = L/n.  The transverse deflection
of element j is y(x) = sum_k phi_k(x) u_k with the cubic Hermite shape functions (docs/formulation.md §F1)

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

from dataclasses import dataclass, replace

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


def element_foreshortening_quadrature(l, points=6):
    """Quadrature data for the exact foreshortening terms of one element.

    Inside element e the foreshortening is s(x) = s_e + ½ w_eᵀ G(x) w_e with s_e its value at
    the element's start and G(x) = ∫₀ˣ φ'φ'ᵀ dξ (local, 4×4); s is a polynomial of degree 5 in
    x, so ``points`` = 6 Gauss points integrate ∫ρ s², ∫ρ ṡ² (degree 10) and ∫ρ (w ṡ − s ẇ)
    (degree 8) exactly.

    Parameters
    ----------
    l : float
        Element length.
    points : int, optional
        Number of Gauss points.

    Returns
    -------
    x, weights : ndarray (points,)
        Gauss abscissae on [0, l] and weights.
    phi : ndarray (points, 4)
        Shape functions at the points.
    G : ndarray (points, 4, 4)
        G(x) at the points.
    """
    gx, gw = np.polynomial.legendre.leggauss(points)
    x, w = 0.5 * l * (gx + 1.0), 0.5 * l * gw
    phi, _, _ = shape_functions(x, l)
    G = np.zeros((points, 4, 4))
    for p, xp in enumerate(x):
        xi, wi = _gauss(xp)  # φ'φ'ᵀ has degree 4: exact with 5 points
        _, d, _ = shape_functions(xi, l)
        G[p] = (d * wi[:, None]).T @ d
    return x, w, phi, G


def _drop_roundoff(A, rel=1e-9):
    """Zero the entries of a congruence-transformed matrix that are round-off.

    In a basis of modes orthogonal in M and K, ΦᵀMΦ and ΦᵀKΦ are diagonal in exact arithmetic;
    computed, their off-diagonal entries are ~1e-11·sqrt(A_ii A_jj) or smaller, while genuine
    couplings (the foreshortening matrices, a tip-loaded link's own mass) are above 0.1 of that
    scale.  Dropping the round-off keeps the symbolic expressions sparse, so the planner's KKT
    systems stay sparse (measured on the seed arm, 8 elements: 289 → 49 structural entries in
    ∂r/∂a).
    """
    A = np.array(A, dtype=float)
    d = np.sqrt(np.abs(np.diag(A)))
    A[np.abs(A) <= rel * np.outer(d, d)] = 0.0
    return A


@dataclass(frozen=True)
class LinkMatrices:
    """Precomputed integrals of one clamped link, in its coordinates w.

    The coordinates are the 2n free nodal values, or — after :meth:`with_basis` — amplitudes
    η of a reduced basis Φ with nodal values ``basis @ η``.  With X the abscissa along the
    undeformed link, w(X) = N(X) w the deflection, rho the mass per length and
    G(X) = ∫₀ˣ N'ᵀ N' dξ (so the foreshortening is s(X) = ½ wᵀ G(X) w):

    Attributes
    ----------
    length, rho, EI, n_elements : float, float, float, int
        Link data.
    mass : float
        rho L.
    first_moment : float
        rho ∫ X dX = rho L²/2.
    second_moment : float
        rho ∫ X² dX = rho L³/3 (rotary inertia of the undeformed link about its base).
    a : ndarray (k,)
        rho ∫ N dX, so that rho ∫ w dX = a·w.
    b : ndarray (k,)
        rho ∫ X N dX, so that rho ∫ X w dX = b·w.
    M : ndarray (k, k)
        rho ∫ Nᵀ N dX, the consistent mass matrix.
    K : ndarray (k, k)
        EI ∫ N''ᵀ N'' dX, the bending stiffness matrix.
    G : ndarray (k, k)
        G(L) = ∫ N'ᵀ N' dX: s(L) = ½ wᵀ G w is the foreshortening of the tip.
    A0 : ndarray (k, k)
        rho ∫ G(X) dX = rho ∫ (L - X) N'ᵀ N' dX, so rho ∫ s dX = ½ wᵀ A0 w.
    A1 : ndarray (k, k)
        rho ∫ X G(X) dX = rho ∫ (L² - X²)/2 N'ᵀ N' dX, so rho ∫ X s dX = ½ wᵀ A1 w; the
        centrifugal-tension (Southwell) matrix.
    basis : ndarray (2n, k)
        Nodal values of each coordinate (identity for the full model).
    tip_w, tip_slope : ndarray (k,)
        w(L) = tip_w·w and w'(L) = tip_slope·w.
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
    A0: np.ndarray
    A1: np.ndarray
    basis: np.ndarray
    tip_w: np.ndarray
    tip_slope: np.ndarray

    @property
    def n_dof(self) -> int:
        """Number of coordinates of the link (2 n nodal values, or k modes)."""
        return self.basis.shape[1]

    @property
    def reduced(self) -> bool:
        """True when the coordinates are amplitudes of a reduced basis."""
        return self.basis.shape[1] != self.basis.shape[0] or not np.array_equal(
            self.basis, np.eye(self.basis.shape[0]))

    def with_basis(self, phi):
        """The same link in coordinates η with nodal values ``phi @ η``.

        Parameters
        ----------
        phi : ndarray (k_current, k_new)
            Basis, in the current coordinates.

        Returns
        -------
        LinkMatrices
        """
        phi = np.asarray(phi, dtype=float)

        def q(A):
            return _drop_roundoff(phi.T @ A @ phi)
        return replace(self, a=phi.T @ self.a, b=phi.T @ self.b, M=q(self.M), K=q(self.K),
                       G=q(self.G), A0=q(self.A0), A1=q(self.A1), basis=self.basis @ phi,
                       tip_w=phi.T @ self.tip_w, tip_slope=phi.T @ self.tip_slope)

    def interpolation(self, X):
        """Matrices mapping the coordinates to the deflection and slope at abscissae X.

        Parameters
        ----------
        X : array_like
            Abscissae along the undeformed link, in [0, L].

        Returns
        -------
        N, dN : ndarray, shape (len(X), k)
            w(X) = N @ w and w'(X) = dN @ w.
        """
        X = np.clip(np.atleast_1d(np.asarray(X, dtype=float)), 0.0, self.length)
        l = self.length / self.n_elements
        j = np.minimum((X / l).astype(int), self.n_elements - 1)
        phi, dphi, _ = shape_functions(X - j * l, l)
        rows = 2 * j[:, None] + np.arange(4)              # local nodal values, base node first
        if self.reduced:
            B = self.element_nodal(j)                     # (len(X), 4, k)
            return np.einsum("pa,pak->pk", phi, B), np.einsum("pa,pak->pk", dphi, B)
        N, dN = (np.zeros((X.size, 2 * self.n_elements + 2)) for _ in range(2))
        N[np.arange(X.size)[:, None], rows] = phi
        dN[np.arange(X.size)[:, None], rows] = dphi
        return N[:, 2:], dN[:, 2:]

    def element_nodal(self, e):
        """The local nodal values (w, w' at both ends) of element e in the coordinates.

        Parameters
        ----------
        e : int or array_like of int
            Element index (0 at the base), or several.

        Returns
        -------
        ndarray, shape (4, k), or (len(e), 4, k)
            w_e = element_nodal(e) @ w (the clamped base node's values are zero).
        """
        nodal = np.vstack([np.zeros((2, self.n_dof)), self.basis])
        return nodal[2 * np.asarray(e)[..., None] + np.arange(4)]

    def foreshortening_parts(self, X):
        """How G(X) is made of element matrices: G(X) = Σ_{j<full} G_j + partial, G_j the
        element matrix ∫ φ'φ'ᵀ (``element_geometric``) of element j and ``partial`` the same
        integral over the part of element e before X (local nodal values).

        Parameters
        ----------
        X : array_like
            Abscissae along the undeformed link, in [0, L].

        Returns
        -------
        full : ndarray of int (len(X),)
            Elements wholly before X.
        e : ndarray of int (len(X),)
            The element X lies in (the last one at the tip).
        partial : ndarray (len(X), 4, 4)
            Zero where X is at an element's end.
        """
        X = np.clip(np.atleast_1d(np.asarray(X, dtype=float)), 0.0, self.length)
        n = self.n_elements
        l = self.length / n
        full = np.minimum((X / l).astype(int), n)
        rest = X - full * l
        partial = np.zeros((X.size, 4, 4))
        for p in np.flatnonzero((rest > 0) & (full < n)):
            xg, wg = _gauss(rest[p])
            _, d, _ = shape_functions(xg, l)
            partial[p] = (d * wg[:, None]).T @ d
        return full, np.minimum(full, n - 1), partial

    def foreshortening(self, X):
        """Matrices G(X) = ∫₀ˣ N'ᵀ N' dξ, so that s(X) = ½ wᵀ G(X) w.

        Parameters
        ----------
        X : array_like
            Abscissae along the undeformed link, in [0, L].

        Returns
        -------
        ndarray, shape (len(X), k, k)
            Dense: for the full nodal coordinates of a fine mesh at many X, prefer
            :meth:`foreshortening_parts`.
        """
        full, e, partial = self.foreshortening_parts(X)
        n, k = self.n_elements, self.n_dof
        Ge = element_geometric(self.length / n)
        if self.reduced:   # prefix sums of the element terms in the (few) coordinates
            B = self.element_nodal(np.arange(n))                          # (n, 4, k)
            prefix = np.zeros((n + 1, k, k))
            np.cumsum(np.einsum("eak,ab,ebl->ekl", B, Ge, B), axis=0, out=prefix[1:])
            return prefix[full] + np.einsum("pak,pab,pbl->pkl", B[e], partial, B[e])
        # nodal coordinates: the assembled G of the elements before X, then the partial one
        out = np.zeros((full.size, 2 * n + 2, 2 * n + 2))
        total = np.zeros((2 * n + 2, 2 * n + 2))
        for j in range(n):
            total[2 * j:2 * j + 4, 2 * j:2 * j + 4] += Ge
        for p in range(full.size):
            m = 2 * full[p]
            out[p, :m + 2, :m + 2] = total[:m + 2, :m + 2]
            if full[p] < n:   # node full[p]'s block without the element after it
                out[p, m:m + 2, m:m + 2] -= Ge[:2, :2]
                out[p, m:m + 4, m:m + 4] += partial[p]
        return out[:, 2:, 2:]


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
    M, K, G, A0, A1 = (np.zeros((nd, nd)) for _ in range(5))
    xg, wg = _gauss(l)
    phi, dphi, _ = shape_functions(xg, l)
    a_e = wg @ phi
    xphi_e = (wg * xg) @ phi
    Me, Ke, Ge = element_mass(l), element_stiffness(l), element_geometric(l)
    for j in range(n):
        s = slice(2 * j, 2 * j + 4)
        X = j * l + xg
        a[s] += a_e
        b[s] += xphi_e + j * l * a_e  # ∫ (x0 + x) phi dx with x0 = j l
        M[s, s] += Me
        K[s, s] += Ke
        G[s, s] += Ge
        # ∫₀ᴸ G(X) dX and ∫₀ᴸ X G(X) dX by swapping the order of integration
        A0[s, s] += (dphi * (wg * (length - X))[:, None]).T @ dphi
        A1[s, s] += (dphi * (wg * (length**2 - X**2) / 2)[:, None]).T @ dphi
    keep = slice(2, nd)  # clamp u_1 = u_2 = 0
    k = nd - 2
    tip_w = np.zeros(k)
    tip_slope = np.zeros(k)
    tip_w[-2] = 1.0
    tip_slope[-1] = 1.0
    return LinkMatrices(length=float(length), rho=float(rho), EI=float(EI), n_elements=n,
                        mass=rho * length, first_moment=rho * length**2 / 2,
                        second_moment=rho * length**3 / 3,
                        a=rho * a[keep], b=rho * b[keep], M=rho * M[keep, keep],
                        K=EI * K[keep, keep], G=G[keep, keep], A0=rho * A0[keep, keep],
                        A1=rho * A1[keep, keep], basis=np.eye(k), tip_w=tip_w,
                        tip_slope=tip_slope)
