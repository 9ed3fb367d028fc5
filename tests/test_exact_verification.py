"""Plans verified on the geometrically exact model: the default reference, its element check,
the floating-frame replay as a secondary figure, the rigid baseline on the same reference, and
``Verification(reference="floating-frame")`` for the replay on the planning model's kind
(docs/validation.md §V42)."""
import dataclasses
import math

import numpy as np
import pytest

import flexarm_ocp as fa
from flexarm_ocp.planning import PlanInputError
from flexarm_ocp.planning.verify import (
    EXACT_CONVERGENCE,
    EXACT_ELEMENTS,
    EXACT_OUTPUT_DT,
    exact_model,
    fine_model,
    reference_converged,
    replay,
    tip_gradient,
)

GRID = fa.Grid(intervals=40)


@pytest.fixture(scope="module")
def lab_plan():
    model = fa.FlexibleArmModel("lab-rig")
    return fa.plan(model, np.pi / 2, duration=0.6, grid=GRID)


def test_verification_keeps_its_fields_and_defaults_to_the_exact_reference():
    v = fa.Verification()
    assert (v.replay, v.baseline, v.hold, v.reference) == (True, True, 3.0, "exact")
    assert dataclasses.replace(v, reference="floating-frame").reference == "floating-frame"


def test_default_plan_is_judged_on_the_converged_exact_model(lab_plan):
    p = lab_plan
    assert p.success and p.verified, p.message
    assert p.verification_reference == "exact"
    assert isinstance(p.verification_model, fa.ExactArmModel)
    conv = p.reference_convergence
    assert conv["elements"] == [[EXACT_ELEMENTS], [2 * EXACT_ELEMENTS]]
    assert conv["converged"]
    coarse, fine = conv["residual_vibration_m"]
    assert fine == p.residual_vibration
    assert abs(fine - coarse) <= EXACT_CONVERGENCE * max(fine, p.verification_tolerances[
        "vibration_m"])
    # the reported figure is the exact replay's: replaying the torques again gives it
    req = p.request
    again = replay(exact_model(p.model, 2 * EXACT_ELEMENTS), p.t_knots, p.tau_knots,
                   req.start, req.goal, p.angles_at, hold=p.replay_hold,
                   output_dt=EXACT_OUTPUT_DT)
    assert again.residual_vibration == pytest.approx(p.residual_vibration, rel=1e-9)
    # the rigid baseline is replayed on the exact model too (its coarser mesh)
    assert p.rigid_replay.simulation.x.shape[1] == exact_model(p.model).nx
    assert p.vibration_ratio > 100
    # the floating-frame replay stays as a secondary figure, on twice the user's elements
    assert p.floating_frame_model.arm.n_elements == (8,)
    assert p.floating_frame_residual_vibration == p.floating_frame_replay.residual_vibration
    assert p.floating_frame_residual_vibration < p.verification_tolerances["vibration_m"]
    s = p.summary()
    assert s["verification_reference"] == "exact"
    assert s["residual_vibration_m"] == pytest.approx(p.residual_vibration)
    assert s["floating_frame_residual_vibration_m"] == pytest.approx(
        p.floating_frame_residual_vibration)
    assert s["reference_convergence"]["converged"] is True
    assert "exact model" in s["verification"] and "floating frame" in s["verification"]


def test_floating_frame_reference_is_the_replay_on_twice_the_elements(lab_plan):
    model = fa.FlexibleArmModel("lab-rig")
    p = fa.plan(model, np.pi / 2, duration=0.6, grid=GRID,
                verify=fa.Verification(reference="floating-frame"))
    assert p.success, p.message
    assert p.verification_reference == "floating-frame"
    assert p.reference_convergence is None
    assert p.verification_model is p.floating_frame_model
    assert p.residual_vibration == p.floating_frame_residual_vibration
    # the same torques and the same floating-frame replay as the default plan's secondary one
    np.testing.assert_allclose(p.tau_knots, lab_plan.tau_knots, rtol=1e-8, atol=1e-10)
    assert p.residual_vibration == pytest.approx(lab_plan.floating_frame_residual_vibration,
                                                 rel=1e-6)
    assert "exact" not in p.summary()["verification"]


