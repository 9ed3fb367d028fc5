"""One vocabulary for the API: option objects, the earlier release's keywords kept for one
release, signature sizes, one progress protocol, immutable plan results."""
import dataclasses
import inspect

import numpy as np
import pytest

import flexarm_ocp as fa
from flexarm_ocp.planning import request as plan_request

#: every entry point's parameters in the earlier release (inspect.signature, recorded then);
#: each must still be accepted, by the current signature or as a deprecated keyword
OLD_PARAMETERS = {
    "simulate": ["model", "t_final", "x0", "torque", "controller", "joint_motion", "output_dt",
                 "method", "rtol", "atol", "control_period", "hold", "step_size", "saturate",
                 "max_deflection", "compiled", "progress"],
    "plan": ["model", "goal", "start", "duration", "free_time", "torque_limit",
             "torque_rate_limit", "angle_limits", "intervals", "degree", "scheme", "weights",
             "warm_start", "verify", "baseline", "progress", "max_iter", "replay_hold",
             "plan_modes", "stages", "uncertainty", "samples", "robust", "residual_tolerance",
             "refine"],
    "rigid_minimum_time": ["model", "goal", "start", "torque_limit", "intervals", "degree"],
    "shaped_move": ["model", "goal", "start", "kind", "duration", "modes", "vtol",
                    "torque_limit", "verify", "baseline", "dt", "stages"],
    "sensitivity": ["move", "parameter", "values", "label", "progress"],
    "lqr": ["model", "x_eq", "Q", "R", "tau_eq", "angle_tolerance", "rate_tolerance",
            "tip_tolerance", "energy_tolerance", "torque_scale", "control_period",
            "torque_rate_tolerance"],
    "lqg": ["model", "x_eq", "measurements", "noise", "tau_eq", "process_noise",
            "control_period", "Q", "R", "seed", "gauge_offset", "initial_angle_std", "x_hat0"],
    "plan_tracker": ["plan", "model", "control_period", "samples"],
    "sweep": ["study", "grid", "arm", "options", "zip", "sample", "out", "workers",
              "scheduler", "client", "fresh", "progress", "plot", "figure"],
    "export_c": ["obj", "directory", "name", "check", "model", "period", "method", "duration",
                 "offset", "torque", "overwrite", "timing"],
    "mpc": ["model", "goal", "horizon", "control_period", "torque_limit", "torque_rate_limit",
            "deflection_limit", "angle_limits", "kind", "prediction_model", "modes",
            "reference", "estimator", "solver", "soft_penalty"],
    "identify": ["data", "fit", "bounds", "initial", "signals", "torque_gain", "noise",
                 "stiffening", "elements", "modes", "unidentifiable", "max_iter", "verbose"],
    "identify_modes": ["frequencies", "fit", "damping_ratios", "configuration", "bounds",
                       "initial", "modes", "elements"],
}

#: entry points whose parameters after the first two are keyword-only
KEYWORD_ONLY_AFTER_TWO = ["plan", "simulate", "mpc", "identify", "shaped_move", "export_c",
                          "rigid_minimum_time"]


def _accepted(fn):
    sig = inspect.signature(fn)
    names = set(sig.parameters)
    if any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
        names.add("**")
    return names | set(getattr(fn, "legacy_keywords", ()))


@pytest.mark.parametrize("name", sorted(OLD_PARAMETERS))
def test_every_keyword_of_the_earlier_release_is_still_accepted(name):
    fn = getattr(fa, name)
    accepted = _accepted(fn)
    missing = [k for k in OLD_PARAMETERS[name] if k not in accepted and "**" not in accepted]
    assert not missing, f"{name}: {missing}"


def test_signature_sizes():
    sizes = {n: len(inspect.signature(getattr(fa, n)).parameters) for n in fa.__all__
             if inspect.isfunction(getattr(fa, n))}
    assert sizes["plan"] <= 10, sizes["plan"]
    too_many = {n: k for n, k in sizes.items() if k > 12}
    assert not too_many, too_many


@pytest.mark.parametrize("name", KEYWORD_ONLY_AFTER_TWO)
def test_keyword_only_after_the_first_two(name):
    params = list(inspect.signature(getattr(fa, name)).parameters.values())
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    assert len(positional) <= 2, [p.name for p in positional]


def test_public_names_are_one_list_and_the_errors_are_exported():
    assert fa.__all__ == list(fa._ORIGINS)
    for name in ("FlexarmWarning", "UnidentifiableError", "CompilerError", "PlanInputError",
                 "Limits", "Grid", "FreeTime", "Robustness", "Verification", "Solver",
                 "Integrator", "Progress"):
        assert name in fa.__all__ and hasattr(fa, name), name
    assert issubclass(fa.UnidentifiableError, fa.FlexarmError)
    assert issubclass(fa.CompilerError, fa.FlexarmError)
    assert issubclass(fa.FlexarmWarning, UserWarning)


def test_angle_rows_are_per_joint_for_every_consumer():
    """[[-1, 2], [1, 3]] bounds joint 1 to [-1, 2] and joint 2 to [1, 3]: the (n_joints, 2)
    layout, the same in Limits, in plan's request and in the deprecated keyword."""
    lo, hi = fa.Limits(angles=[[-1, 2], [1, 3]]).angle_bounds(2)
    assert lo.tolist() == [-1, 1] and hi.tolist() == [2, 3]
    model = fa.FlexibleArmModel("two-link", elements=1)
    req = plan_request.validate(model, [0.5, 1.5], start=[0.0, 1.2], duration=1.0,
                                limits=fa.Limits(angles=[[-1, 2], [1, 3]]))
    assert req.angle_lower.tolist() == [-1, 1] and req.angle_upper.tolist() == [2, 3]
    with pytest.raises(fa.PlanInputError, match="row per joint"):
        plan_request.validate(model, [0.5, 1.5], duration=1.0,
                              limits=fa.Limits(angles=[-1, 2, 1, 3]))


