"""Forward simulation: conservation, damping, linear agreement, inputs, controllers, failures."""
import casadi as ca
import control
import numpy as np
import pytest

from flexarm_ocp.core.errors import ModelInputError
from flexarm_ocp.model import Arm, Link, load_arm
from flexarm_ocp.model.lagrangian import FlexibleArmModel
from flexarm_ocp.simulation import profiles
from flexarm_ocp.simulation.driver import simulate


@pytest.fixture(scope="module")
def paper2(paper_2):
    return paper_2


@pytest.fixture(scope="module")
def rig(lab_rig_2):
    return lab_rig_2


# ------------------------------------------------------------------------ physics
@pytest.mark.parametrize("elements", [2, 4])
@pytest.mark.slow
def test_energy_conserved_single_link(elements):
    # released from rest, undeformed and horizontal, under gravity; undamped and unforced
    m = FlexibleArmModel("paper", elements=elements)
    res = simulate(m, 5.0, x0=np.zeros(m.nq), rtol=1e-10)
    assert res.success, res.message
    assert res.joint_angles.min() < -2.5  # it really swings down
    assert res.energy_drift() < 1e-8


def test_energy_conserved_from_default_equilibrium(paper2):
    # default x0: the released start (at rest, no elastic acceleration), the joint free
    res = simulate(paper2, 1.0, rtol=1e-10)
    assert res.success
    assert np.allclose(res.x[0], paper2.released_state([0.0]).x, rtol=0, atol=1e-15)
    assert res.energy_drift() < 1e-7


def test_energy_conserved_two_link_with_gravity():
    # the preset is a horizontal-plane arm: stiffen it and lighten the elbow so that gravity
    # bends it by centimetres, not by half a link
    arm = load_arm("two-link", elements=2).replace(gravity=9.81)
    m = FlexibleArmModel(arm.with_link(0, EI=5.0).with_link(1, EI=5.0, hub_mass=0.1))
    res = simulate(m, 1.0, x0=m.angles_to_q([0.3, -0.6]), rtol=1e-10)
    assert res.success, res.message
    assert np.ptp(res.joint_angles, axis=0).min() > 1.0
    assert res.energy_drift() < 1e-8


def test_stiffness_proportional_damping_gives_zeta_beta_omega_over_2():
    beta = 2e-3
    arm = Arm(links=(Link(length=1.0, mass_per_length=5.0, EI=100.0, elements=3,
                          hub_inertia=1e6, damping=beta),), gravity=0.0)
    m = FlexibleArmModel(arm)
    modal = m.modal_analysis(gravity=False)
    w1, phi = modal.frequencies[0], modal.shapes[:, 0]
    q0 = 1e-4 * phi / phi[m.nq - 2]  # first mode, 0.1 mm at the tip
    res = simulate(m, 2.0, x0=q0, output_dt=5e-4)
    y = res.tip_deflection
    k = np.where((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:]))[0] + 1
    # parabolic refinement of each sampled maximum
    a, b, c = y[k - 1], y[k], y[k + 1]
    d = 0.5 * (a - c) / (a - 2 * b + c)
    tp, yp = res.t[k] + d * 5e-4, b - 0.25 * (a - c) * d
    assert tp.size >= 4
    sigma = -np.polyfit(tp, np.log(yp), 1)[0]
    wd = 2 * np.pi / np.mean(np.diff(tp))
    zeta = sigma / np.hypot(sigma, wd)
    assert abs(zeta / (beta * w1 / 2) - 1) < 0.02
    assert abs(np.hypot(sigma, wd) / w1 - 1) < 0.01


def _linearization(m, x, tau):
    xs, us = ca.MX.sym("x", m.nx), ca.MX.sym("u", m.n_joints)
    f = m.forward_dynamics(xs, us)
    AB = ca.Function("AB", [xs, us], [ca.jacobian(f, xs), ca.jacobian(f, us)])
    A, B = (np.array(v) for v in AB(x, tau))
    C = np.zeros((2, m.nx))
    C[0, m.joint_indices[0]], C[1, m.nq - 2] = 1.0, 1.0  # theta1 and the tip deflection
    return control.ss(A, B, C, 0)


