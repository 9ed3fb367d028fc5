"""``flexarm plan``: a rest-to-rest motion that leaves the tip still."""
from __future__ import annotations

import dataclasses
import sys

import numpy as np

from ..core.options import Limits, Verification
from .common import (
    UsageError,
    add_model_options,
    build_model,
    check_output_path,
    number_list,
    parse_angles,
    positive_float,
    positive_int,
    print_json,
)


def add_parser(sub, arm_argument):
    """Register the ``plan`` subcommand.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The ``flexarm`` command's subparsers.
    arm_argument : callable
        Adds the optional positional ARM argument to a parser.
    """
    p = sub.add_parser("plan", help="plan a fast rest-to-rest move with no residual vibration")
    arm_argument(p)
    p.add_argument("--goal", type=parse_angles, required=True, metavar="ANGLES",
                   help="goal joint angles, e.g. 90deg or 90deg,-30deg")
    p.add_argument("--start", type=parse_angles, metavar="ANGLES",
                   help="start joint angles (default 0)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--duration", type=positive_float("--duration"), metavar="S",
                   help="duration in s (default 1)")
    g.add_argument("--free-time", action="store_true", help="minimum time")
    p.add_argument("--torque-limit", type=_limits, metavar="NM",
                   help="torque limit(s) in N m (default: the arm file's)")
    p.add_argument("--deflection-limit", type=_deflection, metavar="M|none",
                   help="bound on each link's tip deflection from its base tangent along the "
                        "move, in m (one, or one per link), or 'none'; default 10 %% of each "
                        "link's length, the limit of the model's small-slope kinematics")
    p.add_argument("--intervals", type=_intervals, default="auto", metavar="auto|N",
                   help="collocation intervals: 'auto' (default) refines the mesh until each "
                        "interval's estimated error is within --mesh-tolerance; N: N equal "
                        "intervals")
    p.add_argument("--fixed-elements", action="store_true",
                   help="plan on exactly the arm's (or --elements) element counts; by default "
                        "they are the minimum, doubled per link until the clamped frequencies "
                        "inside the move's bandwidth converge to 1e-3")
    p.add_argument("--mesh-tolerance", type=positive_float("--mesh-tolerance"), metavar="M",
                   help="with --intervals auto: bound on each interval's estimated local "
                        "error as a tip length, in m (default 1e-3 of the arm's reach)")
    p.add_argument("--degree", type=positive_int("--degree"), default=3, metavar="D")
    add_model_options(p)
    p.add_argument("--baseline", choices=("zv", "zvd", "zvdd", "ei"), metavar="zv|zvd|zvdd|ei",
                   help="also build the input-shaped move of the same duration (the rigid "
                        "quintic convolved with this shaper, tuned to the first mode at the "
                        "goal), replay it like the plan and print both (JSON key 'baseline')")
    p.add_argument("--robust", type=_robust, metavar="PATH=LO:HI[,PATH=LO:HI]",
                   help="plan one move robust to these parameter ranges, e.g. "
                        "payload.mass=0:0.03,links[0].EI=-10%%:+10%% (JSON key 'robust')")
    p.add_argument("--samples", type=positive_int("--samples"), metavar="K",
                   help="model instances of --robust, the nominal included (default "
                        "max(5, 2^d + 1))")
    p.add_argument("--robust-mode", choices=("worst", "mean"),
                   help="weigh the worst (default) or the mean residual energy of --robust")
    p.add_argument("--refine", type=int, metavar="R",
                   help="rounds of --robust instance refinement: the worst of 16 more points "
                        "of the box joins the instances (default 3; 0: none)")
    p.add_argument("--residual-tolerance", type=positive_float("--residual-tolerance"),
                   metavar="M", help="with --robust: bound every instance's residual tip "
                                     "vibration (m) instead; with --free-time the shortest "
                                     "such move")
    p.add_argument("--no-verify", action="store_true",
                   help="skip the replays and the rigid baseline")
    p.add_argument("--verify-model", choices=("exact", "floating-frame"), default="exact",
                   metavar="exact|floating-frame",
                   help="the model the plan is judged on: the geometrically exact beam model "
                        "(default; the floating-frame replay on twice the elements is then a "
                        "secondary figure) or the floating-frame model on twice the elements")
    p.add_argument("--out", default="plan.csv", metavar="FILE.csv",
                   help="CSV of the plan on a fine grid (default plan.csv)")
    p.add_argument("--plot", metavar="FILE.png", help="figure of the plan and its replays")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(run=run)


def _intervals(text):
    """``--intervals``: 'auto' or an integer >= 2."""
    if text.strip().lower() == "auto":
        return "auto"
    return positive_int("--intervals")(text)


def _limits(text):
    """``--torque-limit``: one value for every joint, or one per joint (N m, > 0)."""
    vals = _torque_limits(text)
    return vals[0] if len(vals) == 1 else vals


_torque_limits = number_list("--torque-limit", "N m", minimum=0.0, allow_inf=True)
_deflections = number_list("--deflection-limit", "m", minimum=0.0, allow_inf=True)


def _deflection(text):
    """``--deflection-limit``: metres (one, or one per link), or ``none`` (unbounded)."""
    if text.strip().lower() == "none":
        return float("inf")
    vals = _deflections(text)
    return vals[0] if len(vals) == 1 else vals


