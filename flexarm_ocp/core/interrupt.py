"""Ctrl-C that stops a long computation even when CasADi swallows it.

A SIGINT that arrives while CasADi runs compiled code (an integrator, IPOPT) is turned by
CasADi into a failed call ("rhs failed: KeyboardInterrupt", an IPOPT status) and the Python
caller would carry on.  Inside :func:`interruptible` the SIGINT handler also records the
request, and :func:`check`, called between CasADi calls, raises :class:`KeyboardInterrupt`
again.  Outside it (or off the main thread) nothing changes.
"""
from __future__ import annotations

import contextlib
import signal
import threading

_state = {"depth": 0, "requested": False, "cleanup": 0}


def _handler(signum, frame):
    _state["requested"] = True
    raise KeyboardInterrupt


@contextlib.contextmanager
def interruptible():
    """Record Ctrl-C for :func:`check` while the block runs (re-entrant).

    Yields
    ------
    None
    """
    main = threading.current_thread() is threading.main_thread()
    if not main or _state["depth"] > 0:
        _state["depth"] += 1
        try:
            yield
            check()   # the inner computation's result must not be used after a Ctrl-C
        finally:
            _state["depth"] -= 1
        return
    previous = signal.getsignal(signal.SIGINT)
    ours = previous is signal.default_int_handler
    if ours:
        signal.signal(signal.SIGINT, _handler)
    _state["depth"], _state["requested"] = 1, False
    try:
        yield
        check()
    finally:
        _state["depth"] = 0
        if ours:
            signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def cleanup():
    """Mark a block that cleans up after a Ctrl-C (closing worker processes, with its own
    timeouts): the command line's watchdog does not deliver the interrupt again while it runs.

    Yields
    ------
    None
    """
    _state["cleanup"] += 1
    try:
        yield
    finally:
        _state["cleanup"] -= 1


def cleaning_up() -> bool:
    """Whether a :func:`cleanup` block is running.

    Returns
    -------
    bool
    """
    return _state["cleanup"] > 0


def requested() -> bool:
    """Whether Ctrl-C was pressed inside the current :func:`interruptible` block.

    Returns
    -------
    bool
    """
    return _state["requested"]


def check() -> None:
    """Raise :class:`KeyboardInterrupt` if Ctrl-C was pressed inside the current block.

    Outside any block it does nothing: the record of an earlier block (kept for
    :func:`requested`, which the command line reads after its block ended) must not stop a
    later computation — a sweep after an interrupted simulation, say.

    Raises
    ------
    KeyboardInterrupt
        When a SIGINT was recorded and swallowed by compiled code.
    """
    if _state["requested"] and _state["depth"] > 0:
        raise KeyboardInterrupt
