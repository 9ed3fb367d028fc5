"""MPC in real time: the dense dual active-set solver against qpOASES, constraints to the
solver tolerance, the per-step budget and its fallback, the real-time iteration's two phases,
and the refused inputs (a goal the torque limit cannot hold, another model's state, no
model)."""
import warnings

import numpy as np
import pytest

import flexarm_ocp as fa

LIMIT = 0.01        # N m: active from a 0.1 rad offset on the 2-element lab rig


@pytest.fixture(scope="module")
def lab():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fa.FlexibleArmModel("lab-rig", elements=2)


def _offset(model, angle=0.1):
    return model.static_equilibrium([angle]).x


def test_daqp_is_the_default_and_agrees_with_qpoases(lab):
    ctrl = fa.mpc(lab, 0.0, horizon=30, limits=fa.Limits(torque=LIMIT, deflection=2e-3))
    assert ctrl.problem.solver == "daqp"
    other = ctrl.with_solver("qpoases")
    x = _offset(lab)
    for k in range(5):
        assert np.allclose(ctrl(k * 2e-3, x), other(k * 2e-3, x), atol=1e-9, rtol=0)


def test_active_torque_and_deflection_limits_hold_to_the_solver_tolerance(lab):
    ctrl = fa.mpc(lab, 0.0, horizon=30, limits=fa.Limits(torque=LIMIT, deflection=2e-3))
    eng = ctrl.engine
    x = _offset(lab)
    dx = ctrl.problem.projection @ (x - ctrl.x_eq)
    plan, ok, slack = eng.step(0.0, dx, np.zeros(1))
    assert ok
    tau = ctrl.tau_eq + np.cumsum(plan[:, 0])
    assert np.max(np.abs(tau)) <= LIMIT + 1e-9
    assert np.sum(np.abs(tau) >= LIMIT - 1e-9) >= 3       # the limit is active
    r = fa.simulate(lab, 0.3, x0=x, controller=ctrl, control_period=ctrl.control_period)
    assert r.success and np.abs(np.asarray(ctrl.log_u)).max() <= LIMIT * (1 + 1e-12)


def test_a_step_over_its_budget_applies_the_lqr_fallback_and_is_counted(lab):
    ctrl = fa.mpc(lab, 0.0, horizon=20, limits=fa.Limits(torque=LIMIT),
                  solver=fa.MPCSolver(deadline=1e-9))
    x = _offset(lab, 0.1)
    u = ctrl(0.0, x)
    d = ctrl.design
    dx = ctrl.problem.projection @ (x - ctrl.x_eq)
    lqr = np.clip(ctrl.tau_eq - d.gain @ dx, -LIMIT, LIMIT)      # held torque zero
    assert np.allclose(u, lqr, atol=1e-12)
    for k in range(1, 4):
        ctrl(k * 2e-3, x)
    tm = ctrl.timing()
    assert tm["fallbacks"] == 4 and tm["overruns"] == 4 and tm["samples"] == 4
    assert tm["budget_s"] == 1e-9 and tm["failures"] == 0


def test_after_a_solve_the_fallback_is_the_previous_plans_next_move(lab):
    ctrl = fa.mpc(lab, 0.0, horizon=20, limits=fa.Limits(torque=LIMIT))
    x = _offset(lab)
    u0 = ctrl(0.0, x)
    plan, _, _ = ctrl.engine.step(0.0, ctrl.problem.projection @ (x - ctrl.x_eq),
                                  np.zeros(1))
    ctrl.clock.budget = 1e-9                                     # the next call overruns
    u1 = ctrl(2e-3, x)
    assert np.allclose(u1, np.clip(u0 + plan[1], -LIMIT, LIMIT), atol=1e-12)
    assert ctrl.timing()["fallbacks"] == 1


def test_nmpc_reports_its_preparation_and_feedback_phases(lab):
    ctrl = fa.mpc(lab, 0.0, kind="nmpc", horizon=15, limits=fa.Limits(torque=LIMIT))
    r = fa.simulate(lab, 0.05, x0=_offset(lab), controller=ctrl,
                    control_period=ctrl.control_period)
    assert r.success
    tm = ctrl.timing()
    assert tm["samples"] == len(ctrl.step_times) > 20
    assert tm["feedback"]["samples"] >= tm["samples"] - 1
    assert tm["preparation"]["samples"] >= tm["samples"] - 1
    assert tm["feedback"]["median_s"] > 0 and tm["preparation"]["median_s"] > 0
    assert np.abs(np.asarray(ctrl.log_u)).max() <= LIMIT * (1 + 1e-12)


