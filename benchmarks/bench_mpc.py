"""Model predictive control: per-step solve time in the closed loop, and MPC against the
clipped LQR (docs/validation.md §V32).

Each case runs ``fa.simulate`` on the full finite-element model with geometric stiffening
(not the prediction model) for 3 s from a 30° offset (alternating in sign along a chain),
T = 2 ms, horizon 50, the default prediction model (2 clamped modes per link where that does
not cause spillover; the paper arm needs 7, the two-link preset all 8 per link), with the
torque limit and a tip-deflection bound active.  The per-step time is the wall time of each
controller call (state projection, QP build-up, solve, bookkeeping) on this shared machine,
with ``ctrl.timing()``'s overruns of the period and fallbacks, and for NMPC-RTI its feedback
(QP after the measurement) and preparation phases, its prediction integrator (RK4 with
exact Jacobians, or the exponential integrator where RK4 would not fit the period) and how
many preparations took new sensitivities;
``same_work_p99_ms`` repeats one sample's identical work 500 times, so its spread is the
machine's scheduling jitter, not the solver's.  Targets: linear MPC median <= 0.2 ms and
p99 <= 1 ms; NMPC-RTI feedback median <= 0.5 ms and whole-step p99 <= 2 ms; no overrun in 3 s;
the seed arm's NMPC-RTI median <= 2 ms; MPC keeps the deflection bound to 5 % (the bound is on
the prediction model's deflection, read on the full model) that the clipped LQR violates,
keeps the torque limit, and settles no later (lab rig, seed arm; the two-link preset does not
settle within 3 s under its limits, its rows are timing rows).
With do-mpc installed (an optional peer: ``pip install do-mpc``), the same linear problem
solved by do-mpc (IPOPT on its CasADi NLP, benchmarks/_do_mpc_peer.py) runs the same closed
loop on the lab rig, each ``make_step`` timed.
Run: ``python benchmarks/bench_mpc.py [--quick]`` (quick: lab-rig only).
"""
import sys
import warnings

import _do_mpc_peer
import numpy as np
from _common import report

import flexarm_ocp as fa

T = 2e-3
#: arm: (torque limit N m per joint, deflection bound m, MPC angle tolerance deg)
CASES = {"lab-rig": (0.05, 6e-3, 1.0), "paper": (30.0, 17e-3, 0.7),
         "two-link": ([0.4, 0.2], 2e-3, 1.0)}
#: arms compared with the clipped LQR for settling (the two-link preset does not settle
#: within 3 s under these torque limits: its rows are timing rows)
COMPARED = ("lab-rig", "paper")
#: the start: 30° from the goal, alternating in sign along the chain
START_DEG = 30.0


def closed_loop(model, eq, x0, ctrl, t_final):
    r = fa.simulate(model, t_final, x0=x0, controller=ctrl, control_period=T)
    return r, fa.step_metrics(r, model, eq)


def _case(arm):
    """The arm's limits, its full model, the goal and the 30° start."""
    tl, bound, at = CASES[arm]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = fa.FlexibleArmModel(arm)
    nj = model.n_joints
    eq = model.static_equilibrium(np.zeros(nj))
    x0 = model.static_equilibrium(np.radians(START_DEG) * (-1.0) ** np.arange(nj)).x
    return tl, bound, at, model, eq, x0


def _loop_fields(r, m, bound, tl):
    """The closed loop's outcome columns."""
    return {"settling_s": m["settling_time_s"], "peak_defl_mm": m["peak_tip_deflection_m"] * 1e3,
            "bound_mm": bound * 1e3,
            "peak_torque_ratio": float(np.max(np.abs(np.asarray(r.tau)) / np.asarray(tl))),
            "torque_limit": tl}


