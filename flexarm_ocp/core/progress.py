"""The one progress protocol of the API: ``progress(event)`` with a :class:`Progress` event.

Every long-running entry point (``plan``, ``simulate``, ``identify``, ``sweep``,
``sensitivity``, ``shaped_move``) reports through the same callable, called with one
:class:`Progress` argument (docs/architecture.md §A5).  An exception the callable raises stops
the run and propagates.  The callbacks of earlier releases (``progress(iteration, objective,
violation)``, ``progress(t, t_final)``, ``progress(done, total, …)``, ``stages(message)``) are
adapted with a :class:`DeprecationWarning` by :func:`reporter`.
"""
from __future__ import annotations

import inspect
import warnings
from dataclasses import dataclass, field

from .legacy import user_stacklevel
from .validation import callable_or_none

__all__ = ["Progress", "reporter", "print_progress", "takes_one_event"]


@dataclass(frozen=True)
class Progress:
    """One progress report.

    Attributes
    ----------
    task : str
        Who reports: ``"plan"``, ``"simulate"``, ``"identify"``, ``"sweep"``,
        ``"sensitivity"``, ``"shaped_move"``.
    kind : str
        ``"stage"`` (a long step starts; ``message`` says which), ``"iteration"`` (a solver
        iteration: ``iteration``, ``objective``, ``violation``) or ``"advance"`` (``done`` of
        ``total`` units: simulated seconds, cases, replays).
    message : str, optional
        One line for a display.
    iteration : int, optional
        Solver iteration number.
    objective, violation : float, optional
        The solver's objective and constraint violation at that iteration.
    done, total : float, optional
        Work done and the whole of it, in the task's unit.
    details : dict
        Task-specific counts (a sweep's ``failed``, ``errors``, ``elapsed_s``, ``left_s``).
    """

    task: str
    kind: str
    message: str | None = None
    iteration: int | None = None
    objective: float | None = None
    violation: float | None = None
    done: float | None = None
    total: float | None = None
    details: dict = field(default_factory=dict)

    @property
    def fraction(self):
        """float or None: ``done / total`` for an ``"advance"`` report."""
        if self.done is None or not self.total:
            return None
        return self.done / self.total


def print_progress(event):
    """A ready-made ``progress`` callable: one line per stage and advance on stdout.

    Parameters
    ----------
    event : Progress
        The report.
    """
    if event.kind == "stage" and event.message:
        print(f"[{event.task}] {event.message}", flush=True)
    elif event.kind == "advance" and event.fraction is not None:
        print(f"[{event.task}] {100 * event.fraction:5.1f} %", flush=True)


def takes_one_event(fn):
    """Whether ``fn`` is a ``progress(event)`` callable (one required positional parameter),
    not an earlier release's callback of several.

    Parameters
    ----------
    fn : callable

    Returns
    -------
    bool
    """
    return _positional_arity(fn) == 1


def _positional_arity(fn):
    """Number of positional parameters ``fn`` takes (None when it cannot be told)."""
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return None
    if any(p.kind is p.VAR_POSITIONAL for p in params):
        return None
    return sum(1 for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
               and p.default is p.empty)


def reporter(task, progress=None, legacy=None, legacy_name="progress", *, stages=None):
    """The report function of one run: ``say(kind, **fields)`` → ``progress(Progress(...))``.

    Parameters
    ----------
    task : str
        The reporting entry point (``Progress.task``).
    progress : callable or None
        The user's ``progress(event)``.  A callable of another arity is taken as the old
        callback of this entry point and adapted by ``legacy`` (with a DeprecationWarning).
    legacy : callable, optional
        ``legacy(callback, event)``: how the old callback of this entry point is called.
    legacy_name : str, optional
        How the old callback was called, for the warning.
    stages : callable, optional
        An old ``stages(message)`` callback (deprecated), called for ``"stage"`` reports.

    Returns
    -------
    callable
        ``say(kind, **fields)``; ``say.active`` is False when nobody listens, and
        ``say.forward`` (None then) passes an event on unchanged, for a nested call.
    """
    callable_or_none(progress, "progress", "progress(event)")
    callable_or_none(stages, "stages", "stages(message)")
    targets = []
    if progress is not None:
        arity = _positional_arity(progress)
        if arity not in (None, 1) and legacy is not None:
            warnings.warn(f"a {legacy_name} callback is deprecated: pass progress(event), "
                          "called with one flexarm_ocp.Progress", DeprecationWarning,
                          stacklevel=user_stacklevel())
            targets.append(lambda ev, fn=progress: legacy(fn, ev))
        else:
            targets.append(progress)
    if stages is not None:
        warnings.warn("stages= is deprecated: pass progress(event) and read the 'stage' "
                      "events' message", DeprecationWarning,
                      stacklevel=user_stacklevel())
        targets.append(lambda ev: stages(ev.message) if ev.kind == "stage" else None)

    def forward(event):
        for fn in targets:
            fn(event)

    def say(kind, **fields):
        if targets:
            forward(Progress(task, kind, **fields))

    say.active = bool(targets)
    say.forward = forward if targets else None
    return say