def _robust(text):
    """``--robust PATH=LO:HI[,PATH=LO:HI]`` → {path: (lo, hi)} (values parsed by the planner,
    which knows the nominal ones: ``-10%``, ``x1.2`` or numbers)."""
    out = {}
    for item in text.split(","):
        path, eq, rng = item.strip().partition("=")
        lo, colon, hi = rng.partition(":")
        if not (eq and colon and path and lo and hi):
            raise UsageError(f"--robust {item.strip()!r} is not allowed: give PATH=LO:HI, e.g. "
                             "payload.mass=0:0.03 or links[0].EI=-10%:+10%, several separated "
                             "by commas")
        if path.strip() in out:
            raise UsageError(f"--robust names {path.strip()} twice: give each parameter once")
        out[path.strip()] = (lo.strip(), hi.strip())
    return out


def run(args) -> int:
    """Plan, report, and write the files (only when the plan succeeded: converged and, unless
    ``--no-verify``, confirmed by its replay; otherwise exit 1 with the reason on stderr).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        Exit status.
    """
    from ..planning import plan  # heavy: imported when the command runs
    from ..planning.settings import plan_keywords  # as above
    for opt, path in (("--out", args.out), ("--plot", args.plot)):
        if path:
            check_output_path(path, opt)
    arm, model = build_model(args)
    progress = None
    if not (args.quiet or args.json):   # progress on stderr: stdout keeps the report
        def progress(event):
            if event.kind == "iteration":
                print(f"  iter {event.iteration:4d}  objective {event.objective:.6e}  "
                      f"infeasibility {event.violation:.2e}", file=sys.stderr)
            elif event.kind == "stage":
                print(f"  {event.message}", file=sys.stderr)
    settings = {"goal": args.goal, "start": args.start, "free_time": args.free_time,
                "duration": None if args.free_time else (args.duration or 1.0),
                "torque_limit": args.torque_limit, "intervals": args.intervals,
                "mesh_tolerance": args.mesh_tolerance, "fixed_elements": args.fixed_elements,
                "deflection_limit": args.deflection_limit,
                "degree": args.degree, "no_verify": args.no_verify,
                "uncertainty": args.robust, "samples": args.samples,
                "robust_measure": args.robust_mode,
                "residual_tolerance": args.residual_tolerance, "refine": args.refine}
    if args.robust is None:
        lone = [flag for flag, v in (("--samples", args.samples),
                                     ("--robust-mode", args.robust_mode),
                                     ("--residual-tolerance", args.residual_tolerance),
                                     ("--refine", args.refine)) if v is not None]
        if lone:
            raise UsageError(f"{lone[0]} is not allowed without --robust PATH=LO:HI: it is an "
                             "option of the robust plan")
    keywords = plan_keywords(settings, progress=progress)
    keywords["verify"] = dataclasses.replace(keywords["verify"], reference=args.verify_model)
    p = plan(model, **keywords)
    shaped = _baseline(args, model, p, progress) if args.baseline and p.success else None
    if p.success:
        p.to_csv(args.out)
        if args.plot:
            p.plot(args.plot)
    report = p.summary()
    if shaped is not None:
        report["baseline"] = shaped.summary()
    if args.json:   # on failure the command line also prints the message on stderr
        print_json(report)
    elif not p.success:   # a failed computation: its message goes to stderr
        print(f"flexarm plan: {p.message}", file=sys.stderr)
    else:
        _print_report(args, p, shaped)
    return 0 if p.success else 1


def _print_report(args, p, shaped):
    """The text report of a successful plan (and its ``--baseline``) on stdout."""
    print(p.message)
    if p.residual_vibration is not None:
        ratio = p.vibration_ratio
        print(f"residual vibration {1e3 * p.residual_vibration:.4g} mm"
              + (f" (rigid plan: {1e3 * p.rigid_residual_vibration:.4g} mm, "
                 f"{ratio:.0f}x more)" if ratio else "")
              + f"; tracking {p.tracking_error:.2g} rad")
        conv = p.reference_convergence
        if conv is not None:
            n = ["+".join(str(k) for k in e) for e in conv["elements"]]
            coarse = 1e3 * conv["residual_vibration_m"][0]
            print(f"on the exact model ({n[1]} elements; {n[0]}: {coarse:.4g} mm"
                  + ("" if conv["converged"] else ", not converged") + ")"
                  + ("" if p.floating_frame_residual_vibration is None else
                     "; floating-frame replay "
                     f"{1e3 * p.floating_frame_residual_vibration:.4g} mm"))
    if p.robust is not None and p.robust.replayed is not None:
        r = p.robust
        print(f"robust over {r.box.describe()}: worst residual vibration "
              f"{1e3 * np.max(r.replayed):.4g} mm over {len(r.points)} instances "
              f"(predicted {1e3 * np.max(r.predicted):.4g} mm)")
    if shaped is not None:
        print(f"baseline: {shaped.message}"
              + (f"; residual vibration {1e3 * shaped.residual_vibration:.4g} mm"
                 if shaped.residual_vibration is not None else ""))
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))

def _baseline(args, model, p, progress):
    """The shaped move of the plan's duration, replayed like the plan (``--baseline``)."""
    from ..shaping import shaped_move  # heavy: imported when the command runs
    if progress:
        print(f"  {args.baseline}-shaped baseline of the same duration", file=sys.stderr)
    return shaped_move(model, args.goal, start=args.start, kind=args.baseline,
                       duration=p.duration, limits=Limits(torque=args.torque_limit),
                       verify=Verification(replay=not args.no_verify, baseline=False),
                       progress=progress)
