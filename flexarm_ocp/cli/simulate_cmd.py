"""``flexarm simulate``: forward simulation, CSV and figures."""
from __future__ import annotations

import numpy as np

from ..io.files import atomic_path
from .common import METHOD_NAMES as METHODS   # --method choices without loading the simulation
from .common import (UsageError, add_model_options, build_model, check_output_path,
                     number_list, parse_angles, positive_float, print_json)


def add_parser(sub, arm_argument):
    """Register the ``simulate`` subcommand.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The ``flexarm`` command's subparsers.
    arm_argument : callable
        Adds the optional positional ARM argument to a parser.
    """
    p = sub.add_parser("simulate", help="simulate the arm (default: the paper's released arm)")
    arm_argument(p)
    add_model_options(p)
    p.add_argument("--t-final", type=positive_float("--t-final"), default=2.0, metavar="S",
                   help="simulated time in s (default 2)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--torque", type=number_list("--torque", "N m"), metavar="NM",
                   help="constant joint torques, comma-separated (default 0)")
    g.add_argument("--torque-csv", metavar="FILE",
                   help="torque samples: columns t, tau1, ... (header row; linear hold)")
    g.add_argument("--joint-motion-csv", metavar="FILE",
                   help="prescribed joint motion (a stiff servo): a CSV with a header naming "
                        "t and theta1.. (rad), e.g. a plan.csv (other columns are ignored); "
                        "interpolated by a C2 cubic spline, the last pose held. The "
                        "arm starts in its static equilibrium at the first angles; the torque "
                        "columns report the drive torque")
    p.add_argument("--theta0", type=parse_angles, metavar="ANGLES",
                   help="initial joint angles (default 0: horizontal); the arm starts at rest, "
                        "undeformed, as in the paper")
    p.add_argument("--output-dt", type=positive_float("--output-dt"), metavar="S",
                   help="output step (default max(1 ms, t_final/2000))")
    p.add_argument("--method", choices=sorted(METHODS), default="cvodes",
                   help="integrator (default cvodes, BDF)")
    p.add_argument("--rtol", type=positive_float("--rtol"), default=1e-8,
                   help="relative tolerance (default 1e-8)")
    p.add_argument("--step-size", type=positive_float("--step-size"), metavar="S",
                   help="step of the fixed-step methods radau, rosenbrock, rk4 "
                        "(default min(1 ms, output step))")
    p.add_argument("--compiled", action="store_true",
                   help="evaluate the dynamics as C compiled with the system compiler (gcc/cc;"
                        " cached on disk): about 2.3x faster on long runs")
    p.add_argument("--out", default="simulation.csv", metavar="FILE.csv",
                   help="CSV output (default simulation.csv)")
    p.add_argument("--plot", default="simulation.png", metavar="FILE.png",
                   help="figure: angles, torques, tip deflection and deflected shapes "
                        "(default simulation.png; 'none' to skip)")
    p.add_argument("--animate", metavar="FILE.gif", help="also write an animation")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=run)


def _torque_csv(path, n):
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise UsageError(f"--torque-csv {path!r}: cannot read it ({exc})") from None
    if data.shape[1] != n + 1 or data.shape[0] < 2 or np.any(np.diff(data[:, 0]) <= 0):
        raise UsageError(f"--torque-csv {path!r}: need a header row, then rows of t, tau1.."
                         f"tau{n} with increasing t (found {data.shape[1]} columns)")
    return data[:, 0], data[:, 1:]


def _joint_motion_csv(path, n):
    """(times, angles) samples from the CSV's t and theta_i columns."""
    what = f"--joint-motion-csv {path!r}"
    try:
        with open(path) as fh:
            header = [h.strip() for h in fh.readline().strip().split(",")]
            data = np.loadtxt(fh, delimiter=",", ndmin=2)
    except (OSError, ValueError) as exc:
        raise UsageError(f"{what}: cannot read it ({exc})") from None
    need = ["t"] + [f"theta{i}" for i in range(1, n + 1)]
    missing = [c for c in need if c not in header]
    if missing:
        raise UsageError(f"{what}: needs a header row with columns {', '.join(need)} "
                         f"(missing {', '.join(missing)})")
    if data.shape[0] < 4 or data.shape[1] != len(header):
        raise UsageError(f"{what}: need at least 4 rows of {len(header)} numbers")
    t = data[:, header.index("t")]
    if abs(t[0]) > 1e-12:
        raise UsageError(f"{what}: t must start at 0 (starts at {t[0]:g})")
    return t, data[:, [header.index(c) for c in need[1:]]]


def run(args) -> int:
    """Simulate and write the CSV (and figures).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        Exit status.
    """
    from ..simulation.driver import simulate   # heavy: imported when the command runs
    for opt, path in (("--out", args.out), ("--plot", args.plot), ("--animate", args.animate)):
        if path and path != "none":
            check_output_path(path, opt)
    paper_run = args.arm is None and args.stiffening is None
    if paper_run:   # no arm and no model choice: the paper's run, on the paper's model
        args.stiffening = False
    arm, model = build_model(args)
    angles = np.zeros(model.n_joints) if args.theta0 is None else args.theta0
    x0 = np.zeros(model.nx)
    x0[model.joint_indices] = model.angles_to_q(angles)[model.joint_indices]
    torque, hold, motion = None, "zoh", None
    if args.torque is not None:
        torque = args.torque
    elif args.torque_csv:
        torque, hold = _torque_csv(args.torque_csv, model.n_joints), "linear"
    elif args.joint_motion_csv:
        if args.theta0 is not None:
            raise UsageError("--theta0 does not apply with --joint-motion-csv: the motion "
                             "file gives the initial angles")
        motion, x0 = _joint_motion_csv(args.joint_motion_csv, model.n_joints), None
    res = simulate(model, args.t_final, x0=x0, torque=torque, hold=hold,
                   joint_motion=motion, output_dt=args.output_dt, method=args.method,
                   rtol=args.rtol, compiled=args.compiled, step_size=args.step_size)
    res.to_csv(args.out)
    if args.plot and args.plot != "none":
        _figure(res, args.plot)
    if args.animate:
        res.animate(args.animate)
    report = res.summary()
    report["stiffening"] = model.stiffening
    undamped = all(l.damping == 0 and l.joint_friction == 0 for l in arm.links)
    if not (undamped and torque is None and motion is None):
        report["energy_drift"] = None
    if args.json:
        print_json(report)
    else:
        kind = ("the paper's run on the paper's unstiffened model (--stiffening for the "
                "geometrically consistent one)" if paper_run else f"stiffening {model.stiffening}")
        print(f"{arm.name}, {kind}: {res.message}; {res.steps} steps in {res.wall_time:.2f} s; "
              f"max tip deflection {1e3 * res.max_tip_deflection:.3f} mm; wrote {args.out}"
              + (f" and {args.plot}" if args.plot and args.plot != "none" else ""))
    return 0 if res.success else 1


def _figure(res, path):
    """History and deflected shapes side by side, like the paper's figures."""
    from ..io.figures import new_figure   # heavy (matplotlib): imported when a figure is drawn
    from ..simulation.plots import plot_result, plot_shapes   # heavy, as above
    fig_a = plot_result(res)
    fig_b = plot_shapes(res)
    fig = new_figure(figsize=(14, 6))
    for k, src in enumerate((fig_a, fig_b)):
        src.canvas.draw()
        img = np.asarray(src.canvas.buffer_rgba())
        ax = fig.add_subplot(1, 2, k + 1)
        ax.imshow(img)
        ax.axis("off")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
