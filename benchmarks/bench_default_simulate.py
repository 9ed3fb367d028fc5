#!/usr/bin/env python3
"""What ``fa.simulate(model, t_final)`` gives with nothing chosen, next to Exudyn in the same run.

A growth table over links x elements x stiffening of free swings under gravity, from rest and
undeformed (the comparison of record of ``bench_exudyn_multilink.py``, whose Exudyn model of an
``Arm`` is reused here: ANCF cable elements, generalized-alpha with rho_inf = 0.9, fixed steps):

* **flexarm_ocp default**: a fresh ``FlexibleArmModel(arm)`` (or ``geometric_stiffening='exact'``)
  and ``fa.simulate(model, T, x0=zeros)`` — method 'auto' (radau5 for the stiffened model),
  tolerances and compilation left at their defaults.  Its wall time is measured twice: with an
  empty compile cache (``first``: includes compiling the stage residuals) and again on another
  fresh model (``cached``: what every later run of that arm costs; the figure compared).
  The tip error is measured against a converged run of the same model by another method:
  CVODES (BDF) at rtol 1e-11, atol 1e-13, compiled, in a subprocess under a time limit, cached on
  disk; where it does not finish, radau5 at rtol 1e-10 (the table says which).  Both are run
  where they finish, and their distance is reported (``reference_check_m``).
* **Exudyn**: wall time of ``SolveDynamic`` at a few fixed steps and the tip error against its own
  step-converged reference (step 1e-5 s), and the step and time at which it first reaches 1e-5 m.
  Exudyn's model differs from the inextensible one by its axial stretch (EA = 1e5 EI / L^2) and,
  for 'second-order' rows, by the second-order foreshortening: the distance between the two
  references is printed, not counted as an error of either.

Usage:
    python benchmarks/bench_default_simulate.py              # all cases -> results/default_simulate.json
    python benchmarks/bench_default_simulate.py --quick      # paper 8 and two-link 8 only
    python benchmarks/bench_default_simulate.py --no-exudyn  # flexarm_ocp rows only

Needs ``pip install exudyn`` (1.13.6 measured) for the Exudyn columns; not a dependency.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import report  # noqa: E402
from bench_exudyn_multilink import DT_OUT, EA_FACTOR, case_arm  # noqa: E402
from bench_exudyn_multilink import _reference as exudyn_solve  # noqa: E402

#: (arm, elements per link, duration, stiffenings, Exudyn steps)
CASES = [
    ("paper", 8, 2.0, ("default",), (5e-4, 2.5e-4, 1e-4)),
    ("paper", 16, 2.0, ("default",), (2.5e-4, 1e-4, 5e-5)),
    ("two-link", 4, 1.5, ("default", "exact"), (1e-3, 5e-4, 2.5e-4)),
    ("two-link", 8, 1.5, ("default", "exact"), (1e-3, 5e-4, 2.5e-4)),
    ("two-link", 16, 1.5, ("default",), (1e-3, 5e-4, 2.5e-4)),
    ("three-link", 4, 1.5, ("default",), (1e-3, 5e-4, 2.5e-4)),
    ("three-link", 8, 1.5, ("default",), (1e-3, 5e-4, 2.5e-4)),
]
QUICK = [("paper", 8), ("two-link", 8)]
TARGET_M = 1e-5          # the accuracy every row must reach
EXUDYN_REF_STEP = 1e-5


def _model(arm, stiffening):
    import flexarm_ocp as fa
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # the note on the exact fallback
        return fa.FlexibleArmModel(arm) if stiffening == "default" else fa.FlexibleArmModel(
            arm, geometric_stiffening=stiffening)


def _tip_on_grid(res, T):
    grid = np.round(np.arange(0.0, T + 0.5 * DT_OUT, DT_OUT), 10)
    return np.column_stack([np.interp(grid, res.t, res.tip_position[:, k]) for k in (0, 1)])


def _reference_worker(name, nel, T, stiffening, method, out):
    """Child process: a converged run, written to ``out`` (npz)."""
    import flexarm_ocp as fa
    model = _model(case_arm(name, nel), stiffening)
    kw = (dict(method="cvodes", rtol=1e-11, atol=1e-13, compiled=True) if method == "cvodes"
          else dict(method="radau5", rtol=1e-10, atol=1e-12))
    res = fa.simulate(model, T, x0=np.zeros(model.nq), output_dt=DT_OUT, **kw)
    np.savez(out, tip=_tip_on_grid(res, T), success=res.success, wall=res.wall_time,
             steps=res.steps, stiffening=model.stiffening, nq=model.nq)


def reference(name, nel, T, stiffening, timeout, folder):
    """(tip on the output grid, what it is, the distance between the two references) of a
    converged run: CVODES at rtol 1e-11 where it finishes, else radau5 at rtol 1e-10; both are
    run (each under the time limit, cached on disk) so that they check each other."""
    found = {}
    for method in ("cvodes", "radau5"):
        path = Path(folder) / f"ref_{name}{nel}_{stiffening}_{method}.npz"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            try:
                subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", name,
                                str(nel), str(T), stiffening, method, str(path)],
                               timeout=timeout, check=True)
            except (subprocess.TimeoutExpired, subprocess.CalledProcessError):
                print(f"  reference {method}: not within {timeout:g} s", flush=True)
                continue
        d = np.load(path)
        if bool(d["success"]):
            what = "cvodes rtol 1e-11" if method == "cvodes" else "radau5 rtol 1e-10"
            found[method] = (d["tip"], f"{what} ({float(d['wall']):.0f} s)")
    if not found:
        return None, "none finished", None
    check = (float(np.max(np.linalg.norm(found["cvodes"][0] - found["radau5"][0], axis=1)))
             if len(found) == 2 else None)
    return (*found.get("cvodes", found.get("radau5")), check)


def flexarm_default(arm, T, stiffening):
    """(wall of the first run with an empty compile cache, wall cached, result, model)."""
    import flexarm_ocp as fa
    walls = []
    with tempfile.TemporaryDirectory() as cache:
        old = os.environ.get("FLEXARM_CACHE")
        os.environ["FLEXARM_CACHE"] = cache
        try:
            for _ in range(2):      # each on a fresh model: nothing kept but the disk cache
                model = _model(arm, stiffening)
                with warnings.catch_warnings():   # the preset two-link bends beyond 10 %
                    warnings.simplefilter("ignore")
                    t0 = time.perf_counter()
                    res = fa.simulate(model, T, x0=np.zeros(model.nq), output_dt=DT_OUT)
                    walls.append(time.perf_counter() - t0)
        finally:
            if old is None:
                os.environ.pop("FLEXARM_CACHE")
            else:
                os.environ["FLEXARM_CACHE"] = old
    return walls[0], walls[1], res, model


def exudyn_rows(arm, T, steps):
    """Exudyn's wall times and tip errors against its own reference at EXUDYN_REF_STEP (Newton
    relTol 1e-8, or 1e-7 / 1e-6 where round-off at tiny steps keeps it from 1e-8)."""
    ref = exudyn_solve(arm, T, EXUDYN_REF_STEP, EA_FACTOR, "undeformed")
    rows = []
    for h in steps:
        r = exudyn_solve(arm, T, h, EA_FACTOR, "undeformed")
        if ref is None or r is None:
            rows.append(dict(h=h, failed=True))
            continue
        rows.append(dict(h=h, wall_s=r["wall"],
                         tip_err_m=float(np.max(np.linalg.norm(r["tip"] - ref["tip"], axis=1)))))
        print(f"  Exudyn h = {h:g}: {r['wall']:.3f} s, tip error {rows[-1]['tip_err_m']:.2e} m",
              flush=True)
    return ref, rows


def run(args):
    rows = []
    cases = [c for c in CASES if not args.quick or (c[0], c[1]) in QUICK]
    for name, nel, T, stiffenings, steps in cases:
        arm = case_arm(name, nel)
        print(f"\n== {name}, {len(arm.links)} link(s) x {nel} elements, {T:g} s", flush=True)
        ex_ref, ex = (None, []) if args.no_exudyn else exudyn_rows(arm, T, steps)
        reach = [r for r in ex if not r.get("failed") and r["tip_err_m"] <= TARGET_M]
        ex_best = min(reach, key=lambda r: r["wall_s"]) if reach else None
        for st in stiffenings:
            first, cached, res, model = flexarm_default(arm, T, st)
            tip = _tip_on_grid(res, T)
            ref, what, check = reference(name, nel, T, st, args.ref_timeout, args.ref_cache)
            err = None if ref is None else float(np.max(np.linalg.norm(tip - ref, axis=1)))
            row = dict(arm=name, links=len(arm.links), elements=nel, nq=model.nq,
                       stiffening=model.stiffening, t_final=T, method=res.stats["method"],
                       compiled=res.stats["compiled"], steps=res.steps, first_s=first,
                       cached_s=cached, tip_err_m=err, reference=what, reference_check_m=check,
                       exudyn_h_s=None if ex_best is None else ex_best["h"],
                       exudyn_s=None if ex_best is None else ex_best["wall_s"],
                       exudyn_err_m=None if ex_best is None else ex_best["tip_err_m"],
                       exudyn_rows=ex,
                       vs_exudyn_model_m=None if ex_ref is None else float(
                           np.max(np.linalg.norm(tip - ex_ref["tip"], axis=1))))
            if ex_best is not None:
                row["speedup"] = ex_best["wall_s"] / cached
            print(f"  flexarm default ({row['stiffening']}, {row['method']}): first "
                  f"{first:.2f} s, cached {cached:.3f} s, {res.steps} steps, tip error "
                  f"{err if err is None else f'{err:.2e}'} m vs {what}", flush=True)
            rows.append(row)
    return rows


def targets(rows):
    out = []
    for r in rows:
        if r["exudyn_s"] is None or r["tip_err_m"] is None:
            continue
        key = f"{r['arm']} {r['links']}x{r['elements']} {r['stiffening']}"
        met = r["tip_err_m"] <= TARGET_M and r["cached_s"] <= r["exudyn_s"]
        out.append(dict(what=f"{key}: default simulate within 1e-5 m, no slower than Exudyn "
                             f"at its first step within 1e-5 m ({r['exudyn_h_s']:g} s)",
                        target=f"<= 1e-5 m and <= {r['exudyn_s']:.3f} s",
                        measured=f"{r['tip_err_m']:.1e} m in {r['cached_s']:.3f} s "
                                 f"(first run {r['first_s']:.2f} s)", met=bool(met)))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="paper 8 and two-link 8 only")
    ap.add_argument("--no-exudyn", action="store_true", help="skip the Exudyn columns")
    ap.add_argument("--ref-timeout", type=float, default=300.0,
                    help="time limit of each reference run (s)")
    ap.add_argument("--ref-cache", default=os.path.join(tempfile.gettempdir(),
                                                        "flexarm_default_refs"),
                    help="folder caching the references (delete to recompute)")
    ap.add_argument("--worker", nargs=6, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        name, nel, T, st, method, out = args.worker
        _reference_worker(name, int(nel), float(T), st, method, out)
        return
    if not args.no_exudyn:
        try:
            import exudyn  # noqa: F401   (a peer, not a dependency)
        except ImportError:
            print("exudyn is not installed (pip install exudyn): flexarm_ocp rows only")
            args.no_exudyn = True
    rows = run(args)
    report("default_simulate", rows,
           ["arm", "links", "elements", "nq", "stiffening", "method", "steps", "first_s",
            "cached_s", "tip_err_m", "exudyn_h_s", "exudyn_s", "exudyn_err_m", "speedup",
            "vs_exudyn_model_m", "reference", "reference_check_m"], targets(rows))


if __name__ == "__main__":
    main()
