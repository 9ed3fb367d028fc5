"""Trajectory CSV files shared by simulation and planning (layout: docs/conventions.md §C4).

One header row then one row per time: ``t``, joint angles ``theta1…``, joint rates
``dtheta1…``, elastic coordinates ``w1_2, wp1_2, …``, their rates ``dw1_2, dwp1_2, …``, torques
``tau1…``, ``tip_x``, ``tip_y``, ``tip_deflection``.  Files are written atomically.
:func:`read_columns` reads input tables (torque samples, joint motions) by column name, so that
any such file — e.g. a plan's CSV — can be given where ``t`` and ``tau1…`` (or ``theta1…``)
are needed.
"""
from __future__ import annotations

import math
import os
import re

import numpy as np

from ..core.errors import ModelInputError
from .files import atomic_path


def _column_order(joint_indices, nq):
    """Permutation of the state into CSV order: joints, joint rates, elastic, elastic rates."""
    j = list(joint_indices)
    e = [i for i in range(nq) if i not in j]
    return j + [nq + i for i in j] + e + [nq + i for i in e]


def write_trajectory_csv(path, t, x, tau, model=None, *, state_names=None, input_names=None,
                         joint_indices=None, tip_position=None, tip_deflection=None):
    """Write a trajectory as CSV in the column layout of docs/conventions.md §C4, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Output file.
    t : array_like (N,)
        Times (s).
    x : array_like (N, nx)
        States in the model's order [q; q̇].
    tau : array_like (N, n_joints)
        Joint torques (N m).
    model : FlexibleArmModel, optional
        Supplies the names, the joint indices and (through ``model.tip``) the tip columns
        when they are not given.
    state_names, input_names, joint_indices, tip_position, tip_deflection : optional
        Override what ``model`` would supply; required when ``model`` is None.
    """
    t = np.asarray(t, float).ravel()
    x = np.asarray(x, float).reshape(t.size, -1)
    tau = np.asarray(tau, float).reshape(t.size, -1)
    if model is not None:
        state_names = state_names or model.state_names
        input_names = input_names or model.input_names
        joint_indices = model.joint_indices if joint_indices is None else joint_indices
        if tip_position is None or tip_deflection is None:
            tip_position, tip_deflection = model.tip_samples(x)
    if any(v is None for v in (state_names, input_names, joint_indices, tip_position,
                                tip_deflection)):
        raise ModelInputError("write_trajectory_csv needs a model or every name and tip array")
    nq = x.shape[1] // 2
    perm = _column_order(joint_indices, nq)
    cols = ["t"] + [state_names[i] for i in perm] + list(input_names) + [
        "tip_x", "tip_y", "tip_deflection"]
    data = np.column_stack([t, x[:, perm], tau, np.asarray(tip_position).reshape(-1, 2),
                            np.asarray(tip_deflection).ravel()])
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        np.savetxt(fh, data, fmt="%.17g", delimiter=",", header=",".join(cols), comments="")


