"""The exact foreshortening terms of an inextensible link, in the structured form Lagrange's
equations need (docs/formulation.md §F4, §F5).

With ``geometric_stiffening='exact'`` the kinetic energy of link i keeps, besides the
second-order terms, (ω = α̇_i the rate of the link's frame)

    ½ ω² ρ∫s² dX + ½ ρ∫ṡ² dX + ω ρ∫(w ṡ − s ẇ) dX,    s(X) = ½∫₀ˣ w'² dξ = ½ wᵀG(X)w.

With g(X) = ∂s/∂w = G(X) w, N(X) the interpolation row (w(X) = N w) and s̈₀ = ẇᵀG(X)ẇ the
foreshortening's acceleration at zero coordinate accelerations, these terms add to the mass
matrix (joint row c, elastic block)

    ρ∫s² c cᵀ  +  c hᵀ + h cᵀ  +  Q,     h = ρ∫(w g − s Nᵀ) dX,   Q = ρ∫g gᵀ dX,

and to the Coriolis and centrifugal forces (the rule of docs/formulation.md §F5 for a kinetic
energy ½ Σ κ(q) V_a V_b of time derivatives V = ∂Y/∂q q̇ of functions Y(q))

    c (2ω ρ∫s ṡ + ρ∫w s̈₀)  +  ρ∫[(s̈₀ − ω² s + 2ω ẇ) g − 2ω ṡ Nᵀ] dX.

Inside element e the local gradient ĝ = G(x) w_e of s − s_e has the form E γ with
E = [[−1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 1]] (the slopes of the first and third shape
functions are opposite), γ = Γ(x) d, d = Eᵀ w_e = [w₃ − w₁, w₂, w₄] and Γ(x) the symmetric
3 × 3 block of G(x) in that basis; so s = s_e + ½ d·γ, ṡ = ṡ_e + ḋ·γ and g = U_e + E γ with
U_e = Σ_{j<e} G_j w_j.  Everything is a polynomial of degree at most 10 in x, integrated
exactly by 6 Gauss points per element; the dense Q is summed element by element from the prefix
sums U_e (no quadrature point carries a vector of the whole link).  For a link in a few (modal)
coordinates η the same integrals are polynomials of degree ≤ 4 in η and η̇ whose coefficients
are summed once, numerically, over the same Gauss points: far fewer operations while the basis
is small.
"""
from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import casadi as ca
import numpy as np

from .fem import element_foreshortening_quadrature, element_geometric

#: Gauss points per element: exact for the degree-10 integrands ∫ρs², ∫ρṡ², ∫ρ g gᵀ
POINTS = 6


class ExactTerms(NamedTuple):
    """The exact foreshortening integrals of one link (SX expressions of w, ẇ and ω).

    Attributes
    ----------
    s2 : casadi.SX
        ρ∫s² dX, added to the rotary inertia.
    h : casadi.SX
        ρ∫(w g − s Nᵀ) dX (k,), the moment term's coefficient of ẇ.
    Q : casadi.SX
        ρ∫g gᵀ dX (k, k), lower triangle only (the mass matrix is mirrored once, at the end).
    rate : casadi.SX
        2ω ρ∫s ṡ + ρ∫w s̈₀, the bias along the joint row c.
    force : casadi.SX
        ρ∫[(s̈₀ − ω² s + 2ω ẇ) g − 2ω ṡ Nᵀ] dX (k,), the bias of the elastic coordinates.
    sd2 : casadi.SX
        ρ∫ṡ² (for the kinetic energy itself).
    """

    s2: ca.SX
    h: ca.SX
    Q: ca.SX
    rate: ca.SX
    force: ca.SX
    sd2: ca.SX


#: E: ĝ = E γ in the local nodal values; d = Eᵀ w_e
_E = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
_BASIS = [2, 1, 3]   # G(x) = E Γ(x) Eᵀ with Γ the block of G(x) at these local indices
_PAIRS = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]