def _compare(res, lin, x_eq, u_lin, tol):
    y_nl = np.column_stack([res.x[:, 0] - x_eq[0], res.x[:, res.nq - 2] - x_eq[res.nq - 2]])
    y_lin = control.forced_response(lin, res.t, u_lin).outputs.T
    for i in range(2):
        assert np.max(np.abs(y_nl[:, i] - y_lin[:, i])) < tol * np.max(np.abs(y_lin[:, i]))


def test_small_torque_step_matches_linearization_hanging_pendulum(paper2):
    eq = paper2.static_equilibrium([-np.pi / 2])
    lin = _linearization(paper2, eq.x, eq.tau)
    d = 1e-3
    res = simulate(paper2, 1.0, x0=eq.x, torque=eq.tau + d, rtol=1e-11, atol=1e-13)
    _compare(res, lin, eq.x, np.full(res.t.size, d), 1e-3)


def test_torque_steps_match_linearization_lab_rig(rig):
    lin = _linearization(rig, np.zeros(rig.nx), np.zeros(1))
    times = np.array([0.0, 0.2, 0.21, 0.5, 0.51])
    vals = 1e-3 * np.array([1.0, 1.0, -1.0, -1.0, 0.0])
    res = simulate(rig, 1.0, x0=np.zeros(rig.nx), torque=(times, vals), hold="linear",
                   rtol=1e-10, atol=1e-12)
    assert np.allclose(res.tau[:, 0], np.interp(res.t, times, vals), atol=1e-15)
    _compare(res, lin, np.zeros(rig.nx), np.interp(res.t, times, vals), 1e-3)


# ------------------------------------------------------------------------- inputs
def test_zoh_samples_switch_at_sample_times(rig):
    res = simulate(rig, 0.1, torque=([0.0, 0.0333], [[0.01], [-0.02]]), output_dt=0.01)
    assert np.allclose(res.t, np.linspace(0, 0.1, 11))
    expect = np.where(res.t < 0.0333, 0.01, -0.02)
    assert np.array_equal(res.tau[:, 0], expect)
    const = simulate(rig, 0.0333, torque=0.01, output_dt=0.0333)
    ref = simulate(rig, 0.0333, torque=([0.0, 0.0333], [0.01, -0.02]), output_dt=0.0333)
    assert np.allclose(const.x[-1], ref.x[-1], rtol=1e-6, atol=1e-9)


def test_callable_torque_and_continuous_controller(rig):
    target = np.zeros(rig.nx)
    target[0] = 0.3

    def pd(t, x):
        return -np.array([0.5 * (x[0] - 0.3) + 0.05 * x[rig.nq]])

    a = simulate(rig, 0.2, x0=np.zeros(rig.nx), torque=pd)
    b = simulate(rig, 0.2, x0=np.zeros(rig.nx), controller=pd)
    assert a.success and np.array_equal(a.x, b.x)
    assert np.allclose(a.tau[:, 0], [pd(t, x)[0] for t, x in zip(a.t, a.x)])
    assert a.x[-1, 0] > 0.02


class _DigitalPD:
    def __init__(self, nq):
        self.nq, self.calls, self.resets = nq, [], 0

    def reset(self):
        self.resets += 1
        self.calls = []

    def __call__(self, t, x):
        self.calls.append(t)
        return [-0.5 * (x[0] - 0.3) - 0.05 * x[self.nq]]