@pytest.fixture(scope="module")
def seed2(paper_2):
    return paper_2


def test_old_plan_keywords_warn_and_plan_the_same(seed2):
    new = fa.plan(seed2, np.pi / 2, duration=1.0, grid=fa.Grid(intervals=20, degree=2),
                  limits=fa.Limits(torque_rate=500.0), verify=False,
                  solver=fa.Solver(max_iter=200))
    with pytest.warns(DeprecationWarning, match="intervals"):
        old = fa.plan(seed2, np.pi / 2, duration=1.0, intervals=20, degree=2,
                      torque_rate_limit=500.0, verify=False, max_iter=200)
    with pytest.warns(DeprecationWarning, match="by position"):
        positional = fa.plan(seed2, np.pi / 2, None, 1.0, False, None, 500.0, None, 20, 2,
                             verify=False)
    assert new.success and old.success and positional.success
    np.testing.assert_array_equal(new.tau_knots, old.tau_knots)
    np.testing.assert_array_equal(new.tau_knots, positional.tau_knots)


@pytest.mark.slow
def test_free_time_spellings_agree(seed2):
    grid = fa.Grid(intervals=20, degree=2)
    new = fa.plan(seed2, np.pi / 2, duration=fa.FreeTime(), grid=grid, verify=False)
    with pytest.warns(DeprecationWarning, match="free_time"):
        old = fa.plan(seed2, np.pi / 2, free_time=True, grid=grid, verify=False)
    assert new.success and old.success
    assert new.duration == pytest.approx(old.duration, rel=1e-12)


def test_an_old_keyword_and_its_replacement_together_are_refused(seed2):
    with pytest.warns(DeprecationWarning), pytest.raises(fa.PlanInputError, match="both"):
        fa.plan(seed2, 1.0, duration=1.0, intervals=20, grid=fa.Grid(intervals=30))


def test_progress_events_and_the_old_callbacks(seed2):
    events = []
    fa.plan(seed2, 1.0, duration=1.0, grid=fa.Grid(intervals=20, degree=2), verify=False,
            solver=fa.Solver(progress=events.append))
    kinds = {e.kind for e in events}
    assert kinds == {"stage", "iteration"} and all(e.task == "plan" for e in events)
    its = [e.iteration for e in events if e.kind == "iteration"]
    assert its == sorted(its) and its[0] == 0
    old_iter, old_stages = [], []
    with pytest.warns(DeprecationWarning):
        fa.plan(seed2, 1.0, duration=1.0, grid=fa.Grid(intervals=20, degree=2), verify=False,
                progress=lambda i, f, v: old_iter.append(i), stages=old_stages.append)
    assert old_iter == its and old_stages == [e.message for e in events if e.kind == "stage"]


def test_a_progress_event_callable_under_the_old_keyword_gets_events(seed2, capsys):
    # plan(progress=fa.print_progress), the natural spelling, called the stock printer with
    # the old callback's three arguments (TypeError from inside the solve)
    with pytest.warns(DeprecationWarning, match="progress"):
        p = fa.plan(seed2, 1.0, duration=1.0, grid=fa.Grid(intervals=20, degree=2),
                    verify=False, progress=fa.print_progress)
    assert p.success
    out = capsys.readouterr().out
    assert "[plan] " in out


def test_plan_results_are_immutable(seed2):
    p = fa.plan(seed2, 1.0, duration=1.0, grid=fa.Grid(intervals=20, degree=2), verify=False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.success = False
    assert p.outcome == "converged" and p.verified is None


@pytest.mark.slow
def test_verification_object_matches_the_booleans(seed2):
    grid = fa.Grid(intervals=20, degree=2)
    a = fa.plan(seed2, 1.0, duration=1.0, grid=grid,
                verify=fa.Verification(baseline=False, hold=1.0))
    with pytest.warns(DeprecationWarning):
        b = fa.plan(seed2, 1.0, duration=1.0, grid=grid, baseline=False, replay_hold=1.0)
    assert a.verified is not None and a.rigid_replay is None and a.replay_hold == 1.0
    assert a.residual_vibration == pytest.approx(b.residual_vibration, rel=1e-9)


def test_flat_settings_map_onto_the_options():
    from flexarm_ocp.planning.settings import plan_keywords
    kw = plan_keywords({"goal": 1.0, "free_time": True, "duration": 2.0, "intervals": 40,
                        "torque_limit": 3.0, "uncertainty": {"payload.mass": (0, 0.1)},
                        "robust_measure": "mean", "no_verify": True})
    assert kw["duration"] == fa.FreeTime(2.0)
    assert kw["grid"] == fa.Grid(intervals=40) and kw["limits"].torque == 3.0
    assert kw["robust"].measure == "mean" and kw["verify"] == fa.Verification(False, False)
    with pytest.raises(fa.PlanInputError, match="uncertainty"):
        plan_keywords({"goal": 1.0, "samples": 5})
    with pytest.raises(fa.PlanInputError, match="unknown plan setting"):
        plan_keywords({"goal": 1.0, "intervalls": 5})
