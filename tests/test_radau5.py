"""simulate(method='radau5'): the adaptive Radau IIA of
flexarm_ocp.simulation.integrators.radau_adaptive.

References: tight CVODES runs of the same model (BDF at rtol 1e-11, Adams at 1e-12), the
method's order 5 at fixed steps on a smooth problem, and conservation of energy on an undamped
swing."""
import casadi as ca
import numpy as np
import pytest
from helpers import relative_energy_drift

from flexarm_ocp.model.lagrangian import FlexibleArmModel
from flexarm_ocp.model.presets import load_arm
from flexarm_ocp.simulation.callables import InGraph, PyFunction
from flexarm_ocp.simulation.driver import simulate
from flexarm_ocp.simulation.integrators import radau_adaptive as adaptive_radau
from flexarm_ocp.simulation.integrators import radau_adaptive_march as radau5


@pytest.fixture(scope="module")
def model():
    return FlexibleArmModel("paper", elements=3)


def _tip(model, res):
    return np.array(model.tip.map(res.t.size)(res.x.T)[0]).T


def _tip_error(model, a, b):
    return float(np.max(np.linalg.norm(_tip(model, a) - _tip(model, b), axis=1)))


def _smooth(model):
    """A smooth swing: from rest, undeformed, a gentle torque; 0.5 s."""
    times = np.linspace(0.0, 0.5, 6)
    return dict(x0=np.zeros(model.nq), torque=(times, 5.0 * np.sin(4 * times)[:, None]),
                hold="linear", output_dt=0.01)


def test_fixed_steps_converge_with_order_five(model, monkeypatch):
    kw = _smooth(model)
    ref = simulate(model, 0.5, method="adams", rtol=1e-12, atol=1e-14, **kw)
    monkeypatch.setattr(adaptive_radau.Radau5, "_error", lambda self, *args: 1e-10)
    errs = []
    for h in (5e-4, 2.5e-4):   # every step accepted, at h_max
        monkeypatch.setattr(adaptive_radau.Radau5, "h_max", h)
        monkeypatch.setattr(adaptive_radau, "FIRST_STEP", h)
        out = simulate(model, 0.5, method="radau5", rtol=1e-8, atol=1e-10, **kw)
        assert out.success and abs(out.steps - 0.5 / h) <= 0.01 * 0.5 / h
        errs.append(_tip_error(model, out, ref))
    # order 5: half the step, 2⁵ = 32 times smaller errors (measured 1.1e-7 -> 4.1e-9)
    assert errs[1] < 1e-8 and errs[0] / errs[1] > 16


def test_error_falls_with_the_tolerance(model):
    kw = _smooth(model)
    ref = simulate(model, 0.5, method="adams", rtol=1e-12, atol=1e-14, **kw)
    errs, steps = [], []
    for rtol in (1e-4, 1e-6, 1e-8):
        out = simulate(model, 0.5, method="radau5", rtol=rtol, atol=1e-2 * rtol, **kw)
        errs.append(_tip_error(model, out, ref))
        steps.append(out.steps)
    # measured 6.0e-6, 2.5e-7, 8.0e-9 with 206, 875, 1869 steps
    assert errs[0] < 2e-5 and errs[1] < errs[0] / 8 and errs[2] < errs[1] / 8
    assert steps[0] < steps[1] < steps[2]


def test_released_seed_arm_matches_cvodes(model):
    # default start: the static equilibrium, released (every element mode excited)
    ref = simulate(model, 1.0, method="cvodes", rtol=1e-11, atol=1e-13)
    out = simulate(model, 1.0, method="radau5", rtol=1e-6, atol=1e-8)
    assert out.success and out.stats["method"] == "radau5"
    assert _tip_error(model, out, ref) < 1e-5          # measured 9.9e-7
    assert out.steps < ref.steps / 20


@pytest.mark.slow
def test_two_link_arm_under_gravity_matches_cvodes():
    m = FlexibleArmModel(load_arm("two-link", elements=2).replace(gravity=9.81))
    kw = dict(x0=np.zeros(m.nq), torque=[0.5, 0.1])
    ref = simulate(m, 1.0, method="cvodes", rtol=1e-11, atol=1e-13, **kw)
    out = simulate(m, 1.0, method="radau5", rtol=1e-5, atol=1e-7, **kw)
    assert ref.success and out.success
    assert _tip_error(m, out, ref) < 1e-5
    assert out.steps < ref.steps / 20


