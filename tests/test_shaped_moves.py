"""Shaped moves and sensitivity curves on the finite-element arm, against input-shaping theory
(docs/validation.md §V24)."""
import json

import numpy as np
import pytest

import flexarm_ocp as fa
from flexarm_ocp.core.errors import ArmConfigError
from flexarm_ocp.model.parameters import set_parameter
from flexarm_ocp.planning import PlanInputError
from flexarm_ocp.shaping import vibration_modes

GOAL = np.pi / 2


@pytest.fixture(scope="module")
def rig():
    return fa.FlexibleArmModel(fa.load_arm("lab-rig"))


@pytest.fixture(scope="module")
def zv(rig):
    return fa.shaped_move(rig, GOAL, kind="zv", duration=0.8, baseline=False)


@pytest.fixture(scope="module")
def unshaped(rig, zv):
    # the same quintic without the shaper: the base move of the ZV move
    return fa.shaped_move(rig, GOAL, kind="none", duration=zv.duration - zv.shaper.duration,
                          baseline=False)


def test_vibration_modes_match_the_free_joint_modal_analysis(rig):
    # without friction and damping the poles are ±iω of the undamped modal analysis
    plain = fa.FlexibleArmModel(rig.arm.with_link(0, joint_friction=0.0, damping=0.0))
    w, z = vibration_modes(plain, [GOAL], 2)
    assert w == pytest.approx(plain.natural_frequencies(angles=[GOAL])[:2], rel=1e-8)
    assert z == pytest.approx([0, 0], abs=1e-8)
    # with them, each mode is damped (joint friction couples into the first)
    w, z = vibration_modes(rig, [GOAL], 2)
    assert np.all((z > 0) & (z < 0.2))


@pytest.mark.slow
def test_shaped_move_is_rest_to_rest_and_verified(rig, zv, unshaped):
    assert zv.success and zv.verified and zv.kind == "zv-shaped"
    assert zv.duration == pytest.approx(0.8)
    assert zv.t_knots[0] == 0 and zv.t_knots[-1] == pytest.approx(0.8)
    # horizontal arm: no holding torque at either end, the move lands on the goal
    assert np.abs(zv.tau_knots[[0, -1]]).max() < 1e-9
    assert zv.angles_at(0.8) == pytest.approx([GOAL], abs=0.02)
    assert zv.final_tip_error < 0.01
    # at the design frequency the shaper removes nearly all of the base move's vibration
    assert zv.residual_vibration < 0.03 * unshaped.residual_vibration


@pytest.mark.slow
@pytest.mark.parametrize("change", ["-20%", "+25%"])
def test_residual_ratio_follows_the_shapers_V_off_design(rig, zv, unshaped, change):
    # linear theory: every mode's residual vibration is the base move's times V(ω, ζ); on the
    # FE arm with its higher modes and nonlinearity the ratio agrees to 20 %
    shaped = fa.sensitivity(zv, "links[0].EI", [change]).residual_vibration[0]
    base = fa.sensitivity(unshaped, "links[0].EI", [change]).residual_vibration[0]
    w, z = vibration_modes(fa.FlexibleArmModel(set_parameter(rig.arm, "links[0].EI", change)),
                           [GOAL], 1)
    assert shaped / base == pytest.approx(zv.shaper.residual_vibration(w[0], z[0]), rel=0.2)


@pytest.mark.slow
def test_sensitivity_at_the_nominal_value_is_the_plans_own_replay(zv):
    s = fa.sensitivity(zv, "payload.mass", [0.0, "x1"])
    assert s.values.tolist() == [0.0, 0.0] and s.nominal == 0.0
    # the sensitivity replays on the floating-frame model: the move's secondary figure
    assert s.residual_vibration == pytest.approx(zv.floating_frame_residual_vibration,
                                                 rel=1e-6)
    assert s.frequency_ratio == pytest.approx([1.0, 1.0])
    fig = fa.plot_sensitivity([s], against="frequency", relative_to=1e-3)
    assert len(fig.axes[0].lines) == 2


@pytest.mark.slow
def test_shaped_move_files_and_summary(zv, tmp_path):
    zv.to_csv(tmp_path / "zv.csv")
    t, x, tau = zv.fine_grid()
    assert np.allclose(tau, np.column_stack([np.interp(t, zv.t_knots, zv.tau_knots[:, 0])]))
    s = zv.summary()
    assert s["kind"] == "zv-shaped" and s["status"] == "success"
    assert fa.read_trajectory_csv(tmp_path / "zv.csv")["t"][-1] == pytest.approx(0.8)