def _constants(lm):
    """Numeric data of one link's elements (see the module docstring)."""
    n = lm.n_elements
    l = lm.length / n
    _, weights, phi, G = element_foreshortening_quadrature(l, POINTS)
    kappa = lm.rho * weights                           # ρ × quadrature weight
    Gam = G[:, _BASIS][:, :, _BASIS]                   # Γ(x_p), (P, 3, 3)
    Gam1 = element_geometric(l)[np.ix_(_BASIS, _BASIS)]
    # ḋᵀΓ(x_p)ḋ in the monomials ḋ0², ḋ0ḋ1, ḋ0ḋ2, ḋ1², ḋ1ḋ2, ḋ2²
    mono = np.array([[Gp[a, b] * (1 if a == b else 2) for a, b in _PAIRS] for Gp in Gam])
    mono1 = np.array([Gam1[a, b] * (1 if a == b else 2) for a, b in _PAIRS])
    # Λ = Σ_p κ_p γ_p γ_pᵀ + K γ(l) γ(l)ᵀ (γ = Γ d) in the monomials of d: Λ_ab = Σ_m T_ab,m d_m
    def tensor(G, weights):
        T = np.einsum("p,pac,pbd->abcd", weights, G, G)
        return np.array([[T[a, b, c, d] + (T[a, b, d, c] if c != d else 0.0)
                          for c, d in _PAIRS] for a, b in _PAIRS])
    Tk, T1 = tensor(Gam, kappa), tensor(Gam1[None], np.ones(1))
    K = lm.rho * l * (n - 1 - np.arange(n))            # ρ × length of the link beyond element e
    nodal = np.vstack([np.zeros((2, lm.n_dof)), lm.basis])
    return dict(n=n, l=l, kappa=kappa, Gam=Gam, Gam1=Gam1, Gbar=np.einsum("p,pab->ab", kappa, Gam),
                phi=phi, mono=mono, mono1=mono1, K=K, Lam=[Tk + Ke * T1 for Ke in K],
                maps=[nodal[2 * e:2 * e + 4] for e in range(n)])


def _sparse(A):
    """Constant matrix as a DM with only its nonzeros (products carry no structural zeros)."""
    return ca.sparsify(ca.DM(np.asarray(A, dtype=float)))


def _quadratic(A, x):
    """xᵀ A x for a constant symmetric A, with one product per entry of its upper triangle."""
    A = np.asarray(A, dtype=float)
    return ca.dot(x, ca.mtimes(_sparse(2 * np.triu(A) - np.diag(np.diag(A))), x))


def _rows(v, s, n):
    """The vector v placed at the rows s of an n-vector (structural zeros elsewhere)."""
    return ca.vertcat(ca.SX(s.start, 1), v, ca.SX(n - s.stop, 1))


def _columns(A, s, n):
    """The matrix A placed at the columns s of a matrix with n columns."""
    return ca.horzcat(ca.SX(A.shape[0], s.start), A, ca.SX(A.shape[0], n - s.stop))


def _block(A, s, n):
    """The square matrix A placed at the rows and columns s of an n × n matrix."""
    return ca.diagcat(ca.SX(s.start, s.start), A, ca.SX(n - s.stop, n - s.stop))


def _symmetric(entries):
    """The symmetric 3 × 3 SX matrix with the given upper entries (order of ``_PAIRS``)."""
    S = [[None] * 3 for _ in range(3)]
    for (a, b), v in zip(_PAIRS, entries):
        S[a][b] = S[b][a] = v
    return ca.vertcat(*[ca.horzcat(*row) for row in S])


