"""The ``flexarm`` command line: parses, calls the API, reports.

Error convention for every subcommand: bad input prints one line on stderr
(``flexarm: error: …`` naming what is wrong and what is allowed) and exits with status 2,
without a traceback.  Set ``FLEXARM_DEBUG=1`` to see the traceback of an unexpected error.
"""
from __future__ import annotations

import argparse
import os
import sys
import warnings

from ..core.errors import FlexarmError, FlexarmWarning, StiffeningNote
from ..core.validation import one_line
from . import modes_cmd
from . import presets_cmd
from . import lqr_cmd
from . import plan_cmd
from . import simulate_cmd


class _Parser(argparse.ArgumentParser):
    """argparse with the one-line error convention."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(2, f"flexarm: error: {message} (see 'flexarm {self._cmd()} --help')\n")

    def _cmd(self):
        parts = self.prog.split()
        return " ".join(parts[1:]) if len(parts) > 1 else ""


def _arm_argument(p):
    p.add_argument("arm", nargs="?", default=None, metavar="ARM",
                   help="preset name (see 'flexarm presets') or TOML file (default: paper)")


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of ``flexarm``.

    Returns
    -------
    argparse.ArgumentParser
    """
    parser = _Parser(prog="flexarm",
                     description="Flexible-link robot arms: modes, simulation, planning.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    presets_cmd.add_parser(sub)
    modes_cmd.add_parser(sub, _arm_argument)
    simulate_cmd.add_parser(sub, _arm_argument)
    plan_cmd.add_parser(sub, _arm_argument)
    lqr_cmd.add_parser(sub, _arm_argument)
    return parser


def main(argv=None) -> int:
    """Run ``flexarm`` with the given arguments.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; ``sys.argv[1:]`` by default.

    Returns
    -------
    int
        Exit status: 0 success, 1 failed computation (e.g. a solver that did not converge),
        2 bad input.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default", FlexarmWarning)  # each warning once
            shown = warnings.showwarning

            def show(message, category, *rest, **kw):
                if issubclass(category, StiffeningNote):
                    return None   # a model choice: the command's report names the stiffening
                if not issubclass(category, FlexarmWarning):
                    return shown(message, category, *rest, **kw)
                print(f"flexarm {args.command}: warning: {one_line(message)}", file=sys.stderr)
            warnings.showwarning = show
            return int(args.run(args) or 0)
    except FlexarmError as exc:
        print(f"flexarm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"flexarm {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # an internal failure: still one line unless debugging
        if os.environ.get("FLEXARM_DEBUG"):
            raise
        msg = " ".join(str(exc).split())[:300]
        print(f"flexarm {args.command}: internal error: {type(exc).__name__}: {msg} "
              "(set FLEXARM_DEBUG=1 for the traceback)", file=sys.stderr)
        return 1
