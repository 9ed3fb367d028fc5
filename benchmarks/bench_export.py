#!/usr/bin/env python3
"""Generated C code (fa.export_c, docs/validation.md §V30): compile time, C-versus-Python
closed-loop difference over 2 s at 1 ms, the difference to simulate (CVODES), and the per-call
costs measured in C by each export's own timing program (``<name>_bench``: best of several
loops of 5e4 model steps and 1e6 controller steps, so no Python overhead is counted).

Cases: every controller kind on the lab rig with 2 modes (and LQG, model on the seed arm
'paper' and the two-link arm, 2 modes per link), linear MPC on the lab rig's default model
with N = 50 at 2 ms, the 0.05 N m torque limit and a 6 mm tip-deflection bound both active,
from a 30° offset (the QP by the generated dual active-set solver), the plan and its tracker
on the lab rig with 2 nodal elements (a tracker reads nodal states).  For the MPC the timing
program also times every call of the closed loop against the exported model (each sample's
best of 5 runs of the loop: the same work each run, so the best strips the machine's
interruptions); its median and maximum are the figures of its targets.
Usage: ``python benchmarks/bench_export.py``.
"""
import tempfile
import time
import warnings

import numpy as np
from _common import report

import flexarm_ocp as fa


def models():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {a: fa.FlexibleArmModel(a, modes=2) for a in ("lab-rig", "paper", "two-link")}


def cases():
    ms = models()
    lab = ms["lab-rig"]
    yield "lab-rig", "lqr", lab, lambda: fa.lqr(lab, control_period=1e-3,
                                                  torque_rate_tolerance=None)
    yield "lab-rig", "incremental", lab, lambda: fa.lqr(lab, control_period=1e-3)
    for arm in ("lab-rig", "paper", "two-link"):
        m = ms[arm]
        yield arm, "lqg", m, lambda m=m: fa.lqg(m, control_period=1e-3)
        yield arm, "model", m, lambda m=m: m
    full = fa.FlexibleArmModel("lab-rig")
    yield "lab-rig", "mpc", full, lambda: fa.mpc(
        full, horizon=50, control_period=2e-3, limits=fa.Limits(torque=0.05, deflection=6e-3),
        angle_tolerance=np.radians(1.0))
    nodal = fa.FlexibleArmModel("lab-rig", elements=2)
    plan = fa.plan(nodal, goal=np.pi / 2, duration=0.6,
                   grid=fa.Grid(intervals=40, elements=None), verify=False)
    yield "lab-rig/2el", "plan", nodal, lambda: plan
    yield "lab-rig/2el", "tracker", nodal, lambda: fa.plan_tracker(plan, control_period=1e-3)


def main():
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for arm, kind, model, make in cases():
            obj = make()
            t0 = time.perf_counter()
            offset = np.radians(30.0) if kind == "mpc" else 0.1
            res = fa.export_c(obj, f"{tmp}/{arm.replace('/', '_')}_{kind}", check=True,
                              model=model, timing=True, offset=offset)
            c = res.check
            t = c.timing
            rows.append({"arm": arm, "kind": kind, "nx": model.nx,
                         "method": f"{res.method}x{res.substeps}",
                         "export_s": time.perf_counter() - t0,
                         "compile_s": c.compile_seconds,
                         "c_minus_python": c.max_difference,
                         "c_minus_simulate": c.simulate_difference,
                         "model_step_us": t["model_step_us"],
                         "step_us": t.get("controller_step_us", t.get("plan_sample_us")),
                         "first_1000_us": t.get("controller_first_1000_us"),
                         "loop_median_us": t.get("loop_median_us"),
                         "loop_max_us": t.get("loop_max_us")})
            print(f"  {arm} {kind}: done", flush=True)
    cols = ["arm", "kind", "nx", "method", "export_s", "compile_s", "c_minus_python",
            "c_minus_simulate", "model_step_us", "step_us", "first_1000_us", "loop_median_us",
            "loop_max_us"]
    by = {(r["arm"], r["kind"]): r for r in rows}
    lab_lqg, lab_trk = by[("lab-rig", "lqg")], by[("lab-rig/2el", "tracker")]
    mpc = by[("lab-rig", "mpc")]
    worst = max(r["c_minus_python"] for r in rows)
    slowest = max(r["compile_s"] for r in rows)
    model_two = by[("two-link", "model")]["model_step_us"]
    lqg_worst = max(max(r["step_us"], r["first_1000_us"]) for r in rows if r["kind"] == "lqg")
    targets = [
        {"what": "C closed loop = Python closed loop, 2 s at 1 ms, every kind",
         "target": "1e-10", "measured": f"{worst:.2g}", "met": worst < 1e-10},
        {"what": "compile time (test + bench programs), 2 modes per link",
         "target": "< 30 s", "measured": f"{slowest:.1f} s", "met": slowest < 30},
        {"what": "LQG step, lab-rig 2 modes (steady / first 1000 samples with the Riccati "
                 "recursion)", "target": "< 2 us",
         "measured": f"{lab_lqg['step_us']:.3g} / {lab_lqg['first_1000_us']:.3g} us",
         "met": max(lab_lqg["step_us"], lab_lqg["first_1000_us"]) < 2},
        {"what": "LQG step, every arm, while the gain converges (worst)", "target": "< 2 us",
         "measured": f"{lqg_worst:.3g} us", "met": lqg_worst < 2},
        {"what": "plan tracker step, lab-rig", "target": "< 2 us",
         "measured": f"{lab_trk['step_us']:.3g} us", "met": lab_trk["step_us"] < 2},
        {"what": "model step, two-link 2 modes per link (Radau IIA)", "target": "< 10 us",
         "measured": f"{model_two:.3g} us", "met": model_two < 10},
        {"what": "C MPC step over the closed loop from 30 deg, lab-rig, N=50, T=2 ms, torque "
                 "limit and deflection bound active (median / max)",
         "target": "<= 20 / <= 100 us",
         "measured": f"{mpc['loop_median_us']:.3g} / {mpc['loop_max_us']:.3g} us",
         "met": mpc["loop_median_us"] <= 20 and mpc["loop_max_us"] <= 100},
        {"what": "C MPC export with its closed-loop check (same case)", "target": "< 30 s",
         "measured": f"{mpc['export_s']:.1f} s", "met": mpc["export_s"] < 30},
        {"what": "C MPC torques = Python MPC torques (same case)", "target": "1e-8",
         "measured": f"{mpc['c_minus_python']:.2g}", "met": mpc["c_minus_python"] < 1e-8},
    ]
    report("export", rows, cols, targets)


if __name__ == "__main__":
    main()
