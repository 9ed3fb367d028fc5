"""Direct-collocation planning: convergence across element counts, the rigid-arm bound, and
clear errors for infeasible or malformed requests, and the replay verification of a plan on a
finer model (benchmarks/README.md has the planning grid's figures)."""
import math

import numpy as np
import pytest

import flexarm_ocp as fa
from flexarm_ocp.planning import PlanInputError, plan, rigid_minimum_time


@pytest.mark.parametrize("elements", [1, 2, 4, 8])
def test_seed_arm_plan_converges_for_every_element_count(elements):
    model = fa.FlexibleArmModel("paper", elements=elements)
    p = plan(model, goal=np.pi / 2, duration=1.0, verify=False,
             grid=fa.Grid(intervals=50, elements=None))   # this count, not a converged one
    assert p.success, p.message
    assert p.iterations < 50
    # rest-to-rest: the plan starts and ends at the static equilibria of its planning model
    # (the modes the grid resolves), at rest; the truncated modes change the static sag
    # (1.3 % at the tip with the single mode N = 50 resolves)
    eq_s = model.static_equilibrium(0.0)
    x0, xT = p.sample([0.0, p.duration])[0]
    pm_eq = p.planning_model.static_equilibrium(0.0)
    np.testing.assert_allclose(x0[:model.nq], p.coordinate_map @ pm_eq.q, atol=1e-12)
    tip = model.elastic_slices[0].stop - 2
    assert abs(x0[tip] / eq_s.q[tip] - 1) < 2e-2
    assert abs(xT[0] - np.pi / 2) < 1e-9 and np.max(np.abs(xT[model.nq:])) < 1e-6
    assert np.max(np.abs(p.tau)) <= 100.0 + 1e-6
    # holding torque at the start: the planning model's exactly; the user model's up to the
    # truncated modes' share of the sag (with stiffening the sag moves the centre of mass in)
    assert abs(p.tau_knots[0, 0] - pm_eq.tau[0]) < 1e-9
    assert abs(p.tau_knots[0, 0] / eq_s.tau[0] - 1) < 1e-5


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


@pytest.mark.slow
def test_seed_arm_headline_residual_vibration_against_rigid_plan():
    """8 elements, 90 deg in 1 s under gravity: replayed on 16 elements of the same model,
    joint angles tracked to 1e-3 rad and the tip at T within 1 mm; on the geometrically exact
    model (the default verification) at least 100x less residual vibration than the rigid
    arm's plan, the joints tracked to 3e-3 rad and the tip at T within 2.5 mm (measured on the
    refined mesh 1.8e-3 rad and 1.6 mm: the open-loop replay sees the planning model's
    kinematics error at the 10 % deflection bound, about (w/L)^3 L = 1 mm)."""
    model = fa.FlexibleArmModel("paper", elements=8)
    p = plan(model, goal=np.pi / 2, duration=1.0)
    assert p.success, p.message
    same = p.floating_frame_replay
    assert same.tracking_error < 1e-3 and same.final_tip_error < 1e-3
    assert p.vibration_ratio > 100, p.summary()
    assert p.tracking_error < 3e-3 and p.final_tip_error < 2.5e-3


def test_minimum_time_respects_rigid_bound_and_saturates():
    model = fa.FlexibleArmModel("lab-rig", elements=2)
    # the torque-limited minimum time: without the deflection bound (with it, the lab rig's
    # bound of 10 % of its length is what limits a 90 degree move; test_api_vocabulary.py)
    p = plan(model, goal=np.pi / 2, free_time=True, intervals=50, verify=False,
             limits=fa.Limits(deflection=math.inf))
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


def _paper(elements=2):
    return fa.FlexibleArmModel("paper", elements=elements)


