"""``flexarm export``: C99 code of a controller, a plan or the model (flexarm_ocp.export_c)."""
from __future__ import annotations

import math

from ..core.errors import FlexarmError
from ..core.options import Limits
from .common import (
    UsageError,
    add_model_options,
    build_model,
    number_list,
    parse_angle,
    per_joint,
    positive_float,
    positive_int,
    print_json,
)

#: the kinds of export, with what they are
KINDS = {"lqr": "sampled LQR state feedback (no torque-rate weight)",
         "incremental": "torque-rate-weighted sampled LQR (incremental law)",
         "lqg": "sampled LQG: Kalman filter on encoders and root strain + LQR",
         "tracker": "plan tracker: plan feedforward + LQR feedback (needs --plan)",
         "mpc": "linear MPC regulator: condensed QP solved by a generated dual active-set solver",
         "plan": "a plan's torque/angle table with its interpolation (needs --plan)",
         "model": "the model's fixed-step integrator step alone"}

#: C-versus-Python difference above which a checked export fails (exit status 1)
CHECK_LIMIT = 1e-9


def add_parser(sub, arm_argument):
    """Register the ``export`` subcommand.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The ``flexarm`` command's subparsers.
    arm_argument : callable
        Adds the optional positional ARM argument to a parser.
    """
    p = sub.add_parser("export", help="generate C99 code of a digital controller, a plan or "
                       "the model, with a closed-loop test program, Makefile and CMakeLists")
    p.add_argument("kind", metavar="KIND", help="one of: " + ", ".join(KINDS))
    arm_argument(p)
    add_model_options(p)
    p.add_argument("--out", required=True, metavar="DIR", help="the export folder (must not "
                   "exist or be empty, unless --force)")
    p.add_argument("--force", action="store_true", help="replace a non-empty --out folder")
    p.add_argument("--name", metavar="NAME", help="prefix of the C names and files "
                   "(default: the kind)")
    p.add_argument("--period", type=positive_float("--period"), default=1e-3, metavar="S",
                   help="control period in s (default 0.001)")
    p.add_argument("--plan", metavar="FILE.csv", help="plan CSV written by 'flexarm plan "
                   "--out' (for tracker and plan), on the same arm and model options")
    p.add_argument("--method", default="radau", metavar="radau|rk4",
                   help="the model step's integrator (default radau)")
    p.add_argument("--duration", type=positive_float("--duration"), default=2.0, metavar="S",
                   help="length of the test program's run in s (default 2)")
    p.add_argument("--offset", type=parse_angle, default=math.radians(5), metavar="ANGLE",
                   help="initial joint offset of the test run (default 5deg)")
    p.add_argument("--horizon", type=positive_int("--horizon"), default=None, metavar="N",
                   help="mpc: prediction horizon in samples (default 50)")
    p.add_argument("--torque-limit", type=number_list("--torque-limit", "N m", minimum=0.0,
                                                      allow_inf=True), metavar="NM",
                   help="mpc: hard torque bound per joint (default the arm's limits)")
    p.add_argument("--deflection-limit", type=number_list("--deflection-limit", "m",
                                                          minimum=0.0), metavar="M",
                   help="mpc: soft bound on each link's tip deflection in m (default none)")
    p.add_argument("--check", action="store_true", help="compile (-std=c99 -Wall -Wextra "
                   "-Werror), run the test program and compare it with Python")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=run)


#: the options that apply to some kinds only
ONLY_FOR = {"--horizon": ("horizon", ("mpc",)), "--torque-limit": ("torque_limit", ("mpc",)),
            "--deflection-limit": ("deflection_limit", ("mpc",)),
            "--plan": ("plan", ("tracker", "plan"))}


def _check_options(args):
    """Refuse an option the KIND does not use (it would be ignored)."""
    for option, (attr, kinds) in ONLY_FOR.items():
        if getattr(args, attr) is not None and args.kind not in kinds:
            raise UsageError(f"{option} is not allowed with KIND {args.kind}: it applies to "
                             + " and ".join(kinds) + " only")


def _check_out(path, force):
    """The export folder: checked before any work (see deploy.export.check_export_folder)."""
    from ..deploy.export import check_export_folder  # heavy (CasADi): when the command runs
    check_export_folder(path, force, what=f"--out {path}")


