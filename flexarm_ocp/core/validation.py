"""Input checks shared by the API and the command line, so that every message reads the same.

Every check raises one exception (by default :class:`~flexarm_ocp.core.errors.ModelInputError`;
each caller may pass its own :class:`~flexarm_ocp.core.errors.FlexarmError` subclass) whose
message is one line in the form

    ``<what> = <value> is not allowed: <what is allowed>``

or, for a wrong count, ``<what> has <k> values; <what is needed>``.  The command line prints
that line to stderr and exits with status 2 (docs/architecture.md §A6).
"""
from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

from .errors import ModelInputError

__all__ = ["one_line", "show", "not_allowed", "positive", "nonnegative", "integer", "vector",
           "one_of", "callable_or_none"]


def one_line(message):
    """A message with its whitespace (newlines, indentation) folded into single spaces.

    Parameters
    ----------
    message : str

    Returns
    -------
    str
    """
    return " ".join(str(message).split())


def show(value, limit=80):
    """A short, readable rendering of a user's value for an error message.

    Parameters
    ----------
    value : object
        What the user gave.
    limit : int, optional
        Longest rendering; longer ones are cut with an ellipsis.

    Returns
    -------
    str
    """
    if isinstance(value, np.ndarray):
        value = value.tolist()
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def not_allowed(what, value, allowed, error=ModelInputError):
    """The exception ``<what> = <value> is not allowed: <allowed>``.

    Parameters
    ----------
    what : str
        The argument's name (or path, e.g. ``links[0].EI``).
    value : object
        What was given.
    allowed : str
        What is allowed instead.
    error : type, optional
        The exception class.

    Returns
    -------
    Exception
        To be raised by the caller (``raise not_allowed(...)``).
    """
    return error(one_line(f"{what} = {show(value)} is not allowed: {allowed}"))


def _real(value):
    return isinstance(value, Real) and not isinstance(value, bool)


def _bounded(value, what, error, strict):
    """A finite number above zero (``strict``) or not below it, as float."""
    if (not _real(value) or not math.isfinite(value) or value < 0
            or (strict and value == 0)):
        raise not_allowed(what, value, f"must be a finite number {'>' if strict else '>='} 0",
                          error)
    return float(value)


def positive(value, what, error=ModelInputError):
    """A finite number > 0, as float.

    Parameters
    ----------
    value : object
        The number to check.
    what : str
        Its name for the message.
    error : type, optional
        The exception class.

    Returns
    -------
    float

    Raises
    ------
    error
        If ``value`` is not a finite real number > 0.
    """
    return _bounded(value, what, error, strict=True)


def nonnegative(value, what, error=ModelInputError):
    """A finite number >= 0, as float (same parameters as :func:`positive`).

    Parameters
    ----------
    value, what, error
        As for :func:`positive`.

    Returns
    -------
    float
    """
    return _bounded(value, what, error, strict=False)


def integer(value, what, lo, hi=None, error=ModelInputError):
    """An integer in [lo, hi] (no upper bound when ``hi`` is None).

    Parameters
    ----------
    value : object
        The integer to check (bool is refused).
    what : str
        Its name for the message.
    lo : int
        Smallest allowed value.
    hi : int, optional
        Largest allowed value.
    error : type, optional
        The exception class.

    Returns
    -------
    int

    Raises
    ------
    error
        If ``value`` is not an integer in range.
    """
    if (isinstance(value, bool) or not isinstance(value, Integral) or value < lo
            or (hi is not None and value > hi)):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise not_allowed(what, value, f"must be an integer {rng}", error)
    return int(value)


def vector(value, n, what, *, broadcast=True, allow_inf=False, needs="the model needs {n}",
           error=ModelInputError):
    """A float vector of exactly ``n`` finite values.

    Parameters
    ----------
    value : scalar or array_like
        The values to check.
    n : int
        Required length.
    what : str
        Its name for the message.
    broadcast : bool, optional
        Repeat a single value ``n`` times.
    allow_inf : bool, optional
        Accept ±inf (e.g. "no limit"); NaN is always refused.
    needs : str, optional
        The count message's second half, formatted with ``n`` (e.g. ``"the arm has {n}
        joints (give one, or one per joint)"``).
    error : type, optional
        The exception class.

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    error
        If ``value`` is not numeric, has the wrong count, or holds NaN (or inf).
    """
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
    except (TypeError, ValueError):
        raise not_allowed(what, value, "must be numbers", error) from None
    if broadcast and arr.size == 1 and n > 1:
        arr = np.repeat(arr, n)
    if arr.size != n:
        raise error(f"{what} has {arr.size} values; " + needs.format(n=n))
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if np.any(bad):
        kind = "must not be NaN" if allow_inf else "values must be finite"
        raise not_allowed(what, arr, kind, error)
    return arr


def one_of(value, what, allowed, error=ModelInputError):
    """One of a fixed set of values (e.g. a method name).

    Parameters
    ----------
    value : object
        The choice.
    what : str
        Its name for the message.
    allowed : iterable
        The allowed values, in the order the message lists them.
    error : type, optional
        The exception class.

    Returns
    -------
    object
        ``value``.

    Raises
    ------
    error
        If ``value`` is not among ``allowed``.
    """
    allowed = list(allowed)
    try:
        ok = value in allowed
    except TypeError:  # unhashable or incomparable
        ok = False
    if not ok:
        raise not_allowed(what, value, "use one of " + ", ".join(map(str, allowed)), error)
    return value


def callable_or_none(value, what, signature, error=ModelInputError):
    """None, or something that can be called as ``signature``.

    Parameters
    ----------
    value : object
        The callable.
    what : str
        Its name for the message.
    signature : str
        How it is called, e.g. ``"controller(t, x)"``.
    error : type, optional
        The exception class.

    Returns
    -------
    callable or None

    Raises
    ------
    error
        If ``value`` is neither None nor callable.
    """
    if value is not None and not callable(value):
        raise not_allowed(what, value, f"must be callable as {signature}", error)
    return value
