#!/usr/bin/env python3
"""The headline plan's residual vibration: the planner's reported figure (its replay on the
geometrically exact model, docs/validation.md §V42) against Exudyn (C++, ANCF Cable2D: another
code and another formulation) in the same run.

The plan: the README's, ``fa.plan(FlexibleArmModel("paper", elements=8), goal=90°,
duration=1 s)`` with today's defaults.  Its torques (linear between the knots) drive Exudyn's arm
(``bench_exudyn_multilink.build_exudyn_arm``: the joint held at the start, the static sag, then
released under the first torque, as the planner starts) for [0, T]; at T the joint is locked as
the planner's verification locks it at an unstable goal (the root node's two slope coordinates
held at their values at T: the root tangent fixed), and the arm vibrates freely for the same
hold (3 s).  Exudyn's residual = the peak lateral tip offset from the locked root tangent over
[T, T + 3 s] (the upright link's static offset is zero: gravity is along it), the planner's
definition.  The lock is an ideal impulsive constraint (the velocities at T projected onto the
locked root's constraint space with Exudyn's mass matrix, as the planner keeps the elastic
momentum), and, for comparison, switched on inside the time integration.  Exudyn is converged
by steps (h, h/2) and elements (n, 2n).  Target: the reported figure within 20 % of Exudyn's
converged one.

Usage: ``python benchmarks/bench_exact_residual.py`` -> results/exact_residual.json.
Needs ``pip install exudyn`` (1.13.6 measured); not a dependency of flexarm_ocp.
"""
from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import report  # noqa: E402
from bench_exudyn_multilink import (  # noqa: E402
    EA_FACTOR,
    _dynamic_settings,
    _static_equilibrium,
    build_exudyn_arm,
    case_arm,
)

import flexarm_ocp as fa  # noqa: E402

HOLD = 3.0
#: (elements, step) of the Exudyn runs: the step and the mesh halved from (8, 1e-4)
RUNS = ((8, 1e-4), (8, 5e-5), (16, 5e-5), (32, 5e-5))


def the_plan():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        p = fa.plan(fa.FlexibleArmModel("paper", elements=8), goal=np.pi / 2, duration=1.0)
        wall = time.perf_counter() - t0
    return p, wall


def _mass_matrix(mbs):
    """Exudyn's ODE2 mass matrix (constant for ANCF cables), as ComputeLinearizedSystem gets it."""
    import exudyn as exu
    solver = exu.MainSolverStatic()
    solver.InitializeSolver(mbs, exu.SimulationSettings())
    solver.ComputeMassMatrix(mbs)
    n = solver.GetODE2size()
    return np.array(solver.GetSystemMassMatrix())[:n, :n]


def exudyn_residual(elements, h, times, vals, T, impulse=True):
    """Exudyn's residual vibration of the plan (m) and wall time.

    [0, T] under the plan's torques; at T the root tangent is locked.  ``impulse``: as an ideal
    impulsive constraint (the velocities projected, M-orthogonally, onto the locked and pinned
    root's constraint space: v+ = v - M^-1 C^T (C M^-1 C^T)^-1 C v), then the hold from that
    state with the lock active; otherwise the lock is switched on at T within the time
    integration (generalized-alpha enforces it from the next step)."""
    import exudyn as exu
    from exudyn.itemInterface import (
        LoadTorqueVector,
        MarkerBodyRigid,
        MarkerNodeCoordinate,
        NodePointGround,
        ObjectConnectorCoordinate,
    )
    arm = case_arm("paper", elements)
    SC, mbs, info = build_exudyn_arm(arm, EA_FACTOR, "equilibrium")
    link = info["links"][0]
    root = link["nodes"][0]
    marker = mbs.AddMarker(MarkerBodyRigid(bodyNumber=link["elements"][0],
                                           localPosition=[0, 0, 0]))

    state = {}

    def tau(mbs, t, load):          # the hold after the lock (its own clock): the final torque
        return [0.0, 0.0, float(vals[-1] if "hold" in state else np.interp(t, times, vals))]
    mbs.AddLoad(LoadTorqueVector(markerNumber=marker, loadVectorUserFunction=tau))
    nG = mbs.AddNode(NodePointGround(referenceCoordinates=[0, 0, 0]))
    mG = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nG, coordinate=0))
    locks = [mbs.AddObject(ObjectConnectorCoordinate(
        markerNumbers=[mG, mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=root, coordinate=c))],
        activeConnector=False)) for c in (2, 3)]
    mbs.Assemble()
    _static_equilibrium(mbs, info)                # joint held, then released under tau(0)

    def lock(q):
        for lk, c in zip(locks, (2, 3)):
            mbs.SetObjectParameter(lk, "offset", float(q[c]))
            mbs.SetObjectParameter(lk, "activeConnector", True)
        state["slope"] = np.array([1.0 + q[2], q[3]])

    t0 = time.perf_counter()
    if impulse:
        mbs.SolveDynamic(_dynamic_settings(h, T))
        cur = exu.ConfigurationType.Current
        q = np.array(mbs.systemData.GetODE2Coordinates(configuration=cur))
        v = np.array(mbs.systemData.GetODE2Coordinates_t(configuration=cur))
        i0 = mbs.GetNodeODE2Index(root)
        C = np.zeros((4, q.size))
        C[np.arange(4), i0 + np.arange(4)] = 1.0      # root x, y pinned; slopes locked
        Minv_Ct = np.linalg.solve(_mass_matrix(mbs), C.T)
        v = v - Minv_Ct @ np.linalg.solve(C @ Minv_Ct, C @ v)
        lock(q[i0:i0 + 4])          # (the static solver above reset the current state)
        state["hold"] = True
        mbs.Assemble()
        ini = exu.ConfigurationType.Initial
        mbs.systemData.SetODE2Coordinates(q, configuration=ini)
        mbs.systemData.SetODE2Coordinates_t(v, configuration=ini)
        mbs.SolveDynamic(_dynamic_settings(h, HOLD))
        data = np.array(mbs.GetSensorStoredData(info["tip_sensor"]))
        after = data[:, 0] >= 0.0
    else:
        def pre_step(mbs, t):
            if "slope" not in state and t >= T - 1e-12:
                lock(mbs.GetNodeOutput(root, exu.OutputVariableType.Coordinates))
            return True
        mbs.SetPreStepUserFunction(pre_step)
        mbs.SolveDynamic(_dynamic_settings(h, T + HOLD))
        data = np.array(mbs.GetSensorStoredData(info["tip_sensor"]))
        after = data[:, 0] >= T + h
    wall = time.perf_counter() - t0
    d = state["slope"] / np.linalg.norm(state["slope"])
    lateral = d[0] * data[after, 2] - d[1] * data[after, 1]   # root pinned at the origin
    return float(np.max(np.abs(lateral))), wall


