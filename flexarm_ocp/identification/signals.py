"""The model's prediction of each measured signal (docs/formulation.md §F13.2).

Signal names (CSV columns), links and joints counted from 1:

* ``theta{i}``: joint angle + ``encoder_offset[i-1]`` (rad);
* ``dtheta{i}``: joint rate (rad/s);
* ``strain{i}@{X}``: ``strain_gain[i-1]`` × curvature w_i''(X) at X metres along link i
  (default gain 1: the column is the curvature in 1/m; a gauge at distance c from the neutral
  axis on the +y side reads −c·w'');
* ``tip_x``, ``tip_y``: tip position (m, base frame);
* ``tipacc_x``, ``tipacc_y``: tip acceleration (m/s², base frame).
"""
from __future__ import annotations

import re

import casadi as ca
import numpy as np

from ..core.errors import ModelInputError
from ..model.fem import shape_functions

_JOINT = re.compile(r"^(d?theta)(\d+)$")
_STRAIN = re.compile(r"^strain(\d+)@([0-9.eE+-]+)$")
TIP = ("tip_x", "tip_y", "tipacc_x", "tipacc_y")


def signal_help(n_links):
    """The allowed signal names, for messages.

    Parameters
    ----------
    n_links : int
        Number of links.

    Returns
    -------
    str
    """
    return (f"theta1..theta{n_links}, dtheta1..dtheta{n_links}, strainI@X (link I, X metres "
            "from its root), tip_x, tip_y, tipacc_x, tipacc_y")


def is_signal(name):
    """Whether a column name is a measured-signal name (any link number).

    Parameters
    ----------
    name : str
        Column name.

    Returns
    -------
    bool
    """
    return bool(_JOINT.match(name) or _STRAIN.match(name) or name in TIP)


def curvature_row(link_matrices, X):
    """The row c with w''(X) = c · w for one link's nodal coordinates.

    Parameters
    ----------
    link_matrices : LinkMatrices
        The link's integrals (nodal, not reduced).
    X : float
        Abscissa along the link, 0 <= X <= L.

    Returns
    -------
    ndarray, shape (n_dof,)
    """
    lm = link_matrices
    l = lm.length / lm.n_elements
    j = min(int(X / l), lm.n_elements - 1)
    _, _, dd = shape_functions(np.array([X - j * l]), l)
    row = np.zeros(2 * lm.n_elements + 2)
    row[2 * j:2 * j + 4] = dd[0]
    return row[2:]


def parse_signal(name, model):
    """Check a signal name against the model: (kind, link or joint index, position).

    Parameters
    ----------
    name : str
        Signal name.
    model : FlexibleArmModel
        The model.

    Returns
    -------
    tuple
        (kind, index, X) with kind one of 'theta', 'dtheta', 'strain', 'tip'.

    Raises
    ------
    ModelInputError
        For a name that is not a signal of this arm.
    """
    n = model.n_joints
    m, s = _JOINT.match(name), _STRAIN.match(name)
    if m and 1 <= int(m.group(2)) <= n:
        return m.group(1), int(m.group(2)) - 1, None
    if s and 1 <= int(s.group(1)) <= n:
        i = int(s.group(1)) - 1
        try:
            X = float(s.group(2))
        except ValueError:
            X = -1.0
        L = model.arm.links[i].length
        if not 0 <= X <= L:
            raise ModelInputError(f"signal {name!r}: position {s.group(2)} is not allowed: "
                                  f"give 0 <= X <= {L:g} m (the length of link {i + 1})")
        return "strain", i, X
    if name in TIP:
        return "tip", None, name
    raise ModelInputError(f"signal {name!r} is not allowed for this {n}-link arm: give "
                          + signal_help(n))


def output_function(dyn, names, sensor_index):
    """casadi.Function (q, v, a, p) -> the predicted signals, in the order of ``names``.

    Parameters
    ----------
    dyn : ParametricDynamics
        The parametric model (symbols and geometry).
    names : list of str
        Signal names.
    sensor_index : callable
        (field, index) -> position of that sensor parameter in p, or None if not fitted.

    Returns
    -------
    casadi.Function
    """
    model, q, v, a, p = dyn.model, dyn.q, dyn.v, dyn.a, dyn.p
    T = ca.DM(dyn.T)
    qn = ca.mtimes(T, q)
    pos = model.tip(ca.vertcat(qn, ca.mtimes(T, v)))[0]
    out = []
    acc = None
    for name in names:
        kind, i, X = parse_signal(name, model)
        if kind in ("theta", "dtheta"):
            k = int(dyn.joint_indices[i])
            if kind == "dtheta":
                out.append(v[k])
                continue
            j = sensor_index("encoder_offset", i)
            out.append(q[k] + (p[j] if j is not None else 0))
        elif kind == "strain":
            s = model.elastic_slices[i]
            kappa = ca.dot(ca.DM(curvature_row(model.links[i], X)), qn[s])
            j = sensor_index("strain_gain", i)
            out.append(kappa * (p[j] if j is not None else 1))
        elif X.startswith("tipacc"):
            if acc is None:
                Jq = ca.jacobian(pos, q)
                vel = ca.mtimes(Jq, v)
                acc = ca.mtimes(Jq, a) + ca.jtimes(vel, q, v)
            out.append(acc[0 if X.endswith("x") else 1])
        else:
            out.append(pos[0 if X.endswith("x") else 1])
    return ca.Function("signals", [q, v, a, p], [ca.vertcat(*out)], ["q", "v", "a", "p"],
                       ["y"])