def exact_terms(lm, w, dw, omega):
    """The exact foreshortening integrals of one link (see the module docstring).

    Parameters
    ----------
    lm : LinkMatrices
        The link's integrals and basis.
    w, dw : casadi.SX
        The link's coordinates and their rates (k,).
    omega : casadi.SX
        The rate of the link's frame α̇.

    Returns
    -------
    ExactTerms
    """
    if _polynomials_are_cheaper(lm):
        return _modal_terms(lm, w, dw, omega)
    k = lm.n_dof
    c = _constants(lm)
    n, kappa = c["n"], c["kappa"]
    E = _sparse(_E)
    Gp = [ca.DM(G) for G in c["Gam"]]
    Gam1 = ca.DM(c["Gam1"])
    mono, mono1 = ca.DM(c["mono"]), ca.DM(c["mono1"])
    phi = ca.DM(c["phi"])                         # (P, 4)
    phiTk = ca.DM(c["phi"].T * kappa)
    kap = ca.DM(kappa)
    maps = [_sparse(Phi) for Phi in c["maps"]]    # local nodal values w_e = Φ_e w
    omega2, two_omega = omega * omega, 2 * omega
    s0 = sd0 = a0 = ca.SX(0)
    s2 = ssd = wacc = sd2 = ca.SX(0)
    elems = []
    for e in range(n):
        Phi = maps[e]
        we, dwe = ca.mtimes(Phi, w), ca.mtimes(Phi, dw)
        d, dd = ca.mtimes(E.T, we), ca.mtimes(E.T, dwe)
        gam = ca.horzcat(*[ca.mtimes(G, d) for G in Gp])                 # γ(x_p), (3, P)
        m6 = ca.vertcat(*[dd[a] * dd[b] for a, b in _PAIRS])
        md = ca.vertcat(*[d[a] * d[b] for a, b in _PAIRS])
        s = s0 + 0.5 * ca.mtimes(gam.T, d)                                # s(x_p), (P,)
        sd = sd0 + ca.mtimes(gam.T, dd)
        acc = a0 + ca.mtimes(mono, m6)
        wp, wdp = ca.mtimes(phi, we), ca.mtimes(phi, dwe)
        ks, a_h = kap * s, kap * wp
        s2 += ca.dot(ks, s)
        ssd += ca.dot(ks, sd)
        wacc += ca.dot(a_h, acc)
        sd2 += ca.dot(kap * sd, sd)
        a_f = kap * (acc - omega2 * s + two_omega * wdp)
        gam1 = ca.mtimes(Gam1, d)
        elems.append(dict(Phi=Phi, d=d, gam1=gam1, Wh=ca.sum1(a_h), Wf=ca.sum1(a_f),
                          eh=ca.mtimes(gam, a_h), ef=ca.mtimes(gam, a_f),
                          bh=ca.mtimes(phiTk, s), bf=ca.mtimes(phiTk, sd),
                          Lam=ca.mtimes(ca.DM(c["Lam"][e]), md)))
        s0 = s0 + 0.5 * ca.dot(d, gam1)
        sd0 = sd0 + ca.dot(dd, gam1)
        a0 = a0 + ca.dot(mono1, m6)
    h = ca.SX(k, 1)
    force = ca.SX(k, 1)
    Q = ca.SX(k, k)
    U = ca.SX(k, 1)
    Wh = Wf = ca.SX(0)
    for e in reversed(range(n)):   # suffix sums of the weights of U_e
        el = elems[e]
        el["Wh_after"], el["Wf_after"] = Wh, Wf
        Wh, Wf = Wh + el["Wh"], Wf + el["Wf"]
    for e, el in enumerate(elems):
        PhiT, g1 = el["Phi"].T, el["gam1"]
        K = c["K"][e]
        h += ca.mtimes(PhiT, ca.mtimes(E, el["eh"] + g1 * el["Wh_after"]) - el["bh"])
        force += ca.mtimes(PhiT, ca.mtimes(E, el["ef"] + g1 * el["Wf_after"])
                           - two_omega * el["bf"])
        u = ca.mtimes(PhiT, ca.mtimes(E, g1))
        z = ca.mtimes(PhiT, ca.mtimes(E, ca.mtimes(ca.DM(K * c["Gam1"] + c["Gbar"]), el["d"])))
        Lam = _symmetric(ca.vertsplit(el["Lam"]))
        L = ca.mtimes(PhiT, ca.mtimes(ca.mtimes(E, Lam), ca.mtimes(E.T, el["Phi"])))
        Q += ca.tril(ca.mtimes(z, U.T) + ca.mtimes(U, z.T) + L)
        U = U + u
    return ExactTerms(s2=s2, h=h, Q=Q, rate=two_omega * ssd + wacc, force=force, sd2=sd2)