def main():
    p, plan_wall = the_plan()
    T = float(p.duration)
    times = np.append(p.t, T + HOLD + 1.0)
    vals = np.append(p.tau[:, 0], p.tau[-1, 0])
    print(f"plan: success {p.success}, reported residual {p.residual_vibration * 1e3:.4f} mm "
          f"({p.verification_reference}), floating-frame "
          f"{p.floating_frame_residual_vibration * 1e3:.4f} mm, hold {p.replay.hold_mode}, "
          f"{plan_wall:.1f} s", flush=True)
    rows = [{"code": "flexarm_ocp plan (reported)", "model": p.verification_reference,
             "elements": p.verification_model.arm.links[0].elements, "step_s": None,
             "residual_mm": p.residual_vibration * 1e3, "wall_s": plan_wall},
            {"code": "flexarm_ocp plan (floating frame, 2x elements)", "model": "floating frame",
             "elements": p.floating_frame_model.arm.links[0].elements, "step_s": None,
             "residual_mm": p.floating_frame_residual_vibration * 1e3, "wall_s": None}]
    for n, h in RUNS:
        for impulse in (True, False):
            res, wall = exudyn_residual(n, h, times, vals, T, impulse)
            how = "impulse" if impulse else "in the integration"
            rows.append({"code": "Exudyn", "model": f"ANCF Cable2D, lock {how}", "elements": n,
                         "step_s": h, "residual_mm": res * 1e3, "wall_s": wall})
            print(f"  Exudyn {n} el, h {h:g}, lock {how}: residual {res * 1e3:.4f} mm "
                  f"({wall:.1f} s)", flush=True)
    ex = {(r["elements"], r["step_s"]): r["residual_mm"] for r in rows
          if r["code"] == "Exudyn" and "impulse" in r["model"]}
    gen = {(r["elements"], r["step_s"]): r["residual_mm"] for r in rows
           if r["code"] == "Exudyn" and "impulse" not in r["model"]}
    conv = ex[(32, 5e-5)]
    mesh = abs(ex[(32, 5e-5)] - ex[(16, 5e-5)]) / conv
    step = abs(ex[(8, 5e-5)] - ex[(8, 1e-4)]) / ex[(8, 5e-5)]
    rep = rows[0]["residual_mm"]
    targets = [
        {"what": "Exudyn converged: change from 16 to 32 elements / from h 1e-4 to 5e-5 (8 el)",
         "target": "< 5 %", "measured": f"{100 * mesh:.2g} % / {100 * step:.2g} %",
         "met": bool(mesh < 0.05 and step < 0.05)},
        {"what": "reported residual (exact model) vs Exudyn's converged residual, README plan",
         "target": "within 20 %",
         "measured": f"{rep:.4f} vs {conv:.4f} mm ({100 * (rep / conv - 1):+.1f} %)",
         "met": bool(abs(rep / conv - 1) <= 0.2)},
        {"what": "the same with the lock switched on inside the time integration (32 el)",
         "target": "reported", "measured": f"{rep:.4f} vs {gen[(32, 5e-5)]:.4f} mm",
         "met": True},
        {"what": "floating-frame figure vs Exudyn's converged residual (for comparison)",
         "target": "reported", "measured": f"{rows[1]['residual_mm']:.4f} vs {conv:.4f} mm",
         "met": True},
    ]
    report("exact_residual", rows, ["code", "model", "elements", "step_s", "residual_mm",
                                    "wall_s"], targets)


if __name__ == "__main__":
    main()
