"""``flexarm presets``: list the built-in arms."""
from .common import print_json


def add_parser(sub):
    """Register the ``presets`` subcommand.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The ``flexarm`` command's subparsers.
    """
    p = sub.add_parser("presets", help="list the built-in arms")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=run)


def run(args) -> int:
    """List preset names with a one-line description (or their full data with --json).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        Exit status.
    """
    # heavy (the model layer loads CasADi): imported when the command runs
    from ..model.presets import PRESET_DESCRIPTIONS, get_preset, preset_names
    if args.json:
        print_json({name: {"description": PRESET_DESCRIPTIONS[name],
                           "arm": get_preset(name).to_dict()} for name in preset_names()})
    else:
        width = max(len(n) for n in preset_names())
        for name in preset_names():
            print(f"{name:<{width}}  {PRESET_DESCRIPTIONS[name]}")
    return 0
