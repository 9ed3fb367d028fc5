"""What CasADi's solvers print, kept out of the user's terminal.

CasADi (Python build) prints the diagnostics of its integrators and linear solvers — e.g.
``psetup failed: CsparseInterface::prepare: factorization failed …`` or ``rhs failed:
KeyboardInterrupt`` — through Python's ``sys.stdout``/``sys.stderr``.  :func:`captured` swaps
both for a buffer around an integrator call, so that the caller can fold what matters into
its one-line failure message; :func:`user_output` gives a Python callable called from inside
that call (a user's ``torque(t, x)``) the real streams back, so that its own prints still
show.
"""
from __future__ import annotations

import contextlib
import io
import sys

_real = []   # the streams that were current when each enclosing capture began


@contextlib.contextmanager
def captured():
    """Send ``sys.stdout`` and ``sys.stderr`` to one buffer while the block runs.

    Yields
    ------
    io.StringIO
        The buffer; read it after the block.
    """
    buf = io.StringIO()
    _real.append((sys.stdout, sys.stderr))
    sys.stdout = sys.stderr = buf
    try:
        yield buf
    finally:
        sys.stdout, sys.stderr = _real.pop()


@contextlib.contextmanager
def user_output():
    """Inside :func:`captured`: the real streams back while the block runs (no-op outside).

    Yields
    ------
    None
    """
    if not _real:
        yield
        return
    inner = (sys.stdout, sys.stderr)
    sys.stdout, sys.stderr = _real[-1]
    try:
        yield
    finally:
        sys.stdout, sys.stderr = inner


def first_line(text, skip=("KeyboardInterrupt",)):
    """The first informative line of captured solver output.

    Parameters
    ----------
    text : str
        What was captured.
    skip : tuple of str, optional
        Lines containing any of these are ignored.

    Returns
    -------
    str
        The line, stripped of a leading ``caller: Class::method:`` and cut to 120 characters
        ('' if none).
    """
    for line in text.splitlines():
        line = " ".join(line.split())
        if line and not any(s in line for s in skip):
            if "::" in line:   # "psetup failed: CsparseInterface::prepare: factorization ..."
                line = line.rsplit(": ", 1)[-1]
            return line[:120]
    return ""