def _plan_table(args, model):
    from ..deploy.plans import PlanTable  # heavy (CasADi): see run()
    from ..io.trajectory_csv import read_trajectory_csv  # heavy, as above
    if not args.plan:
        raise UsageError(f"KIND {args.kind} needs --plan FILE.csv (written by 'flexarm plan "
                         "--out FILE.csv' for the same arm)")
    from ..deploy.plan_match import plan_mismatch  # heavy, as above
    d = read_trajectory_csv(args.plan)
    if list(d["state_names"]) != list(model.state_names):
        raise UsageError(f"--plan {args.plan}: its states ({len(d['state_names'])}: "
                         f"{', '.join(d['state_names'][:4])}, ...) are not those of arm "
                         f"'{model.arm.name}' with these model options ({model.nx}); give the "
                         "arm, --elements and --modes the plan was made with")
    why = plan_mismatch(model, d["x"], d["tau"], d["tip_position"])
    if why:
        raise UsageError(f"--plan {args.plan} is not allowed with arm '{model.arm.name}': "
                         f"{why}; give the arm and model options the plan was made with")
    return PlanTable(model, d["t"], d["x"], d["tau"])


def _mpc(args, model, T):
    from ..control.mpc import mpc  # heavy, as in run()
    n = model.n_joints
    horizon = 50 if args.horizon is None else args.horizon
    if horizon > 500:
        raise UsageError(f"--horizon {horizon} is not allowed: must be from 1 to 500")
    return mpc(model, horizon=horizon, control_period=T,
               limits=Limits(torque=per_joint(args.torque_limit, n, "--torque-limit"),
                             deflection=per_joint(args.deflection_limit, n,
                                                  "--deflection-limit")))


def run(args) -> int:
    """Build the object of KIND, export it and report.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        Exit status: 0, or 1 when a checked export's C loop differs from Python's.
    """
    if args.kind not in KINDS:
        raise UsageError(f"KIND {args.kind!r} is not allowed: use one of " + ", ".join(KINDS))
    if args.method not in ("radau", "rk4"):
        raise UsageError(f"--method {args.method!r} is not allowed: use radau or rk4")
    if args.period > 1.0:
        raise UsageError(f"--period {args.period:g} is not allowed: must be in (0, 1] s")
    _check_options(args)
    _check_out(args.out, args.force)
    from ..deploy.export import test_steps  # heavy (CasADi): imported when the command runs
    try:   # refused before the model is built
        test_steps(args.duration, args.period, args.check)
    except FlexarmError as exc:
        raise UsageError(f"--{exc}") from None
    # heavy (CasADi, python-control): imported when the command runs
    from ..control.design import lqg, lqr  # heavy: imported when the command runs
    from ..control.tracking import plan_tracker  # heavy, as above
    from ..deploy.export import export_c  # heavy, as above
    _, model = build_model(args)
    T = args.period
    if args.kind == "lqr":
        obj = lqr(model, control_period=T, torque_rate_tolerance=None)
    elif args.kind == "incremental":
        obj = lqr(model, control_period=T)
    elif args.kind == "lqg":
        obj = lqg(model, control_period=T)
    elif args.kind == "model":
        obj = model
    elif args.kind == "mpc":
        obj = _mpc(args, model, T)
    else:
        table = _plan_table(args, model)
        obj = table if args.kind == "plan" else plan_tracker(table, model, control_period=T)
    res = export_c(obj, args.out, name=args.name, check=args.check, model=model,
                   control_period=T, method=args.method, duration=args.duration,
                   offset=args.offset, overwrite=args.force)
    out = res.summary()
    ok = res.check is None or res.check.max_difference <= CHECK_LIMIT
    out.update(status="ok" if ok else "failed",
               message=f"exported {KINDS[args.kind]} to {res.directory}")
    if args.json:
        print_json(out)
    else:
        print(f"{out['message']} ({len(res.files)} files; model step: {res.substeps} "
              f"{res.method} step(s) of {T / res.substeps:g} s)")
        print(f"build: make -C {res.directory}   or   cmake -S {res.directory} -B build && "
              "cmake --build build")
        if res.check is not None:
            c = res.check
            sim = ("failed: " + c.simulate_message if c.simulate_difference is None
                   else f"{c.simulate_difference:.3g}")
            print(f"check: compiled in {c.compile_seconds:.2f} s; max |C - Python| = "
                  f"{c.max_difference:.3g} over {res.steps} periods; max |C - simulate| = "
                  f"{sim}")
    return 0 if ok else 1