def test_digital_controller_zero_order_hold(rig):
    ctrl = _DigitalPD(rig.nq)
    res = simulate(rig, 0.05, x0=np.zeros(rig.nx), controller=ctrl, control_period=1e-3,
                   output_dt=2.5e-4)
    assert res.success and ctrl.resets == 1
    assert np.allclose(ctrl.calls, np.arange(50) * 1e-3, atol=1e-15)
    period = np.floor(res.t / 1e-3 + 1e-9).astype(int)
    period[-1] = 49  # the last sample reports the torque held over the last period
    for k in range(50):
        seg = res.tau[period == k, 0]
        assert seg.size >= 4 and np.all(seg == seg[0])
        i = np.argmin(np.abs(res.t - k * 1e-3))
        assert seg[0] == pytest.approx(-0.5 * (res.x[i, 0] - 0.3) - 0.05 * res.x[i, rig.nq],
                                       rel=1e-12)
    assert len(np.unique(res.tau[:, 0])) == 50


def test_saturation_clips_to_torque_limit(rig):
    res = simulate(rig, 0.01, torque=3.0, saturate=True)
    assert np.all(res.tau == rig.arm.links[0].torque_limit)


def test_joint_motion_prescribed_and_drive_torque_does_the_work(rig):
    T = 0.5

    def motion(t):
        s = np.pi * t / T
        return [0.4 * (1 - np.cos(s))], [0.4 * np.pi / T * np.sin(s)], \
            [0.4 * (np.pi / T) ** 2 * np.cos(s)]

    res = simulate(rig, T, joint_motion=motion, output_dt=2.5e-4, rtol=1e-10, atol=1e-12)
    assert res.success
    ref = np.array([np.concatenate(motion(t))[:2] for t in res.t])
    assert np.array_equal(res.x[:, 0], ref[:, 0])
    assert np.array_equal(res.x[:, rig.nq], ref[:, 1])
    assert np.max(np.abs(res.tip_deflection)) > 1e-4
    # work of the drive = energy gained + joint friction loss (no structural damping)
    dth = res.x[:, rig.nq]
    power = res.tau[:, 0] * dth - rig.arm.links[0].joint_friction * dth**2
    work = np.trapezoid(power, res.t)
    gain = res.total_energy[-1] - res.total_energy[0]
    assert work == pytest.approx(gain, rel=2e-4, abs=1e-9)


def test_joint_motion_returning_only_angles_is_refused(rig):
    # one value for a one-joint arm once stood for angle, rate and acceleration alike (a
    # torque's single value is repeated for every joint; a motion's three values differ)
    with pytest.raises(ModelInputError,
                       match=r"returned 1 values; the model needs 3 \(angles, rates and "
                             r"accelerations"):
        simulate(rig, 0.1, joint_motion=lambda t: [0.1])


def test_joint_motion_samples_match_the_callable(rig):
    """(times, angles) samples become a C2 spline inside the integrator: same response as the
    analytic callable to the spline's interpolation error, and the pose is held at the end."""
    T = 0.5

    def motion(t):
        if t >= T:
            return [0.8], [0.0], [0.0]
        s = np.pi * t / T
        return [0.4 * (1 - np.cos(s))], [0.4 * np.pi / T * np.sin(s)], \
            [0.4 * (np.pi / T) ** 2 * np.cos(s)]

    ts = np.linspace(0.0, T, 201)
    angles = np.array([motion(t)[0] for t in ts])
    kw = dict(output_dt=1e-3, rtol=1e-10, atol=1e-12)
    ref = simulate(rig, 0.6, joint_motion=motion, **kw)
    res = simulate(rig, 0.6, joint_motion=(ts, angles), **kw)
    assert res.success and ref.success
    assert np.max(np.abs(res.x[:, 0] - ref.x[:, 0])) < 1e-9
    assert np.max(np.abs(res.x[:, rig.nq] - ref.x[:, rig.nq])) < 1e-6
    scale = np.max(np.abs(ref.tip_deflection))
    assert np.max(np.abs(res.tip_deflection - ref.tip_deflection)) < 1e-3 * scale
    # the spline's end acceleration is not the motion's (angles alone do not fix it): skip t=0
    assert np.max(np.abs(res.tau[1:] - ref.tau[1:])) < 2e-3 * np.max(np.abs(ref.tau))
    after = res.t > T + 1e-9
    assert np.all(res.x[after, 0] == pytest.approx(0.8)) and np.all(res.x[after, rig.nq] == 0)


