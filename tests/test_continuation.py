"""Fast moves by continuation in the duration (docs/validation.md §V44): the stepping logic
against a known feasibility boundary, and a fast request on the lab rig that ends with a
named duration which then converges."""
import warnings
from types import SimpleNamespace

import numpy as np
import pytest

import flexarm_ocp as fa
from flexarm_ocp.planning.continuation import (
    BISECTION_TOLERANCE,
    CONTINUATION_ITERATIONS,
    CONTINUATION_SOLVES,
    SAFE_FACTOR,
    continue_down,
)


def _boundary(T_feasible, cold_limit):
    """attempt(): converges at T >= T_feasible, and from a cold start only at T >= cold_limit."""
    calls = []

    def attempt(T, warm, max_iter):
        calls.append((T, warm is not None))
        assert max_iter == (None if warm is None else CONTINUATION_ITERATIONS)
        ok = T >= T_feasible and (warm is not None or T >= cold_limit)
        return SimpleNamespace(converged=ok, duration=T, iterations=12 if ok else max_iter or 999)
    return attempt, calls


def test_continuation_reaches_a_feasible_target_from_the_safe_duration():
    attempt, calls = _boundary(T_feasible=1.0, cold_limit=1.5)
    c = continue_down(attempt, 1.1, T_min=1.0)
    assert c.plan is not None and c.plan.duration == pytest.approx(1.1)
    assert calls[0] == (pytest.approx(SAFE_FACTOR * 1.0), False)
    assert all(warm for _, warm in calls[1:])        # every step from the last plan
    assert len(calls) <= 4


def test_continuation_names_the_boundary_of_an_infeasible_target():
    attempt, calls = _boundary(T_feasible=1.37, cold_limit=2.5)   # 2 T_min fails cold
    c = continue_down(attempt, 1.1, T_min=1.0)
    assert c.plan is None
    assert 1.37 <= c.shortest <= 1.37 * (1 + BISECTION_TOLERANCE) + 1e-12
    assert len(calls) <= CONTINUATION_SOLVES
    assert c.durations[:2] == (pytest.approx(2.0), pytest.approx(3.0))   # went up first
    assert "1.37" in c.line() or f"{c.shortest:.4g}" in c.line()
    # every solve with its iterations: a failed step spent its cap
    assert c.iterations[0] == 999 and f"✗ ({CONTINUATION_ITERATIONS})" in c.line()


def test_continuation_reports_when_nothing_converges():
    attempt, calls = _boundary(T_feasible=100.0, cold_limit=100.0)
    c = continue_down(attempt, 1.1, T_min=1.0)
    assert c.plan is None and c.shortest is None and len(calls) == 3
    assert "no converging move" in c.line()


@pytest.mark.slow
def test_a_fast_request_ends_with_a_duration_that_converges():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = fa.FlexibleArmModel(fa.load_arm("lab-rig", elements=4))
    T_min = fa.rigid_minimum_time(m, np.pi / 2)
    p = fa.plan(m, np.pi / 2, duration=1.1 * T_min, grid=fa.Grid(intervals=50), verify=False)
    assert not p.success and p.shortest_found is not None
    assert 1.1 * T_min < p.shortest_found < SAFE_FACTOR * T_min
    assert f"{p.shortest_found:.4g} s" in p.message
    named = fa.plan(m, np.pi / 2, duration=p.shortest_found, grid=fa.Grid(intervals=50),
                    verify=False)
    assert named.converged


def test_a_move_the_direct_solve_misses_is_reached_by_continuation(monkeypatch):
    """The direct attempt of a fast move is cut to 5 iterations, so it fails; the
    continuation from 2 T_min reaches the asked duration and the plan is that move, the
    same optimum as the direct solve with its full budget."""
    import flexarm_ocp.planning.planner as planner
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = fa.FlexibleArmModel(fa.load_arm("lab-rig", elements=2))
    T = 1.3 * fa.rigid_minimum_time(m, np.pi / 2)
    kw = dict(duration=T, grid=fa.Grid(intervals=50, elements=None), verify=False,
              limits=fa.Limits(deflection=np.inf))
    direct = fa.plan(m, np.pi / 2, **kw)
    assert direct.success and direct.iterations > 5, direct.message
    monkeypatch.setattr(planner, "FAST_FIRST_ITERATIONS", 5)
    stages = []
    p = fa.plan(m, np.pi / 2, solver=fa.Solver(progress=lambda e: stages.append(
        getattr(e, "message", "") or "")), **kw)
    assert any("continuation" in s for s in stages)
    assert p.success and p.duration == pytest.approx(T), p.message
    assert "reached by continuation" in p.message
    assert p.objective == pytest.approx(direct.objective, rel=1e-5)