def measure(arm, kind, t_final=3.0):
    tl, bound, at, model, eq, x0 = _case(arm)
    ctrl = fa.mpc(model, eq, kind=kind, limits=fa.Limits(torque=tl, deflection=bound),
                  angle_tolerance=np.radians(at))
    r, m = closed_loop(model, eq, x0, ctrl, t_final)
    tm = ctrl.timing()                                # before the repeated work below resets it
    st = np.asarray(ctrl.step_times[1:])              # the first call builds caches
    # the machine's own jitter: the same sample (same state, held torque, warm start) again
    # and again, identical work each time
    x_mid = r.x[np.searchsorted(r.t, 0.1)]
    same = []
    with fa.single_blas_thread():                     # as simulate runs its loop
        for _ in range(500):
            ctrl.reset()
            ctrl(0.0, x_mid)
            same.append(ctrl.step_times[-1])
    split = {}
    if kind == "nmpc":
        split = {"linearizations": tm["linearizations"],
                 "feedback_median_ms": tm["feedback"]["median_s"] * 1e3,
                 "feedback_p99_ms": tm["feedback"]["p99_s"] * 1e3,
                 "preparation_median_ms": tm["preparation"]["median_s"] * 1e3}
    return {"arm": arm, "kind": kind, "modes": ctrl.prediction_model.modes[0],
            "integrator": getattr(ctrl.engine, "integrator", None),
            "success": bool(r.success), "failures": ctrl.failures,
            "overruns": int(np.count_nonzero(st > tm["budget_s"])),   # after the first call
            "fallbacks": tm["fallbacks"],
            "budget_ms": None if tm["budget_s"] is None else tm["budget_s"] * 1e3, **split,
            "median_ms": float(np.median(st)) * 1e3,
            "p99_ms": float(np.percentile(st, 99)) * 1e3, "max_ms": float(st.max()) * 1e3,
            "same_work_median_ms": float(np.median(same)) * 1e3,
            "same_work_p99_ms": float(np.percentile(same, 99)) * 1e3,
            **_loop_fields(r, m, bound, tl)}


def clipped_lqr(arm, t_final=3.0):
    tl, bound, _, model, eq, x0 = _case(arm)
    ref = fa.lqr(model, eq, control_period=T)
    ref.controller.limits = np.broadcast_to(np.asarray(tl, float), (model.n_joints,)).copy()
    r, m = closed_loop(model, eq, x0, ref.controller, t_final)
    return {"arm": arm, "kind": "clipped LQR", "modes": None, "success": bool(r.success),
            **_loop_fields(r, m, bound, tl)}


def do_mpc_row(arm, t_final=3.0):
    """do-mpc on the same linear problem as ``measure(arm, 'linear')`` (optional peer)."""
    tl, bound, at, model, eq, x0 = _case(arm)
    ctrl = fa.mpc(model, eq, limits=fa.Limits(torque=tl, deflection=bound),
                  angle_tolerance=np.radians(at))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r, m, st = _do_mpc_peer.closed_loop(model, eq, x0, ctrl, t_final, T)
    st = st[1:]
    return {"arm": arm, "kind": "do-mpc (IPOPT), same problem",
            "modes": ctrl.prediction_model.modes[0], "success": bool(r.success),
            "median_ms": float(np.median(st)) * 1e3,
            "p99_ms": float(np.percentile(st, 99)) * 1e3, "max_ms": float(st.max()) * 1e3,
            "overruns": int(np.sum(st > T)), "fallbacks": None, **_loop_fields(r, m, bound, tl)}


