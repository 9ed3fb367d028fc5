"""The geometrically exact beam model against independent references (docs/validation.md §V40).

References: the elastica of a cantilever under a tip load in closed form (elliptic integrals),
cross-checked against Bisshopp & Drucker's table (Q. Appl. Math. 3, 1945) and against a
boundary-value solution of the elastica ODE; the elastica under its own weight by a converged
boundary-value solution (scipy ``solve_bvp``); the floating-frame model at small deflection;
conservation of energy.
"""
import warnings

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_bvp
from scipy.optimize import brentq
from scipy.special import ellipe, ellipeinc, ellipk, ellipkinc

import flexarm_ocp as fa
from flexarm_ocp.core.errors import StiffeningNote
from flexarm_ocp.model.exact_beam import ExactArmModel

G = 9.81


# ------------------------------------------------------------------------- references
def _tip_load_parameter(tip_rotation):
    """P L²/EI of the elastica whose tip rotates by ``tip_rotation``: with
    k² = (1 + sin θ_L)/2 and sin φ₁ = 1/(k√2), √(P/EI) L = K(k) − F(φ₁, k)."""
    m = (1.0 + np.sin(tip_rotation)) / 2.0
    phi1 = np.arcsin(1.0 / np.sqrt(2.0 * m))
    return (ellipk(m) - ellipkinc(phi1, m)) ** 2


def elastica_tip_load(load):
    """Closed-form cantilever elastica under a tip load normal to the clamped tangent.

    Parameters
    ----------
    load : float
        α L² = P L²/EI.

    Returns
    -------
    (tip rotation θ_L, vertical deflection δ/L, horizontal displacement Δ/L)
        δ/L = 1 − 2 (E(k) − E(φ₁, k)) / (√α L),  Δ/L = 1 − √(2 sin θ_L / (α L²)).
    """
    th = brentq(lambda t: _tip_load_parameter(t) - load, 1e-12, np.pi / 2 - 1e-12, xtol=1e-15)
    m = (1.0 + np.sin(th)) / 2.0
    phi1 = np.arcsin(1.0 / np.sqrt(2.0 * m))
    vertical = 1.0 - 2.0 * (ellipe(m) - ellipeinc(phi1, m)) / np.sqrt(load)
    return th, vertical, 1.0 - np.sqrt(2.0 * np.sin(th) / load)


def elastica_bvp(load, weight):
    """The cantilever elastica (L = EI = 1) by collocation: ψ'' = (α + w (1 − s)) cos ψ,
    ψ(0) = 0, ψ'(1) = 0, tip load α and distributed weight w; returns (−ψ(1), −y(1), 1 − x(1))."""
    def rhs(s, y):
        return np.vstack([y[1], (load + weight * (1 - s)) * np.cos(y[0]), np.cos(y[0]),
                          np.sin(y[0])])

    def bc(ya, yb):
        return np.array([ya[0], yb[1], ya[2], ya[3]])

    s = np.linspace(0.0, 1.0, 101)
    y0 = np.zeros((4, s.size))
    y0[2] = s
    sol = solve_bvp(rhs, bc, s, y0, tol=1e-11, max_nodes=200000)
    assert sol.status == 0
    return -sol.y[0, -1], -sol.y[3, -1], 1.0 - sol.y[2, -1]


def cantilever(EI=1.0, mass_per_length=1e-12, payload=0.0, elements=4, gravity=G, **kw):
    """A horizontal unit cantilever (the joint held at 0 by the holding torque)."""
    return fa.Arm(links=(fa.Link(length=1.0, mass_per_length=mass_per_length, EI=EI,
                                 elements=elements, **kw),),
                  payload=fa.Payload(mass=payload), gravity=gravity)


def tip_figures(model, eq):
    pos, _, defl, angle = model.tip(eq.x)
    pos = np.array(pos).ravel()
    return -float(angle), -pos[1], 1.0 - pos[0], float(defl)


