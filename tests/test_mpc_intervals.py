"""The real-time iteration's prediction intervals: the φ-functions against scipy's matrix
exponential of the block matrix that holds them, the exponential integrator's end state and
sensitivities against a DOP853 reference and the zero-order-hold discretization, the choice
of integrator, and the seed arm's NMPC in closed loop with the exponential prediction."""
import warnings

import casadi as ca
import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

import flexarm_ocp as fa
from flexarm_ocp.control.mpc_intervals import ExponentialIntervals, choose_integrator, rk4_substeps
from flexarm_ocp.numerics.exponential import phi_functions

T = 2e-3


@pytest.fixture(scope="module")
def seed7():
    """The seed arm's NMPC prediction model: 8 elements reduced to 7 clamped modes."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fa.FlexibleArmModel(fa.FlexibleArmModel("paper").arm, modes=[7])


def _block_reference(L, h):
    """e^{hL}, hφ1(hL), hφ2(hL) from the first block row of expm([[hL, I, 0], [0, 0, I], 0])."""
    n = L.shape[0]
    W = np.zeros((3 * n, 3 * n))
    W[:n, :n] = h * L
    W[:n, n:2 * n] = np.eye(n)
    W[n:2 * n, 2 * n:] = np.eye(n)
    X = scipy.linalg.expm(W)
    return X[:n, :n], h * X[:n, n:2 * n], h * h * X[:n, 2 * n:]


def _jacobian(model, x, u):
    xs, us = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.n_joints)
    y = model.forward_dynamics(xs, us)
    J = ca.Function("J", [xs, us], [ca.jacobian(y, xs), ca.jacobian(y, us)])
    return [np.array(v) for v in J(x, u)]


def _rate(model):
    xs, us = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.n_joints)
    f = ca.Function("f", [xs, us], [model.forward_dynamics(xs, us)])
    return lambda x, u: np.array(f(x, u)).ravel()


def _moving_state(model):
    """30° from the goal, the joint turning at 2 rad/s, the modes at their 30° sag."""
    x = np.array(model.static_equilibrium([np.radians(30)]).x, float)
    x[model.nx // 2] = 2.0
    return x


def test_phi_functions_equal_the_block_exponential_on_a_badly_scaled_arm_jacobian(seed7):
    x = _moving_state(seed7)
    L, _ = _jacobian(seed7, x, np.array([30.0]))
    assert np.abs(L).sum(axis=0).max() * T > 1e5          # 1-norm 10^5 × the spectral radius
    for got, ref in zip(phi_functions(L, T), _block_reference(L, T)):
        assert np.abs(got - ref).max() <= 1e-10 * np.abs(ref).max()
    E, P1, P2 = phi_functions(np.zeros((3, 3)), 0.5)
    assert np.allclose(E, np.eye(3), rtol=0, atol=1e-15)
    assert np.allclose(P1, 0.5 * np.eye(3), rtol=0, atol=1e-15)
    assert np.allclose(P2, 0.125 * np.eye(3), rtol=0, atol=1e-15)


def test_exponential_interval_beats_rk4_at_the_same_rule_and_its_sensitivities_are_the_zoh(seed7):
    x0, u0 = _moving_state(seed7), np.array([29.5])
    f = _rate(seed7)
    ref = solve_ivp(lambda t, z: f(z, u0), (0.0, T), x0, method="DOP853", rtol=1e-12,
                    atol=1e-14).y[:, -1]
    iv = ExponentialIntervals(seed7, T, 3)
    iv.xin[:] = x0
    iv.uin[:] = u0
    iv()
    err_exp = np.linalg.norm(iv.xn[0] - ref)
    L, B = _jacobian(seed7, x0, u0)
    w_max = np.abs(np.linalg.eigvals(L)).max()
    n_sub = rk4_substeps(w_max, T)              # what RK4Intervals would take: 7
    h, z = T / n_sub, x0.copy()
    for _ in range(n_sub):
        k1 = f(z, u0)
        k2 = f(z + h / 2 * k1, u0)
        k3 = f(z + h / 2 * k2, u0)
        k4 = f(z + h * k3, u0)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    err_rk4 = np.linalg.norm(z - ref)
    # measured: 0.012 against 0.17 of an increment of 2.5 (the modal rates' transient)
    assert err_exp < 0.2 * err_rk4 and err_exp < 1e-2 * np.linalg.norm(ref - x0)
    # the sensitivities: the zero-order hold of the linearization at the state
    n, m = seed7.nx, seed7.n_joints
    Z = np.zeros((n + m, n + m))
    Z[:n, :n], Z[:n, n:] = L * T, B * T
    zoh = scipy.linalg.expm(Z)
    for k in range(3):
        assert np.abs(iv.A[k] - zoh[:n, :n]).max() <= 1e-9 * np.abs(zoh[:n, :n]).max()
        assert np.abs(iv.B[k] - zoh[:n, n:]).max() <= 1e-9 * np.abs(zoh[:n, n:]).max()


def test_exponential_interval_is_exact_on_the_linearized_dynamics(seed7):
    """f = L x + B u: ETD2RK's correction term vanishes and the end state is the ZOH one."""
    eq = seed7.static_equilibrium([0.0])
    x0, u0 = np.array(eq.x, float), np.array(eq.tau, float)
    dx = 1e-6 * _moving_state(seed7)
    iv = ExponentialIntervals(seed7, T, 1)
    iv.xin[:] = x0 + dx
    iv.uin[:] = u0
    iv()
    # the end state's deviation from the goal is A dx + O(dx²) (the rate is zero at the goal)
    lin = iv.A[0] @ dx
    assert np.linalg.norm(iv.xn[0] - x0 - lin) <= 1e-6 * np.linalg.norm(lin)