def test_joint_motion_as_casadi_function_matches_the_callable(rig):
    """A casadi.Function t -> [θ; θ̇; θ̈] is evaluated inside the integrator: the same
    response as the Python callable (the spin-up profile in both forms)."""
    f = profiles.spin_up(8.0, 0.3, casadi=True)
    py = profiles.spin_up(8.0, 0.3)
    for t in (0.1, 0.29, 0.3, 0.5):
        np.testing.assert_allclose(np.array(f(t)).ravel(), np.concatenate(py(t)), rtol=1e-14)
    kw = dict(output_dt=1e-3, method="cvodes", rtol=1e-10, atol=1e-12)
    a = simulate(rig, 0.5, joint_motion=f, **kw)
    b = simulate(rig, 0.5, joint_motion=py, **kw)
    assert a.success and b.success
    np.testing.assert_allclose(a.x, b.x, rtol=1e-6, atol=1e-7)  # to the integration tolerance
    np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=1e-7 * np.max(np.abs(b.tau)))
    with pytest.raises(ModelInputError) as info:
        simulate(rig, 0.1, joint_motion=ca.Function("bad", [ca.SX.sym("t")], [ca.SX(1.0)]))
    assert "3 values" in str(info.value)


@pytest.mark.parametrize("samples,part", [
    (([0.0, 0.1, 0.2], [[0.0], [0.1], [0.2]]), "at least 4 times"),
    (([0.0, 0.1, 0.1, 0.3], [0.0, 0.1, 0.2, 0.3]), "strictly increasing"),
    (([0.0, 0.1, 0.2, 0.3], [0.0, np.nan, 0.2, 0.3]), "NaN"),
    (([0.1, 0.2, 0.3, 0.4], [0.0, 0.1, 0.2, 0.3]), "start at t <= 0"),
    (([0.0, 0.1, 0.2, 0.3],), "(times, angles)"),
])
def test_bad_joint_motion_samples(rig, samples, part):
    with pytest.raises(ModelInputError) as info:
        simulate(rig, 0.1, joint_motion=samples)
    assert part in str(info.value)


@pytest.mark.parametrize("method,opts", [("idas", {}), ("adams", {}),
                                         ("rosenbrock", {"step_size": 2e-4}),
                                         ("rk4", {"step_size": 2e-5})])
def test_other_methods_agree_with_cvodes(rig, method, opts):
    kw = dict(x0=np.zeros(rig.nx), torque=0.01, output_dt=0.01)
    ref = simulate(rig, 0.1, rtol=1e-10, atol=1e-12, **kw)
    res = simulate(rig, 0.1, method=method, **opts, **kw)
    assert res.success and res.stats["method"] == method
    assert np.max(np.abs(res.q - ref.q)) < 1e-5 * np.max(np.abs(ref.q))


def test_deterministic(paper2):
    a = simulate(paper2, 0.05, torque=lambda t, x: [np.sin(20 * t)])
    b = simulate(paper2, 0.05, torque=lambda t, x: [np.sin(20 * t)])
    c = simulate(paper2, 0.05, torque=([0.0, 0.02], [1.0, -1.0]))
    d = simulate(paper2, 0.05, torque=([0.0, 0.02], [1.0, -1.0]))
    assert np.array_equal(c.x, d.x) and np.array_equal(c.tau, d.tau)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.tau, b.tau) and a.steps == b.steps


def test_sixteen_elements_with_defaults():
    m = FlexibleArmModel("paper", elements=16)
    res = simulate(m, 0.01)
    assert res.success, res.message
    assert res.t.size == 11 and np.all(np.isfinite(res.x))