def main(quick=False):
    arms = ["lab-rig"] if quick else list(CASES)
    rows = []
    for arm in arms:
        rows += [measure(arm, "linear")]
        rows += [measure(arm, "nmpc")]
        rows += [clipped_lqr(arm)]
    if _do_mpc_peer.available():
        rows += [do_mpc_row("lab-rig")]
    by = {(r["arm"], r["kind"]): r for r in rows}
    lab_lin, lab_nmpc = by[("lab-rig", "linear")], by[("lab-rig", "nmpc")]
    targets = [
        {"what": "linear MPC per-step median / p99, lab-rig, N=50, T=2 ms, limits active",
         "target": "<= 0.2 ms / <= 1 ms",
         "measured": f"{lab_lin['median_ms']:.3f} / {lab_lin['p99_ms']:.3f} ms",
         "met": lab_lin["median_ms"] <= 0.2 and lab_lin["p99_ms"] <= 1.0},
        {"what": "NMPC-RTI feedback-phase median / whole-step p99, lab-rig, N=50, T=2 ms",
         "target": "<= 0.5 ms / <= 2 ms",
         "measured": f"{lab_nmpc['feedback_median_ms']:.3f} / {lab_nmpc['p99_ms']:.3f} ms",
         "met": lab_nmpc["feedback_median_ms"] <= 0.5 and lab_nmpc["p99_ms"] <= 2.0},
        {"what": "overruns of the 2 ms period in 3 s, linear and NMPC-RTI, lab-rig",
         "target": "0 / 0", "measured": f"{lab_lin['overruns']} / {lab_nmpc['overruns']} "
                                        f"(max {lab_lin['max_ms']:.2f} / "
                                        f"{lab_nmpc['max_ms']:.2f} ms)",
         "met": lab_lin["overruns"] == 0 and lab_nmpc["overruns"] == 0},
    ]
    peer = by.get(("lab-rig", "do-mpc (IPOPT), same problem"))
    if peer is not None:
        targets.append({
            "what": "lab-rig linear MPC vs do-mpc on the same problem: per-step median, "
                    "p99 (and do-mpc's overruns of 2 ms); settling, peak deflection",
            "target": "faster, same loop",
            "measured": f"{lab_lin['median_ms']:.3f} vs {peer['median_ms']:.1f} ms, "
                        f"{lab_lin['p99_ms']:.3f} vs {peer['p99_ms']:.1f} ms "
                        f"({peer['overruns']} overruns); settling {lab_lin['settling_s']} vs "
                        f"{peer['settling_s']} s, {lab_lin['peak_defl_mm']:.3f} vs "
                        f"{peer['peak_defl_mm']:.3f} mm",
            "met": bool(lab_lin["median_ms"] < peer["median_ms"]
                        and abs(lab_lin["peak_defl_mm"] - peer["peak_defl_mm"])
                        <= 0.01 * peer["bound_mm"])})
    if ("paper", "nmpc") in by:
        pn = by[("paper", "nmpc")]
        targets.append({"what": "seed-arm NMPC-RTI whole-step median (7-mode prediction model, "
                                f"{pn['integrator']} integrator), closed loop 3 s",
                        "target": "<= 2 ms", "measured": f"{pn['median_ms']:.3f} ms "
                                                       f"(p99 {pn['p99_ms']:.2f} ms)",
                        "met": pn["median_ms"] <= 2.0})
    for arm in [a for a in arms if a in COMPARED]:
        lq = by[(arm, "clipped LQR")]
        for kind in ("linear", "nmpc"):
            r = by[(arm, kind)]
            ok = (r["success"] and r["peak_defl_mm"] <= 1.05 * r["bound_mm"]
                  and lq["peak_defl_mm"] > r["bound_mm"]
                  and r["peak_torque_ratio"] <= 1 + 1e-9
                  and r["settling_s"] is not None and lq["settling_s"] is not None
                  and r["settling_s"] <= lq["settling_s"])
            targets.append({
                "what": f"{arm} {kind} MPC vs clipped LQR from 30deg: deflection bound kept "
                        "(LQR violates it), torque limit kept, settles no later",
                "target": "all", "met": bool(ok),
                "measured": f"defl {r['peak_defl_mm']:.3f} vs {lq['peak_defl_mm']:.3f} mm "
                            f"(bound {r['bound_mm']:.3g}), settling {r['settling_s']} vs "
                            f"{lq['settling_s']} s"})
    return report("mpc", rows, ["arm", "kind", "modes", "integrator", "success", "median_ms",
                                "p99_ms",
                                "max_ms", "overruns", "fallbacks", "linearizations", "feedback_median_ms",
                                "preparation_median_ms", "same_work_p99_ms", "settling_s",
                                "peak_defl_mm", "bound_mm", "peak_torque_ratio"],
                  targets)


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
