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
