"""One BLAS thread for a real-time call.

NumPy's OpenBLAS splits the condensing products of MPC (a few hundred rows) over every core;
on a 2-core machine the threads' hand-offs made single controller calls take 4–9 ms
(docs/validation.md §V32), where one thread takes under 2 ms.  :func:`single_blas_thread`
limits BLAS to one thread for the duration of a block and restores the caller's setting after
it (threadpoolctl, which finds the BLAS that NumPy loaded, whatever its build: OpenBLAS, MKL,
BLIS).  ``simulate`` runs a digital controller's loop inside it; a loop of one's own should
too (``with fa.single_blas_thread(): ...``).  Entering it once per call instead made the
median call 40 % slower (OpenBLAS's threads are stopped and restarted each time).
"""
from __future__ import annotations

import contextlib

try:
    from threadpoolctl import ThreadpoolController
except ImportError:                 # a declared dependency; a source checkout may lack it
    ThreadpoolController = None

__all__ = ["single_blas_thread"]

_CONTROLLER = []          # the threadpoolctl controller, made on first use (it scans the libs)


def single_blas_thread():
    """A context manager running its body with one BLAS thread (about 7 µs to enter and leave;
    the first call also finds the loaded BLAS libraries, milliseconds).

    Returns
    -------
    contextlib.AbstractContextManager
        ``threadpoolctl``'s limiter, or a null context when threadpoolctl is not installed.
    """
    if not _CONTROLLER:
        _CONTROLLER.append(None if ThreadpoolController is None else ThreadpoolController())
    ctl = _CONTROLLER[0]
    if ctl is None:
        return contextlib.nullcontext()
    return ctl.limit(limits=1, user_api="blas")
