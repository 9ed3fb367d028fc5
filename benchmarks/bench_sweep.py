"""The sweep engine (docs/studies.md, docs/validation.md §V28): the planning grid of
bench_plan_grid.py as a study (benchmarks/studies/plan_grid.toml) with 1 and 2 workers — wall
time, speed-up and the engine's per-case overhead — and the Monte-Carlo study
benchmarks/studies/montecarlo.toml (one plan replayed on 200 sampled arms) from one command.
Prints a table and writes results/sweep.json.
Run: ``python benchmarks/bench_sweep.py [--quick]`` (--quick: the paper and lab-rig presets
only, 60 of the 90 cases; the two-link cases take 90 % of the grid's time).
"""
import os

# the serial run happens in this process: one BLAS/OpenMP thread, as in the workers (set before
# CasADi and NumPy load), or IPOPT's rounding differs and hard cases reach other local optima
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import flexarm_ocp as fa  # noqa: E402
from _common import report  # noqa: E402

HERE = Path(__file__).resolve().parent


def _grid(quick):
    study = fa.load_study(HERE / "studies" / "plan_grid.toml")
    if quick:
        study.grid["arm"] = ["paper", "lab-rig"]
    return study


def _run(study, workers):
    t0 = time.perf_counter()
    res = fa.sweep(study, workers=workers)
    wall = time.perf_counter() - t0
    times = [r["case_time_s"] for r in res.rows]
    n = len(times)
    median = statistics.median(times)
    overhead = (wall * workers - sum(times)) / n   # worker-seconds not spent in cases, per case
    return res, {"what": f"plan grid, {workers} worker(s)", "cases": n, "wall_s": wall,
                 "sum_case_s": sum(times), "median_case_s": median,
                 "overhead_per_case_s": overhead, "overhead_pct_of_median": 100 * overhead / median,
                 "ok": res.count("ok"), "failed": res.count("failed"),
                 "error": res.count("error"), "engine": res.engine}


def main(quick=False):
    study = _grid(quick)
    res1, r1 = _run(study, 1)
    res2, r2 = _run(study, 2)
    # timings, and the plan's message (it quotes the solve time), differ from run to run
    strip = lambda rows: [{k: v for k, v in r.items()
                           if not k.endswith("time_s") and k != "message"} for r in rows]
    same = strip(res1.rows) == strip(res2.rows)
    speedup = r1["wall_s"] / r2["wall_s"]
    rows = [r1, r2]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "flexarm_ocp", "sweep",
                               str(HERE / "studies" / "montecarlo.toml"), "--out",
                               os.path.join(tmp, "mc.csv"), "--plot",
                               os.path.join(tmp, "hist.png"), "--json", "--quiet",
                               "--workers", "2"], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        import csv
        with open(os.path.join(tmp, "mc.csv"), newline="") as f:
            mc = [r for r in csv.DictReader(f) if r["case_status"] == "ok"]
    resid = sorted(float(r["residual_vibration_m"]) for r in mc)
    times = [float(r["case_time_s"]) for r in mc]
    rows.append({"what": "Monte-Carlo: 1 plan, 200 replays, 2 workers", "cases": len(mc),
                 "wall_s": wall, "sum_case_s": sum(times),
                 "median_case_s": statistics.median(times) if times else None,
                 "ok": len(mc), "engine": "flexarm sweep (exit %d)" % done.returncode,
                 "residual_median_mm": 1e3 * statistics.median(resid) if resid else None,
                 "residual_p95_mm": 1e3 * resid[int(0.95 * (len(resid) - 1))] if resid else None,
                 "residual_max_mm": 1e3 * resid[-1] if resid else None})
    targets = [
        {"what": "speed-up of 2 workers over 1 (2 cores)", "target": ">= 1.7",
         "measured": f"{speedup:.2f}", "met": speedup >= 1.7},
        {"what": "engine overhead per case, % of the median case (2 workers)", "target": "< 5",
         "measured": f"{r2['overhead_pct_of_median']:.1f}",
         "met": r2["overhead_pct_of_median"] < 5},
        {"what": "engine overhead per case, % of the median case (serial)", "target": "< 5",
         "measured": f"{r1['overhead_pct_of_median']:.2f}",
         "met": r1["overhead_pct_of_median"] < 5},
        {"what": "rows of 1 and 2 workers identical (timings aside)", "target": "yes",
         "measured": "yes" if same else "no", "met": same},
        {"what": "Monte-Carlo study: 200 cases ok from one command", "target": "200",
         "measured": str(len(mc)), "met": len(mc) == 200 and done.returncode == 0},
    ]
    return report("sweep", rows, ["what", "cases", "wall_s", "sum_case_s", "median_case_s",
                                  "overhead_per_case_s", "overhead_pct_of_median", "ok",
                                  "failed", "error", "residual_median_mm", "residual_p95_mm",
                                  "residual_max_mm"], targets)


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