# ----------------------------------------------------------------------------- tests
def test_elastica_reference_matches_bisshopp_drucker_and_collocation():
    # Bisshopp & Drucker (1945), P L²/EI = 1 and 2: δ/L = 0.30172 and 0.49346
    assert elastica_tip_load(1.0)[1] == pytest.approx(0.30172, abs=1e-5)
    assert elastica_tip_load(2.0)[1] == pytest.approx(0.49346, abs=1e-5)
    for load in (0.3, 1.0, 3.0):
        np.testing.assert_allclose(elastica_tip_load(load), elastica_bvp(load, 0.0), rtol=1e-8)


@pytest.mark.parametrize("load, deflection", [(0.3, 0.0990), (1.0, 0.3017), (3.0, 0.6033)])
def test_tip_loaded_cantilever_matches_the_elastica(load, deflection):
    """Tip load P = m g on a (nearly) massless link: 4 quadratic elements reach 1e-4."""
    th, vertical, horizontal = elastica_tip_load(load)
    assert vertical == pytest.approx(deflection, abs=1e-4)
    model = ExactArmModel(cantilever(payload=load / G, elements=4))
    eq = model.static_equilibrium(0.0)
    rot, dv, dh, defl = tip_figures(model, eq)
    assert dv == pytest.approx(vertical, rel=1e-4)       # measured 1.3e-5 at 60 %
    assert dh == pytest.approx(horizontal, rel=1e-4)
    assert rot == pytest.approx(th, rel=1e-4)
    assert defl == pytest.approx(-vertical, rel=1e-4)    # the exact offset from the tangent
    assert eq.tau[0] == pytest.approx(load * (1.0 - horizontal), rel=1e-4)   # P x_tip


def test_tip_load_converges_at_fourth_order():
    th, vertical, _ = elastica_tip_load(3.0)
    errors = []
    for n in (2, 4, 8):
        model = ExactArmModel(cantilever(payload=3.0 / G, elements=n))
        errors.append(abs(tip_figures(model, model.static_equilibrium(0.0))[1] - vertical))
    assert errors[-1] < 1e-5 * vertical
    assert 12 < errors[0] / errors[1] < 20 and 12 < errors[1] / errors[2] < 20   # h⁴: 16


@pytest.mark.parametrize("weight", [0.8, 2.5, 7.0])
def test_cantilever_under_its_own_weight_matches_the_elastica(weight):
    """Uniform load q = ρ g, q L³/EI = 0.8, 2.5, 7: δ/L = 0.099, 0.291, 0.60."""
    rot, vertical, horizontal = elastica_bvp(0.0, weight)
    model = ExactArmModel(cantilever(mass_per_length=weight / G, elements=8))
    got = tip_figures(model, model.static_equilibrium(0.0))
    np.testing.assert_allclose(got[:3], (rot, vertical, horizontal), rtol=1e-4)


def test_small_sag_matches_the_floating_frame_model():
    """The seed arm stiffened to a sag of 1e-3 L: tip deflection and holding torque."""
    arm = fa.load_arm("paper").with_link(0, EI=6000.0)
    with warnings.catch_warnings():   # it switches to its exact foreshortening, and says so
        warnings.simplefilter("ignore", StiffeningNote)
        ff = fa.FlexibleArmModel(arm, elements=8)
    a = ff.static_equilibrium(0.0)
    ex = ExactArmModel(arm, elements=8)
    b = ex.static_equilibrium(0.0)
    wa, wb = float(ff.tip(a.x)[2]), float(ex.tip(b.x)[2])
    assert abs(wa) == pytest.approx(1.0219e-3, rel=1e-4)
    assert wb == pytest.approx(wa, rel=1e-5)          # measured 8.4e-7 ((w/L)² effects)
    assert b.tau[0] == pytest.approx(a.tau[0], rel=1e-9)


def _bump(t):
    """A smooth torque bump, 0.05 N m peak over 0.5 s (a casadi expression of t)."""
    return 0.05 * ca.if_else(t < 0.5, ca.sin(np.pi * t / 0.5) ** 2, 0.0)