def test_torque_rate_limit_is_respected_and_binds():
    model = _paper()
    free = plan(model, goal=np.pi / 2, duration=1.0, intervals=50, verify=False)
    rate_free = np.max(np.abs(np.diff(free.tau_knots[:, 0]) / np.diff(free.t_knots)))
    limit = 0.5 * rate_free
    p = plan(model, goal=np.pi / 2, duration=1.0, intervals=50, torque_rate_limit=limit,
             verify=False)
    assert p.success, p.message
    # the torque is a state with rate u: piecewise polynomial, its rate bounded on the knots
    t = np.linspace(0.0, p.duration, 2001)
    _, tau = p.sample(t)
    rate = np.abs(np.diff(tau[:, 0]) / np.diff(t))
    assert rate.max() <= limit * 1.02
    assert rate.max() >= 0.9 * limit            # active: the unconstrained plan exceeds it
    assert p.objective >= free.objective


def test_angle_limits_hold_along_the_motion():
    """An upper angle limit just above the goal (a quarter of the unconstrained plan's
    overshoot) holds along the whole motion; a goal outside the limits is refused."""
    model = fa.FlexibleArmModel("lab-rig", elements=2)
    T = 2.0 * rigid_minimum_time(model, np.pi / 2)
    free = plan(model, goal=np.pi / 2, duration=T, intervals=50, verify=False)
    t = np.linspace(0.0, T, 1001)
    over = free.sample(t)[0][:, 0].max() - np.pi / 2
    lim = [[-0.01, np.pi / 2 + 0.25 * max(over, 0.0)]]
    p = plan(model, goal=np.pi / 2, duration=T, intervals=50, angle_limits=lim, verify=False)
    assert p.success, p.message
    th = p.sample(t)[0][:, 0]
    assert th.min() >= lim[0][0] - 1e-6 and th.max() <= lim[0][1] + 1e-4
    with pytest.raises(PlanInputError) as info:
        plan(model, goal=np.pi / 2, duration=T, angle_limits=[[0.0, 1.0]], verify=False)
    assert "limit" in str(info.value)


