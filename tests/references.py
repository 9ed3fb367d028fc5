"""Independent analytic references for the tests (Euler-Bernoulli beam theory, rigid arms).

Nothing here uses flexarm_ocp: these are the closed forms of docs/validation.md §V1–§V10, solved with scipy.
"""
import numpy as np
from scipy.optimize import brentq

# Clamped-free roots of 1 + cos(bL) cosh(bL) = 0 (docs/validation.md §V1)
CLAMPED_FREE_BETA_L = np.array([1.8751040687, 4.6940911330, 7.8547574382, 10.9955407349])


def _roots(fun, n, lo=1e-3, hi=30.0, samples=30000):
    """First n roots of fun on (lo, hi), bracketed by sign changes on a fine grid."""
    z = np.linspace(lo, hi, samples)
    v = fun(z)
    roots = []
    for k in range(samples - 1):
        if np.sign(v[k]) != np.sign(v[k + 1]):
            roots.append(brentq(fun, z[k], z[k + 1], xtol=1e-14, rtol=1e-15))
            if len(roots) == n:
                break
    return np.array(roots)


def hub_inertia_beta_l(ratio, n):
    """Roots of (J_h/(m L³)) (βL)³ (1 + cos cosh) + sin cosh − cos sinh = 0, given J_h/(m L³).

    The equation is divided by cosh(βL) so it stays well scaled.
    """
    def f(z):
        return ratio * z**3 * (1 / np.cosh(z) + np.cos(z)) + np.sin(z) - np.cos(z) * np.tanh(z)
    return _roots(f, n)


def tip_mass_beta_l(mu, n):
    """Roots of 1 + cos cosh + μ βL (cos sinh − sin cosh) = 0, μ = M_t/(m L), scaled by 1/cosh."""
    def f(z):
        return 1 / np.cosh(z) + np.cos(z) + mu * z * (np.cos(z) * np.tanh(z) - np.sin(z))
    return _roots(f, n)


def beam_omega(beta_l, EI, rho, L):
    """ω = (βL)² sqrt(EI / (ρ L⁴)) in rad/s."""
    return np.asarray(beta_l) ** 2 * np.sqrt(EI / (rho * L**4))


def paper_energies(x, m1, L1, EI, g):
    """The paper's closed forms of T, V_g and V_e for one link and one element (docs/formulation.md §F3)."""
    th, u3, u4, dth, du3, du4 = x
    T = m1 * L1 / 420 * (2 * L1**2 * dth**2 * u4**2 + 147 * L1 * dth * du3
                         - 21 * L1**2 * dth * du4 + 78 * dth**2 * u3**2 + 2 * L1**2 * du4**2
                         - 22 * L1 * dth**2 * u3 * u4 + 78 * du3**2 + 70 * L1**2 * dth**2
                         - 22 * L1 * du3 * du4)
    Vg = m1 * g * L1 / 12 * (6 * u3 * np.cos(th) - L1 * u4 * np.cos(th) + 6 * L1 * np.sin(th))
    Ve = 2 * EI / L1**3 * (3 * u3**2 - 3 * L1 * u3 * u4 + L1**2 * u4**2)
    return T, Vg, Ve


def rigid_two_link_accel(q, dq, tau, p):
    """Joint accelerations of a rigid planar two-link arm with uniform links, derived by hand.

    p holds rho1, L1, rho2, L2, J1 (hub 1 rotor), J2 (hub 2 rotor), mh2 (elbow hub mass),
    mp, Jp (payload) and g.  Absolute angle of link 2 is θ1 + θ2; hub 2 and the payload turn
    with link 2.
    """
    th1, th2 = q
    d1, d2 = dq
    m2 = p["rho2"] * p["L2"]
    L1 = p["L1"]
    a1 = (p["rho1"] * L1**3 / 3 + p["J1"] + (p["mh2"] + m2 + p["mp"]) * L1**2)
    a2 = p["rho2"] * p["L2"]**3 / 3 + p["J2"] + p["mp"] * p["L2"]**2 + p["Jp"]
    a3 = (p["rho2"] * p["L2"]**2 / 2 + p["mp"] * p["L2"]) * L1
    c2, s2 = np.cos(th2), np.sin(th2)
    M = np.array([[a1 + a2 + 2 * a3 * c2, a2 + a3 * c2], [a2 + a3 * c2, a2]])
    h = a3 * s2
    cor = np.array([-h * (2 * d1 * d2 + d2**2), h * d1**2])
    g1 = p["g"] * (p["rho1"] * L1**2 / 2 + (p["mh2"] + m2 + p["mp"]) * L1) * np.cos(th1)
    g12 = p["g"] * (p["rho2"] * p["L2"]**2 / 2 + p["mp"] * p["L2"]) * np.cos(th1 + th2)
    G = np.array([g1 + g12, g12])
    return np.linalg.solve(M, np.asarray(tau) - cor - G)
