"""Direct-collocation planning: convergence across element counts, the rigid-arm bound, and
clear errors for infeasible or malformed requests.  (The replay verification is exercised in
the benchmarks; see issue 6 for its status.)"""
import numpy as np
import pytest

import flexarm_ocp as fa
from flexarm_ocp.plan import PlanInputError, plan, rigid_minimum_time


@pytest.mark.parametrize("elements", [1, 2, 4, 8])
def test_seed_arm_plan_converges_for_every_element_count(elements):
    model = fa.FlexibleArmModel("paper", elements=elements)
    p = plan(model, goal=np.pi / 2, duration=1.0, intervals=50, verify=False)
    assert p.success, p.message
    assert p.iterations < 50
    # rest-to-rest: the plan starts and ends at the static equilibria of its planning model
    # (the modes the grid resolves), at rest; the truncated modes change the static sag
    # (1.3 % at the tip with the single mode N = 50 resolves)
    eq_s = model.static_equilibrium(0.0)
    x0, xT = p.sample([0.0, p.duration])[0]
    pm_eq = p._pm.static_equilibrium(0.0)
    np.testing.assert_allclose(x0[:model.nq], p._to_user @ pm_eq.q, atol=1e-12)
    tip = model.elastic_slices[0].stop - 2
    assert abs(x0[tip] / eq_s.q[tip] - 1) < 2e-2
    assert abs(xT[0] - np.pi / 2) < 1e-9 and np.max(np.abs(xT[model.nq:])) < 1e-6
    assert np.max(np.abs(p.tau)) <= 100.0 + 1e-6
    assert abs(p.tau_knots[0, 0] - eq_s.tau[0]) < 1e-9      # holding torque at the start


def test_reduced_and_two_link_plans_converge():
    for model in (fa.FlexibleArmModel("paper", elements=8, modes=2),
                  fa.FlexibleArmModel("lab-rig", elements=4),
                  fa.FlexibleArmModel("two-link", elements=2)):
        goal = np.full(model.n_joints, np.pi / 2)
        T = 3.0 * rigid_minimum_time(model, goal)
        p = plan(model, goal=goal, duration=T, intervals=50, verify=False)
        assert p.success, (model, p.message)


def test_rigid_minimum_time_matches_bang_bang_formula():
    """Horizontal plane, constant inertia: T = 2 sqrt(Δθ J / τmax)."""
    model = fa.FlexibleArmModel("lab-rig", elements=2)
    J = 0.155 * 0.419**3 / 3 + 2.08e-3
    # friction lengthens the bang-bang time slightly; remove it for the closed form
    model = fa.FlexibleArmModel(model.arm.with_link(0, joint_friction=0.0), elements=2)
    T = rigid_minimum_time(model, np.pi / 2)
    assert T == pytest.approx(2 * np.sqrt(np.pi / 2 * J / 0.5), rel=2e-3)


def test_too_short_duration_is_reported_with_the_bound():
    model = fa.FlexibleArmModel("paper", elements=2)
    with pytest.raises(PlanInputError, match=r"rigid-arm minimum time .* is 0\.3\d+ s"):
        plan(model, goal=np.pi / 2, duration=0.2, verify=False)


@pytest.mark.parametrize("kwargs,part", [
    (dict(goal=[1.0, 2.0], duration=1.0), "joints"),
    (dict(goal=np.nan, duration=1.0), "finite"),
    (dict(goal=1.0), "duration is missing"),
    (dict(goal=1.0, duration=-1.0), "duration"),
    (dict(goal=1.0, duration=1.0, intervals=1), "intervals"),
    (dict(goal=1.0, duration=1.0, scheme="euler"), "radau"),
    (dict(goal=2.0, duration=1.0, angle_limits=[-1.0, 1.0]), "outside its limits"),
    (dict(goal=0.0, duration=1.0), "nothing to plan"),
])
def test_bad_requests_raise_one_line_errors(kwargs, part):
    model = fa.FlexibleArmModel("paper", elements=1)
    with pytest.raises(PlanInputError) as info:
        plan(model, verify=False, **kwargs)
    assert part in str(info.value) and "\n" not in str(info.value)


def test_seed_arm_headline_residual_vibration_against_rigid_plan():
    """8 elements, 90 deg in 1 s under gravity, replayed on 16 elements: at least 100x less
    residual vibration than the rigid arm's plan, joint angles tracked to 1e-3 rad."""
    model = fa.FlexibleArmModel("paper", elements=8)
    p = plan(model, goal=np.pi / 2, duration=1.0)
    assert p.success, p.message
    assert p.tracking_error < 1e-3
    assert p.vibration_ratio > 100, p.summary()
    assert p.final_tip_error < 1e-3


def test_minimum_time_respects_rigid_bound_and_saturates():
    model = fa.FlexibleArmModel("lab-rig", elements=2)
    p = plan(model, goal=np.pi / 2, free_time=True, intervals=50, verify=False)
    assert p.success, p.message
    assert p.duration >= p.rigid_min_time * (1 - 1e-3)
    saturated = np.mean(np.abs(p.tau_knots[:, 0]) > 0.95 * 0.5)
    assert saturated > 0.5  # the torque limit is active over most of the motion


def test_cli_plan_json_and_exit_codes(tmp_path, capsys):
    from flexarm_ocp.cli import main
    out = tmp_path / "plan.csv"
    code = main(["plan", "--goal", "90deg", "--elements", "2", "--intervals", "40",
                 "--no-verify", "--json", "--out", str(out)])
    captured = capsys.readouterr()
    import json
    data = json.loads(captured.out)
    assert code == 0 and data["success"] and out.exists()
    for key in ("status", "iterations", "build_time_s", "solve_time_s", "duration_s",
                "max_torque_nm", "residual_vibration_m", "rigid_residual_vibration_m"):
        assert key in data
    assert out.read_text().splitlines()[0].startswith("t,theta1,dtheta1")
    out.write_text("keep")
    code = main(["plan", "--goal", "90deg", "--duration", "0.1", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "minimum time" in err and out.read_text() == "keep"
    assert len(err.strip().splitlines()) == 1