@pytest.mark.slow
def test_bad_requests(rig, zv):
    with pytest.raises(PlanInputError, match="shaper alone lasts"):
        fa.shaped_move(rig, GOAL, kind="zvd", duration=0.1)
    with pytest.raises(fa.FlexarmError, match="kind"):
        fa.shaped_move(rig, GOAL, kind="zz", duration=1.0)
    with pytest.raises(ArmConfigError, match="does not exist"):
        fa.sensitivity(zv, "links[1].EI", [1.0])
    with pytest.raises(ArmConfigError, match="not allowed"):
        fa.sensitivity(zv, "links[0].EI", [0.1, -1.0])
    slow = fa.shaped_move(rig, GOAL, kind="zv", duration=0.8, torque_limit=0.01,
                          verify=False)
    assert not slow.success and "torque limit" in slow.message


@pytest.mark.slow
def test_cli_plan_baseline_and_sensitivity(tmp_path, capsys):
    from flexarm_ocp.cli import main
    plan_csv = tmp_path / "plan.csv"
    assert main(["plan", "lab-rig", "--goal", "90deg", "--duration", "0.8", "--baseline",
                 "zvd", "--quiet", "--json", "--out", str(plan_csv)]) == 0
    report = json.loads(capsys.readouterr().out)
    base = report["baseline"]
    assert base["kind"] == "zvd-shaped" and base["success"]
    assert report["residual_vibration_m"] < base["residual_vibration_m"] < 1e-3
    assert main(["sensitivity", str(plan_csv), "--arm", "lab-rig", "--vary",
                 "payload.mass=0:0.02", "--count", "3", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["values"] == pytest.approx([0.0, 0.01, 0.02])
    # the CSV holds the torques sampled at T/1000 (linear between), not the plan's knots
    assert s["residual_vibration_m"][0] == pytest.approx(
        report["floating_frame_residual_vibration_m"], rel=0.1)
    assert s["residual_vibration_m"][2] > 100 * s["residual_vibration_m"][0]


@pytest.mark.parametrize("argv, says", [
    (["--vary", "links[3].EI=1:2"], "does not exist"),
    (["--vary", "payload.mass"], "--vary"),
    (["--vary", "payload.mass=0.1:0.0"], "LO < HI"),
    (["--vary", "payload.mass=a:b"], "not allowed"),
    (["--vary", "payload.mass=0:1", "--count", "0"], "--count"),
    (["--vary", "payload.mass=0:1", "--plot", "s.xyz"], "--plot"),
])
def test_cli_sensitivity_bad_input(argv, says, tmp_path, capsys):
    from battery import judge
    (tmp_path / "move.csv").write_text("t,theta1,tau1\n0,0,0.1\n0.5,1,0\n")
    judge(["sensitivity", "move.csv", "--arm", "lab-rig", *argv], tmp_path, capsys, says=says)


def test_cli_sensitivity_needs_named_columns(tmp_path, capsys):
    from battery import judge
    (tmp_path / "move.csv").write_text("time,torque\n0,0.1\n0.5,0\n")
    judge(["sensitivity", "move.csv", "--arm", "lab-rig", "--vary", "payload.mass=0:1"],
          tmp_path, capsys, says=["move.csv", "theta1", "tau1"])


@pytest.mark.slow
def test_shaped_move_under_gravity_uses_the_sagged_arms_holding_torque():
    # the seed arm raised to upright in a vertical plane: with the rigid twin's gravity torque
    # the sag (61 mm at horizontal) makes the joint lag and the move ends 68 mm off; with the
    # sagged arm's holding torque it is confirmed by its replay
    model = fa.FlexibleArmModel(fa.load_arm("paper"))
    z = fa.shaped_move(model, GOAL, kind="zvd", duration=1.0, baseline=False)
    hold = model.static_equilibrium([GOAL]).tau
    scale = abs(model.static_equilibrium([0.0]).tau[0])   # holding torque at horizontal
    assert z.tau_knots[0] == pytest.approx(model.static_equilibrium([0.0]).tau, rel=1e-4)
    assert z.tau_knots[-1] == pytest.approx(hold, abs=1e-4 * scale)
    assert z.success and z.residual_vibration < 5e-3 and z.final_tip_error < 0.01
