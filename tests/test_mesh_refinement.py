"""Mesh refinement of plans (``Grid(intervals="auto")``): the error estimate against an
independent integration, the refinement loop, fixed grids unchanged, non-uniform meshes
sampled and exported consistently (docs/validation.md §V44)."""
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import flexarm_ocp as fa
from flexarm_ocp.planning.grid import mesh_times
from flexarm_ocp.planning.mesh import acceleration_function, amplitude_weights
from flexarm_ocp.planning.refine import mesh_error
from flexarm_ocp.planning.sampling import collocation_state
from flexarm_ocp.planning.verify import replay


@pytest.fixture(scope="module")
def seed4():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fa.FlexibleArmModel(fa.load_arm("paper", elements=4))


@pytest.fixture(scope="module")
def fixed50(seed4):
    return fa.plan(seed4, np.pi / 2, duration=1.0, grid=fa.Grid(intervals=50), verify=False)


@pytest.fixture(scope="module")
def refined(seed4):
    return fa.plan(seed4, np.pi / 2, duration=1.0, verify=False)


def _local_errors_dop853(plan):
    """Each interval's local error, integrated independently by scipy's DOP853 at rtol
    1e-12 from the interval's start state with its own torque ramp, measured with the same
    tip-length weights at the same test points."""
    out, pm = plan.solver_outcome, plan.planning_model
    tr = out.transcription
    nq, d = pm.nq, tr.settings.degree
    acc = acceleration_function(tr.system)
    wq, wv = amplitude_weights(pm)
    tb, _ = mesh_times(out.sol["T"], tr.fractions, tr.c)
    s = np.concatenate([(np.polynomial.legendre.leggauss(d + 2)[0] + 1) / 2, [1.0]])
    errs = []
    for k in range(tr.settings.intervals):
        X0, u = out.sol["X"][k], out.sol["U"][k]

        def f(t, y, X0=X0, u=u, t0=tb[k]):
            return np.concatenate([y[nq:], np.array(acc(y[:nq], y[nq:],
                                                        X0[2 * nq:] + u * (t - t0))).ravel()])
        ts = tb[k] + s * (tb[k + 1] - tb[k])
        ref = solve_ivp(f, (tb[k], tb[k + 1]), X0[:2 * nq], method="DOP853", rtol=1e-12,
                        atol=1e-14, t_eval=ts).y.T
        Xp, _ = collocation_state(out.sol, tb, tr.c, ts)
        e = np.abs(ref - Xp[:, :2 * nq])
        errs.append(np.max(e[:, :nq] @ wq + e[:, nq:] @ wv))
    return np.array(errs)


def test_estimate_agrees_with_an_independent_integration(fixed50):
    est = mesh_error(fixed50.solver_outcome, fixed50.planning_model, 1e-3).per_interval
    ref = _local_errors_dop853(fixed50)
    ratio = est / ref
    # within a factor 3 required; RK4 substeps resolving the highest mode agree far better
    assert np.all((ratio > 1 / 3) & (ratio < 3))
    assert np.median(np.abs(ratio - 1)) < 1e-2
    assert ref.max() > 1e-3   # the case is one the refinement has work on


@pytest.mark.slow
def test_refinement_meets_the_tolerance_and_the_plan_holds_better(seed4, refined):
    m = refined.mesh
    assert refined.success and m is not None and m.met
    assert m.intervals[0] == 100 and m.intervals[-1] > 100
    assert m.errors[-1] <= m.tolerance == pytest.approx(1e-3)   # 1e-3 of the 1 m reach
    assert m.errors[0] > 5 * m.tolerance
    # the refined mesh is not uniform: short intervals where the error was
    h = np.diff(refined.t_knots)
    assert h.max() / h.min() > 1.5
    # the estimate matches an independent integration on the refined mesh as well
    est = mesh_error(refined.solver_outcome, refined.planning_model, 1e-3).per_interval
    ref = _local_errors_dop853(refined)
    assert np.all(np.abs(est / ref - 1) < 0.5)
    # what the discretisation leaves: the plan's torques replayed on its own planning model
    # (no modal truncation, no other kinematics) — refined against 100 equal intervals
    fixed = fa.plan(seed4, np.pi / 2, duration=1.0, grid=fa.Grid(intervals=100), verify=False)

    def own(p):
        return replay(p.planning_model, p.t_knots, p.tau_knots, p.request.start,
                      p.request.goal, p.angles_at).residual_vibration
    r_fixed, r_auto = own(fixed), own(refined)
    assert r_auto < 0.5 * r_fixed
    assert r_auto < 0.2 * m.errors[-1]   # the measured 0.035–0.11 of the largest error (§V44)


@pytest.mark.slow
def test_a_fast_move_fifty_intervals_cannot_plan_is_planned_and_verified_on_a_refined_mesh(
        seed4):
    # the seed arm on 4 elements with the default 10 % deflection bound, 90 degrees in 0.77 s,
    # 3 % above the shortest move found with the bound: 50 equal intervals make it infeasible;
    # the refined mesh (100 -> ~300 intervals) solves it within the error tolerance, verified
    # on the exact model with a residual 1/50 of the rigid plan's
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        coarse = fa.plan(seed4, np.pi / 2, duration=0.77,
                         grid=fa.Grid(intervals=50, elements=None))
        auto = fa.plan(seed4, np.pi / 2, duration=0.77, grid=fa.Grid(elements=None))
    assert not coarse.success and "0.77 s did not converge" in coarse.message
    assert auto.success and auto.verified
    m = auto.mesh
    assert m.met and m.intervals[0] == 100 and m.intervals[-1] > 200
    assert m.errors[-1] <= m.tolerance < m.errors[0]
    assert auto.residual_vibration < 0.05 * auto.rigid_residual_vibration


def test_a_fixed_grid_is_not_refined(fixed50):
    assert fixed50.mesh is None and fixed50.request.mesh is None
    np.testing.assert_allclose(fixed50.t_knots, np.linspace(0, fixed50.duration, 51),
                               rtol=0, atol=1e-12)


@pytest.mark.slow
def test_a_refined_plan_samples_its_own_mesh(refined):
    """On the refined (non-uniform) mesh: sample() returns the solved torques at the
    collocation times and the boundary states at the knots, and the rigid baseline's
    transcription uses the same mesh."""
    out = refined.solver_outcome
    tb, tc = out.transcription.time_grid(refined.duration)
    np.testing.assert_allclose(tb, refined.t_knots, atol=1e-12)
    k = int(np.argmin(np.diff(tb)))            # the shortest interval
    _, tau = refined.sample(tc[k])
    np.testing.assert_allclose(tau, out.sol["Xc"][k][:, -1:], atol=1e-9)
    _, tau_b = refined.sample(tb[:-1])
    np.testing.assert_allclose(tau_b, refined.tau_knots[:-1], atol=1e-9)


def test_mesh_options_are_checked(seed4):
    with pytest.raises(fa.PlanInputError, match="tolerance"):
        fa.plan(seed4, 1.0, duration=1.0, grid=fa.Grid(tolerance=-1.0))
    with pytest.raises(fa.PlanInputError, match="intervals='auto'"):
        fa.plan(seed4, 1.0, duration=1.0, grid=fa.Grid(intervals=50, tolerance=1e-3))
    with pytest.raises(fa.PlanInputError, match="intervals"):
        fa.plan(seed4, 1.0, duration=1.0, grid=fa.Grid(intervals="fine"))