def test_nmpc_first_sample_is_a_feedback_phase_prepared_at_the_goal(lab):
    # RTI's guess before any measurement is the goal held over the horizon: linearized at
    # construction (and at reset), so the first sample only solves its QP and prepares the
    # next, like every later sample
    ctrl = fa.mpc(lab, 0.0, kind="nmpc", horizon=15, limits=fa.Limits(torque=LIMIT))
    eng = ctrl.engine
    calls = []
    original = eng._linearize
    eng._linearize = lambda t, set_solver=True: (calls.append(t), original(t, set_solver))
    ctrl(0.0, _offset(lab))
    assert len(calls) == 1 and calls[0] == pytest.approx(ctrl.control_period)   # the next
    ctrl.reset()
    calls.clear()
    ctrl(0.0, _offset(lab))
    assert len(calls) == 1
    u = np.asarray(ctrl.log_u).ravel()
    assert abs(u[0]) == pytest.approx(LIMIT)     # a real move towards the goal, at the limit


def test_simulate_runs_a_digital_loop_with_one_blas_thread(lab):
    threadpoolctl = pytest.importorskip("threadpoolctl")
    seen = []

    def controller(t, x):
        seen.append(max(i["num_threads"] for i in threadpoolctl.threadpool_info()
                        if i["user_api"] == "blas"))
        return np.zeros(1)

    before = [i["num_threads"] for i in threadpoolctl.threadpool_info()]
    fa.simulate(lab, 0.01, x0=_offset(lab), controller=controller, control_period=2e-3)
    assert seen and set(seen) == {1}
    assert [i["num_threads"] for i in threadpoolctl.threadpool_info()] == before
    with fa.single_blas_thread():
        assert all(i["num_threads"] == 1 for i in threadpoolctl.threadpool_info()
                   if i["user_api"] == "blas")


def test_a_goal_the_torque_limit_cannot_hold_is_refused(paper_2):
    eq = paper_2.static_equilibrium([np.radians(45)])
    hold = float(np.abs(eq.tau).max())
    assert hold > 1.0
    with pytest.raises(fa.ModelInputError, match=rf"holding torque is {hold:.4g} N m"):
        fa.mpc(paper_2, np.radians(45), limits=fa.Limits(torque=1.0))


def test_cli_mpc_refuses_a_goal_above_the_torque_limit(tmp_path, capsys):
    from flexarm_ocp.cli import main
    code = main(["mpc", "paper", "--goal", "45deg", "--torque-limit", "1",
                 "--simulate", "0.1", "--json"])
    out = capsys.readouterr()
    assert code == 2
    assert "holding torque" in out.out + out.err


@pytest.mark.parametrize("make", ["mpc", "lqr", "sampled_lqr"])
def test_a_controller_of_another_model_is_refused_by_name(lab, preset_model, make):
    finer = preset_model("lab-rig", elements=4)
    ctrl = {"mpc": lambda: fa.mpc(lab, 0.0, horizon=10),
            "lqr": lambda: fa.lqr(lab).controller,
            "sampled_lqr": lambda: fa.lqr(lab, control_period=2e-3).controller}[make]()
    with pytest.raises(fa.ModelInputError, match=rf"{lab.nx} states but is given "
                       rf"{finer.nx}.*plan_tracker"):
        fa.simulate(finer, 0.01, controller=ctrl, control_period=2e-3)


def test_mpc_needs_a_model():
    with pytest.raises(fa.ModelInputError, match="needs a model"):
        fa.mpc("lab-rig", 0.0)


def test_solver_settings_are_checked(lab):
    with pytest.raises(fa.ModelInputError, match="solver"):
        fa.mpc(lab, 0.0, solver=fa.MPCSolver(qp="nope"))
    with pytest.raises(fa.ModelInputError, match="deadline"):
        fa.mpc(lab, 0.0, solver=fa.MPCSolver(deadline=-1.0))