def test_warm_start_from_an_earlier_plan_converges_faster():
    model = _paper(4)
    first = plan(model, goal=np.pi / 2, duration=1.0, intervals=50, verify=False)
    again = plan(model, goal=np.pi / 2, duration=1.0, intervals=50, verify=False,
                 warm_start=first)
    assert again.success and again.iterations <= max(2, first.iterations // 2)
    assert again.objective == pytest.approx(first.objective, rel=1e-6)
    near = plan(model, goal=0.95 * np.pi / 2, duration=1.0, intervals=50, verify=False,
                warm_start=first)
    assert near.success and near.iterations <= first.iterations


@pytest.mark.slow
def test_warm_start_on_the_same_grid_starts_at_the_earlier_solution():
    """The warm plan's own variables are the initial point (its accelerations solve the
    dynamics); resampling its polynomials started at a constraint violation of 8e4."""
    model = _paper(4)
    fast = fa.Limits(deflection=math.inf)   # 0.5 s bends the link beyond the default bound
    first = plan(model, goal=np.pi / 2, duration=0.5, intervals=50, verify=False, limits=fast)
    again = plan(model, goal=np.pi / 2, duration=0.5, intervals=50, verify=False,
                 warm_start=first, max_iter=0, limits=fast)
    assert first.success and again.max_violation < 1e-2
    # another duration: the plan mapped onto it, q(t) = q_w(s t), rates × s, accelerations × s²
    # (the inverse scaling started at 8e3)
    longer = plan(model, goal=np.pi / 2, duration=0.55, intervals=50, verify=False,
                  warm_start=first, max_iter=0, limits=fast)
    assert longer.max_violation < 5.0


@pytest.mark.slow
def test_minimum_time_is_not_longer_than_a_feasible_fixed_duration():
    """Seed arm, 4 elements: 1.1 T_min is feasible with fixed duration, so minimum time must
    find no more than that (with the old elastic weight it stopped at 1.153 T_min)."""
    model = _paper(4)
    T_r = rigid_minimum_time(model, np.pi / 2)
    unbounded = fa.Limits(deflection=math.inf)   # the torque-limited problem
    fixed = plan(model, goal=np.pi / 2, duration=1.1 * T_r, intervals=50, verify=False,
                 baseline=False, limits=unbounded)
    assert fixed.success, fixed.message
    free = plan(model, goal=np.pi / 2, free_time=True, intervals=50, verify=False,
                baseline=False, limits=unbounded)
    assert free.success, free.message
    assert T_r <= free.duration <= 1.1 * T_r


@pytest.mark.slow
def test_infeasible_duration_names_the_shortest_plan_found():
    """Lab rig at 1.05x the rigid bound is below its flexible minimum time (~1.09x with
    stiffening): the failure names the shortest duration the continuation converged at,
    longer than the request.  Without the deflection bound (with it, the lab rig's minimum
    time is 0.50 s = 1.8x)."""
    model = fa.FlexibleArmModel("lab-rig", elements=2)
    T_r = rigid_minimum_time(model, np.pi / 2)
    p = plan(model, goal=np.pi / 2, duration=1.05 * T_r, intervals=50, verify=False,
             limits=fa.Limits(deflection=math.inf))
    assert not p.success and not p.converged
    assert 1.05 * T_r < p.shortest_found < 1.3 * T_r
    assert f"{p.shortest_found:.4g} s" in p.message
    assert p.summary()["shortest_found_s"] == pytest.approx(p.shortest_found)


@pytest.mark.slow
def test_cli_failed_plan_reports_on_stderr_and_writes_nothing(tmp_path, capsys):
    from flexarm_ocp.cli import main
    model = fa.FlexibleArmModel("lab-rig", elements=2)
    T_r = rigid_minimum_time(model, np.pi / 2)
    out = tmp_path / "plan.csv"
    out.write_text("keep")
    code = main(["plan", "lab-rig", "--elements", "2", "--intervals", "50", "--goal", "90deg",
                 "--duration", f"{1.05 * T_r:.6f}", "--no-verify", "--quiet", "--out", str(out)])
    cap = capsys.readouterr()
    assert code == 1 and cap.out == "" and out.read_text() == "keep"
    assert "flexarm plan: " in cap.err and "infeasible" in cap.err
    assert "the shortest duration that converged" in cap.err


def test_plan_npz_and_csv_round_trip(tmp_path):
    import json
    p = plan(_paper(1), goal=np.pi / 2, duration=1.0, intervals=30, verify=False)
    p.to_npz(tmp_path / "plan.npz")
    d = np.load(tmp_path / "plan.npz")
    np.testing.assert_array_equal(d["tau_knots"], p.tau_knots)
    np.testing.assert_array_equal(d["x"], p.x)
    assert list(d["state_names"]) == p.model.state_names
    assert json.loads(str(d["summary"]))["iterations"] == p.iterations
    p.to_csv(tmp_path / "plan.csv")
    back = fa.read_trajectory_csv(tmp_path / "plan.csv")
    x, tau = p.sample(back["t"])
    np.testing.assert_allclose(back["x"], x, atol=1e-12)
    np.testing.assert_allclose(back["tau"], tau, atol=1e-12)


@pytest.mark.parametrize("free_time", [False, True])
@pytest.mark.slow
def test_assembled_derivatives_equal_casadi_ad(free_time):
    """The per-interval Hessian, constraint Jacobian and gradient handed to IPOPT equal
    CasADi's AD of the whole NLP at a random point (fixed and free time)."""
    import casadi as ca
    model = fa.FlexibleArmModel("two-link", elements=1)
    goal = np.full(2, 0.5)
    kw = {"free_time": True} if free_time else {"duration": 3 * rigid_minimum_time(model, goal)}
    p = plan(model, goal=goal, intervals=6, verify=False, baseline=False, **kw)
    tr = p.solver_outcome.transcription
    rng = np.random.default_rng(1)
    x, lam_f, lam_g = rng.normal(size=tr.layout.n), 0.7, rng.normal(size=tr.ng)
    none = ca.DM(0, 1)
    L = lam_f * tr.J + ca.dot(ca.MX(lam_g), tr.g)
    ref = ca.Function("ref", [tr.w], [ca.triu(ca.hessian(L, tr.w)[0]),
                                      ca.jacobian(tr.g, tr.w), ca.gradient(tr.J, tr.w)])(x)
    H = tr.hessian()(x, none, lam_f, lam_g)
    _, Jg = tr.jacobian()(x, none)
    _, gf = tr.gradient()(x, none)
    for mine, theirs in ((H, ref[0]), (Jg, ref[1]), (gf, ref[2])):
        a, b = np.array(ca.densify(mine)), np.array(ca.densify(theirs))
        assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.max(np.abs(b)))