def test_undamped_swing_keeps_its_energy(model):
    out = simulate(model, 2.0, x0=np.zeros(model.nq), method="radau5", rtol=1e-6, atol=1e-8)
    drift, _ = relative_energy_drift(model, out.x[::10])
    assert out.success and drift < 1e-6                 # measured 5.6e-8 of the kinetic energy


@pytest.mark.slow
def test_python_torque_and_continuous_controller(model):
    kw = dict(x0=np.zeros(model.nq), torque=lambda t, x: [5 * np.sin(10 * t)])
    ref = simulate(model, 0.4, method="cvodes", rtol=1e-11, atol=1e-13, **kw)
    out = simulate(model, 0.4, method="radau5", rtol=1e-7, atol=1e-9, **kw)
    assert out.success and _tip_error(model, out, ref) < 1e-6
    K = np.zeros(model.nx)
    K[0] = 40.0
    kw = dict(x0=np.zeros(model.nq), controller=lambda t, x: [-K @ x + 10.0])
    ref = simulate(model, 0.4, method="cvodes", rtol=1e-11, atol=1e-13, **kw)
    out = simulate(model, 0.4, method="radau5", rtol=1e-7, atol=1e-9, **kw)
    assert out.success and _tip_error(model, out, ref) < 1e-6
    assert np.max(np.abs(out.tau - ref.tau)) < 1e-4


@pytest.mark.parametrize("form", ["samples", "callable"])
def test_prescribed_joint_motion_matches_cvodes(model, form):
    t = np.linspace(0.0, 0.6, 13)
    w = np.pi / 0.6
    motion = ((t, (0.5 * (1 - np.cos(w * t)))[:, None]) if form == "samples" else
              lambda s: ([0.5 * (1 - np.cos(w * s))], [0.5 * w * np.sin(w * s)],
                         [0.5 * w * w * np.cos(w * s)]))
    ref = simulate(model, 0.6, joint_motion=motion, method="cvodes", rtol=1e-11, atol=1e-13)
    out = simulate(model, 0.6, joint_motion=motion, method="radau5", rtol=1e-7, atol=1e-9)
    assert out.success
    assert np.max(np.abs(out.tip_deflection - ref.tip_deflection)) < 1e-5 * np.max(
        np.abs(ref.tip_deflection))
    assert np.allclose(out.x[:, model.joint_indices], ref.x[:, model.joint_indices])


def test_no_coordinate_limit():
    big = FlexibleArmModel("two-link", elements=16)    # 66 coordinates
    out = simulate(big, 0.02, method="radau5", x0=np.zeros(big.nq), torque=[0.1, 0.0])
    assert out.success and big.nq > 48


def test_failures_are_reported_with_the_time(model, monkeypatch):
    out = simulate(model, 0.2, method="radau5", torque=lambda t, x: np.nan if t > 0.05 else 0.0)
    assert not out.success and out.t[-1] == pytest.approx(0.05)
    assert "integrator failed between t = 0.05 s" in out.message
    assert "torque(t, x) returned NaN" in out.message
    # a wrong iteration matrix: every Newton increment -3 times the right one diverges
    real, realz = adaptive_radau._DGETRS, adaptive_radau._ZGETRS
    monkeypatch.setattr(adaptive_radau, "_DGETRS", lambda *a: (-3 * real(*a)[0], 0))
    monkeypatch.setattr(adaptive_radau, "_ZGETRS", lambda *a: (-3 * realz(*a)[0], 0))
    out = simulate(model, 0.05, x0=np.zeros(model.nq), method="radau5")
    assert not out.success and out.t[-1] == 0.0
    assert "Newton iteration did not converge" in out.message and "t = 0 s" in out.message


def test_a_traced_feedback_law_is_differentiated_exactly(model):
    """The Newton matrix's −B ∂τ/∂x of a traced torque(t, x) is its CasADi Jacobian (here
    −K for τ = −K x + sin 5t); a Python call, which cannot be differentiated, gets none
    (forward differences instead)."""
    K = np.arange(1.0, model.nx + 1)
    t, x = ca.SX.sym("t"), ca.SX.sym("x", model.nx)
    law = InGraph(ca.Function("law", [t, x], [-ca.dot(ca.DM(K), x) + ca.sin(5 * t)]),
                  "controller(t, x)", compilable=False)
    D = radau5._traced_jacobian(law, model.nx)(0.3, np.ones(model.nx))
    np.testing.assert_array_equal(np.ravel(D), -K)
    call = PyFunction("torque(t, x)", lambda t, x: [0.0], model.nx, 1)
    assert radau5._traced_jacobian(call, model.nx) is None