def test_output_grid_default_and_spacing(paper2):
    res = simulate(paper2, 0.0105, output_dt=1e-3)
    assert res.t.size == 12 and res.t[-1] == 0.0105 and np.diff(res.t).max() <= 1e-3
    assert simulate(paper2, 0.01).t.size == 11


# ----------------------------------------------------------------------- failures
def test_absurd_torque_blows_up_with_time_in_message(rig):
    """The paper's unstiffened model diverges when spun far above its first frequency; the
    stiffened default stays bounded (centrifugal stiffening) and is not a blow-up case."""
    rig = FlexibleArmModel("lab-rig", elements=2, geometric_stiffening=False)
    res = simulate(rig, 1.0, torque=1e4)
    assert not res.success
    assert "t = " in res.message and "exceeds" in res.message
    assert res.t[-1] < 1.0 and np.all(np.isfinite(res.x))
    assert res.x.shape[0] == res.t.size == res.tau.shape[0]


def test_integrator_failure_is_reported_not_raised(rig):
    res = simulate(rig, 0.2, torque=lambda t, x: np.nan if t > 0.05 else 0.01)
    assert not res.success
    assert "integrator failed between t = 0.05 s" in res.message
    assert "torque(t, x) returned NaN" in res.message
    assert res.t[-1] == pytest.approx(0.05)


def test_digital_controller_nan_stops_the_run(rig):
    res = simulate(rig, 0.01, controller=lambda t, x: np.nan if t > 0.0045 else 0.0,
                   control_period=1e-3)
    assert not res.success and "returned NaN or Inf at t = 0.005 s" in res.message
    assert res.t[-1] == pytest.approx(0.005) and np.all(np.isfinite(res.tau))


def test_unstable_explicit_method_stops(paper2):
    m = FlexibleArmModel("paper", elements=6)
    res = simulate(m, 0.2, method="rk4", step_size=1e-3)
    assert not res.success and "t = " in res.message


def test_user_exception_propagates(rig):
    with pytest.raises(ZeroDivisionError):
        simulate(rig, 0.1, torque=lambda t, x: 1 / 0 if t > 0.02 else 0.0)


@pytest.mark.parametrize("kwargs", [
    {"t_final": -1.0}, {"t_final": float("nan")}, {"x0": [1.0, 2.0]}, {"x0": [np.nan]},
    {"x0": "abc"}, {"method": "euler"}, {"rtol": 0.0}, {"output_dt": 0.0},
    {"torque": [1.0, 2.0]}, {"torque": ([0.0, 1.0], [1.0])}, {"torque": ([1.0, 0.0], [1, 2])},
    {"torque": 1.0, "controller": lambda t, x: 0.0}, {"control_period": 1e-3},
    {"controller": lambda t, x: 0.0, "control_period": -1.0}, {"hold": "cubic"},
    {"torque": lambda t, x: [1.0, 2.0]}, {"joint_motion": lambda t: ([0.0], [0.0])},
    {"controller": 3.0}, {"torque": "strong"}, {"step_size": -1.0, "method": "rk4"},
])
def test_bad_inputs_raise_one_line_model_input_error(rig, kwargs):
    kw = {"t_final": 0.01, **kwargs}
    with pytest.raises(ModelInputError) as info:
        simulate(rig, **kw)
    msg = str(info.value)
    assert msg and "\n" not in msg and "Traceback" not in msg


def test_bad_model_raises():
    with pytest.raises(ModelInputError):
        simulate("paper", 1.0)


def test_tolerances_and_steps_that_would_be_ignored_or_meaningless_are_refused(rig):
    with pytest.raises(ModelInputError, match=r"rtol = 1.0 is not allowed: must be at most 0.01"):
        simulate(rig, 0.01, rtol=1.0)
    with pytest.raises(ModelInputError, match="step_size = 0.0005 is not allowed: method "
                                              "'radau5' chooses its own steps"):
        simulate(rig, 0.01, step_size=5e-4)
    assert simulate(rig, 0.01, method="rk4", step_size=5e-4).success
