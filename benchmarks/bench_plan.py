"""Planning solve time and iterations (targets: benchmarks/README.md), without the replay verification.

Targets: seed arm, 8 elements, N = 100, 90° in 1 s: solve < 2 s with the full FE model and
< 0.5 s with --modes 2; two-link arm, 4 elements per link: < 5 s; an infeasible request — the
lab rig's 90° at 1.04 × the rigid-arm minimum time, today's defaults (refined mesh, converged
element counts, the 10 % deflection bound) — answered, naming a duration that converged,
within 5 s of wall time (the whole ``fa.plan`` call).
Run: ``python benchmarks/bench_plan.py``.
"""
import time
import warnings

import numpy as np
from _common import report

import flexarm_ocp as fa
from flexarm_ocp.planning import plan, rigid_minimum_time


def case(name, model, goal, duration, plan_modes="auto"):
    p = plan(model, goal=goal, duration=duration, verify=False,
             grid=fa.Grid(intervals=100, planning_modes=plan_modes))
    return {"case": name, "planning_modes": len(p.constrained_coordinates), "success": p.success,
            "iterations": p.iterations, "build_s": p.build_time, "solve_s": p.solve_time,
            "total_s": p.total_time}


def infeasible_case():
    """The lab rig's 90° at 1.04 T_rigid with the defaults: the whole call's wall time."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lab = fa.FlexibleArmModel("lab-rig")
    T = 1.04 * rigid_minimum_time(lab, np.pi / 2)
    t0 = time.perf_counter()
    p = fa.plan(lab, goal=np.pi / 2, duration=T)
    wall = time.perf_counter() - t0
    return {"case": f"lab-rig 90deg at 1.04 T_rigid = {T:.4f} s (infeasible), defaults",
            "planning_modes": len(p.constrained_coordinates), "success": p.success,
            "iterations": p.iterations,
            "build_s": p.build_time, "solve_s": p.solve_time, "total_s": wall,
            "shortest_found_s": p.shortest_found}


def main():
    seed = fa.FlexibleArmModel("paper", elements=8)
    two = fa.FlexibleArmModel("two-link", elements=4)
    goal2 = np.full(2, np.pi / 2)
    T2 = 2.0 * rigid_minimum_time(two, goal2)
    rows = [case("paper 8 el, all modes", seed, np.pi / 2, 1.0, "all"),
            case("paper 8 el, auto modes", seed, np.pi / 2, 1.0),
            case("paper 8 el, --modes 2", fa.FlexibleArmModel("paper", elements=8, modes=2),
                 np.pi / 2, 1.0),
            case(f"two-link 4 el, auto, T={T2:.2f}", two, goal2, T2)]
    infeasible = infeasible_case()
    by = {r["case"]: r for r in rows}
    targets = [
        {"what": "paper 8 el full FE model (all modes)", "target": "< 2 s",
         "measured": f"{by['paper 8 el, all modes']['solve_s']:.2f} s",
         "met": by["paper 8 el, all modes"]["solve_s"] < 2},
        {"what": "paper 8 el --modes 2", "target": "< 0.5 s",
         "measured": f"{by['paper 8 el, --modes 2']['solve_s']:.2f} s",
         "met": by["paper 8 el, --modes 2"]["solve_s"] < 0.5},
        {"what": "two-link 4 el", "target": "< 5 s", "measured": f"{rows[-1]['solve_s']:.2f} s",
         "met": rows[-1]["solve_s"] < 5},
        {"what": "infeasible request answered (lab rig 90deg at 1.04 T_rigid, defaults), "
                 "naming a duration that converged",
         "target": "<= 5 s", "measured": f"{infeasible['total_s']:.1f} s, names "
                                         f"{infeasible['shortest_found_s']} s",
         "met": bool(not infeasible["success"] and infeasible["shortest_found_s"]
                     and infeasible["total_s"] <= 5.0)},
    ]
    rows.append(infeasible)
    return report("plan", rows, ["case", "planning_modes", "success", "iterations", "build_s",
                                 "solve_s", "total_s", "shortest_found_s"], targets)


if __name__ == "__main__":
    main()