def _polynomials_are_cheaper(lm):
    """Whether :func:`_modal_terms` takes fewer operations than the element loop (counts
    measured on CasADi graphs: about 3 per product of the polynomials, 700 per element plus
    75 per element and coordinate for the dense map of a reduced basis)."""
    k, c = lm.n_dof, math.comb
    products = (c(k + 3, 4) + k * c(k + 2, 2) + c(k + 1, 2) ** 2 + k * c(k + 2, 3)
                + k * c(k + 1, 2) + k * (k * c(k + 1, 2) + c(k + 2, 3) + k * k))
    return 3 * products < lm.n_elements * (700 + (75 * k if lm.reduced else 0))


def _polynomial(T, vectors):
    """Σ T[o, i₁, …, i_m] v₁[i₁] ⋯ v_m[i_m] (SX, one entry per o), with one product per
    distinct monomial: the indices of slots that hold the same vector are sorted."""
    T = np.asarray(T, dtype=float)
    m = len(vectors)
    ids = [next(j for j, u in enumerate(vectors) if u is v) for v in vectors]
    coef = {}
    for idx in itertools.product(*[range(v.shape[0]) for v in vectors]):
        key = tuple(sorted((ids[j], idx[j]) for j in range(m)))
        coef[key] = coef.get(key, 0.0) + T[(slice(None),) + idx]
    keys = sorted(coef)
    products = {(): ca.SX(1)}
    for key in keys:
        for j in range(1, len(key) + 1):
            if key[:j] not in products:
                products[key[:j]] = products[key[:j - 1]] * vectors[key[j - 1][0]][key[j - 1][1]]
    C = np.array([coef[key] for key in keys]).T
    return ca.mtimes(_sparse(C), ca.vertcat(*[products[key] for key in keys]))


def _modal_terms(lm, w, dw, omega):
    """:func:`exact_terms` for a link in a few (modal) coordinates η: every integral is a
    polynomial of degree ≤ 4 in η, η̇ whose coefficients are summed here, numerically, over
    the same Gauss points, from s = ½ ηᵀG(X)η, g = G(X)η and w = N(X)η."""
    n, l = lm.n_elements, lm.length / lm.n_elements
    x, weights, _, _ = element_foreshortening_quadrature(l, POINTS)
    X = (l * np.arange(n)[:, None] + x[None, :]).ravel()
    kap = lm.rho * np.tile(weights, n)
    G = lm.foreshortening(X)
    N, _ = lm.interpolation(X)
    k = lm.n_dof

    def sums(spec, *factors):
        return np.einsum(spec, kap, *factors)
    s2 = _polynomial(0.25 * sums("p,pab,pcd->abcd", G, G)[None], [w, w, w, w])
    h = _polynomial(sums("p,pa,pib->iab", N, G) - 0.5 * sums("p,pab,pi->iab", G, N), [w, w])
    TQ = sums("p,pia,pjb->ijab", G, G)
    lower = [(i, j) for j in range(k) for i in range(j, k)]     # column-major nonzeros
    Q = ca.SX(ca.Sparsity.lower(k), _polynomial(np.array([TQ[i, j] for i, j in lower]), [w, w]))
    ssd = _polynomial(0.5 * sums("p,pab,pdc->abcd", G, G)[None], [w, w, w, dw])
    wacc = _polynomial(sums("p,pa,pcd->acd", N, G)[None], [w, dw, dw])
    force = (_polynomial(sums("p,pcd,pib->icdb", G, G), [dw, dw, w])
             - omega**2 * _polynomial(0.5 * sums("p,pab,pic->iabc", G, G), [w, w, w])
             + 2 * omega * _polynomial(sums("p,pd,pib->idb", N, G)
                                       - sums("p,pdb,pi->idb", G, N), [dw, w]))
    return ExactTerms(s2=s2, h=h, Q=Q, rate=2 * omega * ssd + wacc, force=force,
                      sd2=ca.bilin(Q + ca.tril(Q, False).T, dw, dw))