def read_trajectory_csv(path):
    """Read a CSV written by :func:`write_trajectory_csv`.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.

    Returns
    -------
    dict
        ``t``, ``x`` (model state order), ``tau``, ``tip_position``, ``tip_deflection``,
        ``state_names``, ``input_names``, ``joint_indices``.

    Raises
    ------
    ModelInputError
        If the file is missing or its columns do not follow the layout.
    """
    src = os.fspath(path)
    try:
        with open(src) as fh:
            header = fh.readline().strip().split(",")
            data = np.loadtxt(fh, delimiter=",", ndmin=2)
    except OSError as exc:
        raise ModelInputError(f"{src}: cannot read: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ModelInputError(f"{src}: not a numeric CSV: {exc}") from None
    if header[:1] != ["t"] or header[-3:] != ["tip_x", "tip_y", "tip_deflection"]:
        raise ModelInputError(f"{src}: columns must start with 't' and end with tip_x, tip_y, "
                              "tip_deflection")
    if data.size == 0:
        data = np.zeros((0, len(header)))
    if data.shape[1] != len(header):
        raise ModelInputError(f"{src}: {data.shape[1]} values per row for {len(header)} columns")
    taus = [i for i, n in enumerate(header) if re.fullmatch(r"tau\d+", n)]
    if not taus:
        raise ModelInputError(f"{src}: no torque columns tau1, tau2, ...")
    states = header[1:taus[0]]
    joints = [n for n in states if re.fullmatch(r"theta\d+", n)]
    rest = [n for n in states if n not in joints and n not in ["d" + j for j in joints]]
    ne = len(rest) // 2
    coords, rates = rest[:ne], rest[ne:]
    if not joints or rates != ["d" + c for c in coords] or len(states) != 2 * (len(joints) + ne):
        raise ModelInputError(f"{src}: state columns must be theta*, dtheta*, the elastic "
                              "coordinates, then their rates with a 'd' prefix")
    order = []
    for j in joints:  # model order: link by link, the joint angle then its elastic coordinates
        link = j[5:]
        order += [j] + [c for c in coords if re.fullmatch(rf"[A-Za-z]+{link}_\w+", c)]
    if sorted(order) != sorted(joints + coords):
        raise ModelInputError(f"{src}: cannot tell which link every elastic column belongs to")
    names = order + ["d" + n for n in order]
    col = {n: i for i, n in enumerate(header)}
    return {"t": data[:, 0], "x": data[:, [col[n] for n in names]],
            "tau": data[:, taus], "tip_position": data[:, -3:-1], "tip_deflection": data[:, -1],
            "state_names": names, "input_names": [header[i] for i in taus],
            "joint_indices": np.array([order.index(j) for j in joints])}


def read_columns(path, names, what=None, min_rows=2):
    """Named numeric columns of a CSV file with a header row; other columns are ignored.

    Every data row must have as many fields as the header, every needed field must be a finite
    number, and the times ``t`` (when asked for) must increase strictly.  Blank lines are
    skipped.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.
    names : list of str
        The columns needed, e.g. ``["t", "tau1"]``.
    what : str, optional
        How the file is named in messages (default: its path).
    min_rows : int, optional
        Fewest data rows.

    Returns
    -------
    dict
        name -> ndarray (one value per row).

    Raises
    ------
    ModelInputError
        With one line naming the file, what is wrong (a missing header or column, the line of
        a bad row) and what is allowed.
    """
    src = what or os.fspath(path)
    need = ", ".join(names)
    try:
        with open(path, newline="") as fh:
            lines = fh.read().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelInputError(f"{src}: cannot read it ({getattr(exc, 'strerror', None) or exc})"
                              ) from None
    header = [h.strip() for h in lines[0].split(",")] if lines else []
    if not any(header):
        raise ModelInputError(f"{src}: the file is empty: give a header row naming the columns "
                              f"{need}, then one row per time")
    if all(_is_number(h) for h in header):
        raise ModelInputError(f"{src}: no header row (the first line is numbers): the first "
                              f"line must name the columns, with {need} among them (other "
                              "columns are ignored)")
    missing = [n for n in names if n not in header]
    if missing:
        raise ModelInputError(f"{src}: no column {', '.join(missing)} (the header has "
                              f"{', '.join(h for h in header[:12] if h)}"
                              f"{', ...' if len(header) > 12 else ''}): the header must name "
                              f"{need}; other columns are ignored")
    twice = [n for n in names if header.count(n) > 1]
    if twice:
        raise ModelInputError(f"{src}: column {twice[0]} appears {header.count(twice[0])} "
                              "times in the header; each column once")
    cols = [header.index(n) for n in names]
    rows, where = [], []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split(",")
        if len(fields) != len(header):
            raise ModelInputError(f"{src}: line {lineno} has {len(fields)} fields; the header "
                                  f"has {len(header)} columns")
        row = []
        for n, c in zip(names, cols):
            try:
                v = float(fields[c])
            except ValueError:
                v = float("nan") if not fields[c].strip() else None
            if v is None or not math.isfinite(v):
                raise ModelInputError(f"{src}: line {lineno}, column {n} = "
                                      f"{fields[c].strip()!r}: must be a finite number")
            row.append(v)
        rows.append(row)
        where.append(lineno)
    if len(rows) < min_rows:
        raise ModelInputError(f"{src}: {len(rows)} data row(s); at least {min_rows} are needed")
    data = np.array(rows).reshape(-1, len(names))
    out = {n: data[:, i] for i, n in enumerate(names)}
    if "t" in out:
        back = np.flatnonzero(np.diff(out["t"]) <= 0)
        if back.size:
            i = int(back[0])
            raise ModelInputError(f"{src}: line {where[i + 1]}: t = {out['t'][i + 1]:g} after "
                                  f"{out['t'][i]:g}; t must increase strictly from row to row")
    return out


def _is_number(text):
    try:
        float(text)
    except ValueError:
        return False
    return True