def test_small_transient_matches_the_floating_frame_model():
    """Seed arm without gravity, a smooth 0.05 N m bump: tip deflection peaks at 1.4e-4 L;
    both models at 8 elements agree to 1e-5 of it (measured 7.4e-6)."""
    arm = fa.load_arm("paper").replace(gravity=0.0)
    solver = fa.Integrator(method="radau5", rtol=1e-9, atol=1e-11)
    runs = [fa.simulate(m, 0.6, x0=np.zeros(m.nx), torque=lambda t, x: _bump(t),
                        output_dt=0.005, solver=solver)
            for m in (fa.FlexibleArmModel(arm, elements=8), ExactArmModel(arm, elements=8))]
    assert all(r.success for r in runs)
    a, b = runs
    scale = np.abs(a.tip_deflection).max()
    assert 1e-4 < scale < 1e-3
    assert np.abs(a.tip_deflection - b.tip_deflection).max() < 1e-5 * scale
    assert np.abs(a.tip_position - b.tip_position).max() < 1e-8


@pytest.mark.slow
def test_energy_is_conserved_on_an_undamped_free_swing():
    """The seed arm released from rest, horizontal and undeformed, under gravity (CVODES at
    rtol 1e-10): total energy within 1e-6 of the largest kinetic energy (measured 1e-12)."""
    model = ExactArmModel(fa.load_arm("paper"), elements=4)
    res = fa.simulate(model, 0.5, x0=np.zeros(model.nx), output_dt=0.01,
                      solver=fa.Integrator(method="cvodes", rtol=1e-10, atol=1e-12))
    assert res.success, res.message
    E = res.energies
    assert E[:, 0].max() > 1.0
    assert np.abs(E.sum(axis=1) - E[0].sum()).max() < 1e-6 * E[:, 0].max()


def test_simulate_conventions_at_rest_and_the_deflected_shape():
    model = ExactArmModel(fa.load_arm("two-link"), elements=2)
    assert model.coordinate_names[:3] == ["theta1", "phi1_2", "phi1_3"]
    x = np.zeros(model.nx)
    x[model.joint_indices] = [np.pi / 2, -np.pi / 2]   # up, then right: elbow at (0, 0.5)
    pos, _, defl, angle = model.tip(x)
    np.testing.assert_allclose(np.array(pos).ravel(), [0.5, 0.5], atol=1e-14)
    assert float(defl) == 0.0 and float(angle) == pytest.approx(0.0)
    shapes = model.deflected_shape(x, points=5)
    np.testing.assert_allclose(shapes[0][-1], [0.0, 0.5], atol=1e-14)
    np.testing.assert_allclose(shapes[1][-1], [0.5, 0.5], atol=1e-14)
    # a link bent into a quarter circle, φ = (π/2) s/L (linear: exact for any degree)
    arm = cantilever(elements=2, gravity=0.0, mass_per_length=1.0)
    m1 = ExactArmModel(arm, degree=1, quadrature=8)
    q = np.zeros(m1.nq)
    q[m1.elastic_indices] = np.pi / 2 * m1.links[0].node_abscissae
    pos, _, defl, _ = m1.tip(np.concatenate([q, np.zeros(m1.nq)]))
    r = 2.0 / np.pi                                    # radius L/(π/2)
    np.testing.assert_allclose(np.array(pos).ravel(), [r, r], rtol=1e-9)
    assert float(defl) == pytest.approx(r, rel=1e-9)


def test_spin_up_above_first_frequency_stays_bounded():
    """Hub angle prescribed: spin-up over 2 s to 1.5x the first clamped frequency (the
    floating-frame model without stiffening diverges): the exact model stays bounded and the
    deflection decays under light damping, as the stiffened floating-frame model does."""
    arm = fa.load_arm("paper", elements=4).replace(gravity=0.0).with_link(0, damping=2e-3)
    w1 = fa.FlexibleArmModel(arm).natural_frequencies(clamped=True)[0]
    motion = fa.profiles.spin_up(1.5 * w1, 2.0)
    res = fa.simulate(ExactArmModel(arm), 6.0, joint_motion=motion, output_dt=0.01)
    assert res.success, res.message
    d = np.abs(res.tip_deflection)
    assert d.max() < 0.15
    assert d[res.t > 5.0].max() < 0.1 * d.max()
