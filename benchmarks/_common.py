"""Shared helpers of the benchmark scripts: timing, machine facts, table and JSON output."""
from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def best_time(fn, repeat=5, number=1):
    """Best wall time of ``number`` calls of fn, over ``repeat`` trials, per call (s)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def machine():
    """A few facts about the machine the benchmark ran on."""
    import casadi
    import numpy
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "casadi": casadi.__version__, "numpy": numpy.__version__}


def report(name, rows, columns, targets):
    """Print a table and write ``results/<name>.json``.

    Parameters
    ----------
    name : str
        Benchmark name (file stem of the JSON).
    rows : list of dict
        One dict per measured case.
    columns : list of str
        Keys of ``rows`` to print, in order.
    targets : list of dict
        Each with ``what``, ``target``, ``measured`` and ``met``.
    """
    widths = [max(len(c), *(len(_fmt(r.get(c))) for r in rows)) for c in columns]
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths)))
    for r in rows:
        print("  ".join(_fmt(r.get(c)).ljust(w) for c, w in zip(columns, widths)))
    print()
    for t in targets:
        print(f"[{'met' if t['met'] else 'NOT MET'}] {t['what']}: {t['measured']} "
              f"(target {t['target']})")
    RESULTS.mkdir(exist_ok=True)
    out = {"benchmark": name, "machine": machine(), "date": time.strftime("%Y-%m-%d %H:%M"),
           "rows": rows, "targets": targets}
    (RESULTS / f"{name}.json").write_text(json.dumps(out, indent=2))
    return out


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)
