"""Start-up time of the ``flexarm`` command and of ``import flexarm_ocp``.

Wall time of a fresh process (median of 5 runs each): ``flexarm --help``, ``flexarm simulate
--help``, an argument error (``flexarm simulate --t-final 0``) and ``python -c "import
flexarm_ocp"``, against the full import that loads the library (``fa.simulate``: CasADi,
SciPy, python-control, matplotlib) as the peer row, and the bare interpreter for scale.

Targets (benchmarks/README.md): help and argument errors well under 1 s (< 0.5 s); the package
import < 0.3 s.  Run: ``python benchmarks/bench_startup.py`` (``--quick``: 3 runs each).
"""
import os
import statistics
import subprocess
import sys
import sysconfig
import time

from _common import report


def console_script():
    """The installed ``flexarm`` script run by this interpreter, else ``python -m flexarm_ocp``."""
    path = os.path.join(sysconfig.get_path("scripts"), "flexarm")
    if os.path.isfile(path) and os.access(path, os.X_OK):
        return [sys.executable, path], "flexarm (console script)"
    return [sys.executable, "-m", "flexarm_ocp"], "python -m flexarm_ocp"


def wall(argv, runs):
    """Median and best wall time (s) of ``runs`` fresh processes, and the last exit status."""
    times, code = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        code = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times), code


def main(quick=False):
    runs = 3 if quick else 5
    script, how = console_script()
    py = [sys.executable, "-c"]
    cases = [
        ("flexarm --help", script + ["--help"], 0),
        ("flexarm simulate --help", script + ["simulate", "--help"], 0),
        ("argument error (simulate --t-final 0)", script + ["simulate", "--t-final", "0"], 2),
        ("import flexarm_ocp", py + ["import flexarm_ocp"], 0),
        ("peer: full import (fa.simulate)", py + ["import flexarm_ocp as fa; fa.simulate"], 0),
        ("python -c pass (interpreter alone)", py + ["pass"], 0),
    ]
    rows = []
    for name, argv, expected in cases:
        median, best, code = wall(argv, runs)
        if code != expected:
            sys.exit(f"bench_startup: {name!r} exited {code}, expected {expected}")
        rows.append({"case": name, "median_s": median, "best_s": best, "runs": runs})
    by = {r["case"]: r["median_s"] for r in rows}
    full = by["peer: full import (fa.simulate)"]
    for r in rows:
        r["vs_full_import"] = r["median_s"] / full
    print(f"command: {how}\n")
    targets = [{"what": f"{name} (median of {runs})", "target": "< 0.5 s",
                "measured": f"{by[name]:.3f} s", "met": by[name] < 0.5}
               for name in ("flexarm --help", "flexarm simulate --help",
                            "argument error (simulate --t-final 0)")]
    imp = by["import flexarm_ocp"]
    targets.append({"what": "import flexarm_ocp (median)", "target": "< 0.3 s",
                    "measured": f"{imp:.3f} s (full import {full:.2f} s)", "met": imp < 0.3})
    return report("startup", rows, ["case", "median_s", "best_s", "vs_full_import", "runs"],
                  targets)


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
