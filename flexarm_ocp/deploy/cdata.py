"""C text of numeric data: arrays written so that the C compiler reads back the same doubles."""
from __future__ import annotations

import numpy as np


def c_number(v):
    """A double as C source: the shortest decimal that reads back exactly, INFINITY for ∞.

    Parameters
    ----------
    v : float
        The value (finite or ±inf).

    Returns
    -------
    str
    """
    v = float(v)
    if np.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    return repr(v)


def c_array(name, values, per_line=4):
    """``static const double name[n] = {...};`` of the values in row-major (C) order.

    Parameters
    ----------
    name : str
        C identifier.
    values : array_like
        Numbers (any shape; flattened row by row).
    per_line : int, optional
        Values per source line.

    Returns
    -------
    str
    """
    flat = np.asarray(values, dtype=float).ravel()
    if flat.size == 0:
        flat = np.zeros(1)
    items = [c_number(v) for v in flat]
    lines = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
    body = ",\n  ".join(lines)
    return f"static const double {name}[{flat.size}] = {{\n  {body}\n}};\n"


def c_int_array(name, values, per_line=16):
    """``static const int name[n] = {...};`` of integer values (a one-entry 0 when empty).

    Parameters
    ----------
    name : str
        C identifier.
    values : array_like of int
        The integers (flattened).
    per_line : int, optional
        Values per source line.

    Returns
    -------
    str
    """
    flat = [int(v) for v in np.asarray(values).ravel()] or [0]
    lines = [", ".join(str(v) for v in flat[i:i + per_line])
             for i in range(0, len(flat), per_line)]
    body = ",\n  ".join(lines)
    return f"static const int {name}[{len(flat)}] = {{\n  {body}\n}};\n"