def test_a_bad_reference_is_refused():
    with pytest.raises(PlanInputError, match="reference"):
        fa.plan(fa.FlexibleArmModel("lab-rig"), np.pi / 2, duration=0.6, grid=GRID,
                verify=fa.Verification(reference="ancf"))


def test_convergence_rule():
    assert reference_converged(1.00e-3, 1.04e-3, 1e-5)          # 4 % of the figure
    assert not reference_converged(1.0e-3, 1.1e-3, 1e-5)         # 9 %
    assert reference_converged(1e-5, 2e-5, 0.02)                  # far below the tolerance
    assert not reference_converged(np.inf, 1e-5, 0.02)


@pytest.mark.slow
def test_an_upright_goal_is_held_by_locked_joints_on_a_fine_mesh():
    # the seed arm upright is an inverted pendulum under constant torque (lowest eigenvalue of
    # the pencil −3g/2L = −14.7 s⁻²); on 32 elements the largest is 7.5e10, and a threshold
    # relative to it (1e-9 λ_max = 75) once took the goal for stable: the replay then held the
    # torque and the arm fell
    m = fa.FlexibleArmModel("paper", elements=32)
    up = np.array([np.pi / 2])
    tau = np.asarray(m.static_equilibrium(up).tau, float).reshape(1, -1)
    r = replay(m, np.array([0.0, 0.02]), np.vstack([tau, tau]), up, up, lambda t: up,
               hold=0.2)
    assert r.hold_mode == "locked joints"
    assert r.success and r.residual_vibration < 1e-7     # at rest in the equilibrium


def test_tip_gradient_is_the_floating_frame_row_and_the_exact_linearization():
    ff = fa.FlexibleArmModel("lab-rig")
    np.testing.assert_allclose(tip_gradient(ff, np.zeros(ff.nq))[ff.elastic_slices[-1]],
                               ff.links[-1].tip_w, atol=1e-14)
    ex = exact_model(ff)
    assert exact_model(fa.FlexibleArmModel("lab-rig")) is ex   # kept for the next plan
    g0 = tip_gradient(ex, np.zeros(ex.nq))
    np.testing.assert_allclose(g0[ex.elastic_slices[-1]], ex.links[-1].tip_w, atol=1e-14)
    q = np.zeros(ex.nq)
    q[ex.elastic_slices[-1]] = 0.3
    h = 1e-6
    e = np.zeros(ex.nq)
    e[-1] = h
    fd = (float(ex.tip(np.r_[q + e, q * 0])[2]) - float(ex.tip(np.r_[q - e, q * 0])[2])) / 2 / h
    assert tip_gradient(ex, q)[-1] == pytest.approx(fd, rel=1e-7)


@pytest.mark.slow
def test_shaped_move_is_verified_on_the_exact_model_too():
    model = fa.FlexibleArmModel("lab-rig")
    m = fa.shaped_move(model, np.pi / 2, kind="zvd", duration=1.5)
    assert m.verification_reference == "exact"
    assert isinstance(m.verification_model, fa.ExactArmModel)
    assert m.floating_frame_residual_vibration is not None


@pytest.mark.slow
def test_exact_reference_refutes_a_fast_move_the_floating_frame_replay_confirms():
    """The lab rig's 90° in 0.3075 s without the deflection bound bends its link by 46 % of
    its length: the floating-frame replay (sharing the plan's small-slope kinematics) leaves
    0.05 mm, the exact model 4.35 mm, and the rigid plan 68 mm on the exact model."""
    model = fa.FlexibleArmModel("lab-rig")
    p = fa.plan(model, np.pi / 2, duration=0.3075, limits=fa.Limits(deflection=math.inf))
    assert p.floating_frame_residual_vibration < 1e-4
    assert 4e-3 < p.residual_vibration < 5e-3
    assert p.reference_convergence["converged"]
    assert 0.06 < p.rigid_residual_vibration < 0.08
    # the plan's model: the converged element counts (8 from the preset's 4 at this
    # duration), and the floating-frame replay on twice them
    assert p.model.arm.n_elements == (8,)
    fine, _ = fine_model(p.model)
    assert p.floating_frame_model.arm == fine.arm
