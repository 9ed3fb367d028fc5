"""Convergence grid of the planner (issue 6): presets x element counts (and --modes 2) x
N x durations from near the rigid minimum time to three times it; 90 deg on every joint.
Prints a table and writes results/plan_grid.json.  Verification is off (solver figures only).
Run: ``python benchmarks/bench_plan_grid.py [--quick]``.
"""
import sys
import time

import numpy as np

import flexarm_ocp as fa
from flexarm_ocp.plan import plan, rigid_minimum_time
from _common import report


def main(quick=False):
    rows = []
    variants = [(1, None), (2, None), (4, None), (8, None), (8, 2)]
    for preset in ("paper", "lab-rig", "two-link"):
        base = fa.FlexibleArmModel(preset, elements=1)
        goal = np.full(base.n_joints, np.pi / 2)
        T_min = rigid_minimum_time(base, goal)
        for elements, modes in (variants[:2] if quick else variants):
            model = fa.FlexibleArmModel(preset, elements=elements, modes=modes)
            for N in ((50,) if quick else (50, 100)):
                for factor in (1.1, 2.0, 3.0):
                    t0 = time.perf_counter()
                    try:
                        p = plan(model, goal=goal, duration=factor * T_min, intervals=N,
                                 verify=False)
                        ok, it, st, msg = p.success, p.iterations, p.solve_time, p.status
                    except fa.FlexarmError as exc:
                        ok, it, st, msg = False, 0, 0.0, str(exc)[:60]
                    rows.append({"preset": preset, "elements": elements, "modes": modes,
                                 "N": N, "T_over_Tmin": factor, "success": ok,
                                 "iterations": it, "solve_s": st,
                                 "total_s": time.perf_counter() - t0, "status": msg})
                    print(rows[-1], flush=True)
    n_ok = sum(r["success"] for r in rows)
    targets = [{"what": "every feasible case converges", "target": f"{len(rows)}/{len(rows)}",
                "measured": f"{n_ok}/{len(rows)}", "met": n_ok == len(rows)}]
    return report("plan_grid", rows, ["preset", "elements", "modes", "N", "T_over_Tmin",
                                      "success", "iterations", "solve_s", "status"], targets)


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