def test_auto_takes_rk4_on_the_lab_rig_and_the_exponential_integrator_on_the_seed_arm(seed7):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lab = fa.FlexibleArmModel(fa.FlexibleArmModel("lab-rig").arm, modes=[2])
    assert choose_integrator(lab, T, 50, 400.0).name == "rk4"
    assert choose_integrator(seed7, T, 50, 3264.0).name == "exponential"


def test_an_unknown_integrator_is_refused(preset_model):
    lab = preset_model("lab-rig", 2)
    with pytest.raises(fa.ModelInputError, match="integrator.*rk4, exponential"):
        fa.mpc(lab, 0.0, kind="nmpc", solver=fa.MPCSolver(integrator="euler"))


@pytest.mark.slow
def test_seed_arm_nmpc_with_the_exponential_prediction_keeps_its_limits_and_settles():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = fa.FlexibleArmModel("paper")
    eq = model.static_equilibrium([0.0])
    x0 = model.static_equilibrium([np.radians(30)]).x
    limits = fa.Limits(torque=30.0, deflection=17e-3)
    ctrl = fa.mpc(model, eq, kind="nmpc", limits=limits, angle_tolerance=np.radians(0.7))
    assert ctrl.engine.integrator == "exponential" and ctrl.prediction_model.modes == [7]
    r = fa.simulate(model, 2.0, x0=x0, controller=ctrl, control_period=T)
    m = fa.step_metrics(r, model, eq)
    assert r.success and ctrl.failures == 0
    assert np.abs(np.asarray(r.tau)).max() <= 30.0 * (1 + 1e-9)
    # the bound on the prediction model's deflection, read on the 8-element plant: 1 % over
    # measured (17.17 mm); the clipped LQR reaches 19.3 mm
    assert m["peak_tip_deflection_m"] <= 17e-3 * 1.05
    lqr = fa.lqr(model, eq, control_period=T)
    lqr.controller.limits = np.array([30.0])
    ref = fa.step_metrics(fa.simulate(model, 2.0, x0=x0, controller=lqr.controller,
                                      control_period=T), model, eq)
    assert m["settling_time_s"] <= ref["settling_time_s"]


def test_the_linearization_is_held_while_it_moves_less_than_the_tolerance(seed7):
    iv = ExponentialIntervals(seed7, T, 2)
    x0, u0 = _moving_state(seed7), np.array([29.5])
    iv.xin[:], iv.uin[:] = x0, u0
    iv()
    assert iv.changed and iv.refreshes == 1
    A0 = iv.A.copy()
    iv.xin[:] = x0 + 1e-9                       # the same linearization, to 1e-9
    iv()
    assert not iv.changed and iv.refreshes == 1 and np.array_equal(iv.A, A0)
    iv.xin[:] = seed7.static_equilibrium([1.2]).x
    iv()                                        # 1.2 rad: gravity's stiffness has changed
    assert iv.changed and iv.refreshes == 2 and not np.allclose(iv.A, A0, rtol=1e-6)


def test_a_held_preparation_equals_a_full_one_with_the_same_sensitivities(paper_2):
    """The QP vectors of the held path (only the free column condensed again) against the
    full condensing with the held Φ, Γ."""
    eq = paper_2.static_equilibrium([0.0])
    ctrl = fa.mpc(paper_2, eq, kind="nmpc", limits=fa.Limits(torque=30.0, deflection=17e-3),
                  solver=fa.MPCSolver(integrator="exponential"))
    e = ctrl.engine
    x0 = paper_2.static_equilibrium([np.radians(30)]).x
    for k in range(4):
        ctrl(k * T, x0)
    e.intervals.HOLD_TOLERANCE = np.inf        # hold whatever the state
    e._linearize(0.01)
    held = [a.copy() for a in (e._g, e._lo, e._hi, e._zbar)]
    e._condensed = False                        # the same intervals, condensed in full
    e._linearize(0.01)
    full = [a.copy() for a in (e._g, e._lo, e._hi, e._zbar)]
    for a, b in zip(held, full):
        fin = np.isfinite(b)
        assert np.array_equal(np.isfinite(a), fin)
        assert np.abs(a[fin] - b[fin]).max() <= 1e-9 * max(1.0, np.abs(b[fin]).max())