def test_warm_start_across_planning_mode_counts():
    """A plan with other planning coordinates (another mode count) still warm-starts: its
    states are carried over through the user coordinates."""
    model = _paper(4)
    one = plan(model, goal=np.pi / 2, duration=1.0, intervals=40, verify=False, plan_modes=1)
    cold = plan(model, goal=np.pi / 2, duration=1.0, intervals=40, verify=False, plan_modes=2)
    warm = plan(model, goal=np.pi / 2, duration=1.0, intervals=40, verify=False, plan_modes=2,
                warm_start=one)
    assert one.planning_model.nq != warm.planning_model.nq and warm.success
    assert warm.objective == pytest.approx(cold.objective, rel=1e-6)
    # a model with fewer elements plans on the warm start's (the counts are a minimum);
    # one with more cannot start from it
    coarse = plan(fa.FlexibleArmModel("paper", elements=2), goal=np.pi / 2, duration=1.0,
                  intervals=40, verify=False, warm_start=one)
    assert coarse.success and coarse.model is one.model
    with pytest.raises(PlanInputError) as info:
        plan(fa.FlexibleArmModel("paper", elements=8), goal=np.pi / 2, duration=1.0,
             intervals=40, verify=False, warm_start=one)
    assert "same coordinates" in str(info.value)


@pytest.mark.slow
def test_replay_hold_is_used_and_checked():
    p = plan(_paper(1), goal=np.pi / 2, duration=1.0, intervals=30, replay_hold=1.0,
             baseline=False)
    assert p.replay_hold == 1.0
    assert p.replay.simulation.t[-1] <= p.duration + 1.0 + 1e-9
    with pytest.raises(PlanInputError):
        plan(_paper(1), goal=np.pi / 2, duration=1.0, replay_hold=-1.0)


@pytest.mark.slow
def test_durations_near_the_rigid_bound_fail_with_a_hint():
    """Just above the rigid bang-bang minimum time: refused as input (exit 2) when even the
    rigid arm with continuous torques cannot make it, or a solver failure whose message names
    the bound and suggests free time."""
    model = fa.FlexibleArmModel("lab-rig", elements=1)
    T = rigid_minimum_time(model, np.pi / 2)
    with pytest.raises(PlanInputError) as info:
        plan(model, goal=np.pi / 2, duration=1.05 * T, intervals=20, verify=False)
    assert "within 10 %" in str(info.value) and "rigid-arm minimum time" in str(info.value)
    p = plan(model, goal=np.pi / 2, duration=1.1 * T, intervals=20, verify=False)
    assert not p.success
    assert "free time" in p.message and "rigid-arm minimum time" in p.message


def test_minimum_time_with_payload_and_stiffening_converges_quickly():
    """The stiffened lab rig with a 0.1 kg payload: a cold minimum-time solve took ~400
    IPOPT iterations; through the fixed-duration first step it takes tens, to the same
    duration, above the rigid bound."""
    arm = fa.load_arm("lab-rig")
    model = fa.FlexibleArmModel(arm.replace(payload=fa.Payload(mass=0.1)), elements=2,
                                geometric_stiffening=True)
    p = plan(model, goal=np.pi / 2, free_time=True, intervals=50, verify=False,
             baseline=False, limits=fa.Limits(deflection=math.inf))   # torque-limited
    assert p.success, p.message
    assert p.iterations < 80
    assert p.duration >= p.rigid_min_time
    assert p.duration == pytest.approx(0.61139, rel=1e-3)   # the cold solve's optimum
