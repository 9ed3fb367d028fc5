"""``Grid(elements="auto")``: the planning model's element counts, chosen by convergence.

A plan cancels the vibration of the modes its torques excite, so those modes' frequencies must
be those of the beam, not of a coarse mesh.  The modes that matter are those inside the move's
bandwidth: a rest-to-rest move of duration T with continuous torques and torque rates has a
spectrum that falls off as f⁻³ beyond 1/T, to about 10⁻³ of its peak at B/T with
B = :data:`BANDWIDTH_CYCLES`; so the modes with ω ≤ 2π B / T (at least the first of each link,
at most those the collocation grid carries) are checked.  Each link's element count, starting
from the arm's, is doubled until every such clamped frequency changes by less than
:data:`FREQUENCY_TOLERANCE` between n and 2n elements (docs/formulation.md §F8, Element counts).
"""
from __future__ import annotations

import warnings

import numpy as np

from ..model.fem import link_matrices
from ..model.reduction import clamped_link_modes, outboard_load

__all__ = ["converged_elements", "planning_elements", "BANDWIDTH_CYCLES",
           "FREQUENCY_TOLERANCE", "MAX_ELEMENTS"]

#: the move's bandwidth, in cycles per duration
BANDWIDTH_CYCLES = 10.0
#: largest relative change of a checked clamped frequency between n and 2n elements
FREQUENCY_TOLERANCE = 1e-3
#: the element counts are not raised beyond this per link
MAX_ELEMENTS = 32


def converged_elements(arm, duration, h):
    """Per link, the least element count (≥ the arm's) whose in-band modes are converged.

    Parameters
    ----------
    arm : Arm
        The arm (its links and their element counts).
    duration : float
        The move's duration T (s), which sets the bandwidth 2π B / T.
    h : float
        The collocation interval (s): modes with ω h > π are not planned and not checked.

    Returns
    -------
    counts : list of int
        Element count per link (the arm's where it was converged already; rigid links kept).
    worst : list of float
        Per link, the largest relative change of a checked frequency at that count (0 for a
        rigid link).
    """
    band = min(2 * np.pi * BANDWIDTH_CYCLES / duration, np.pi / h)
    counts, worst = [], []
    for i, link in enumerate(arm.links):
        n = int(link.elements)
        if n < 1 or not np.isfinite(link.EI):
            counts.append(n)
            worst.append(0.0)
            continue
        load = outboard_load(arm, i)
        w_n = _clamped(link, n, load)
        while True:
            w_2n = _clamped(link, 2 * n, load)
            k = max(1, int(np.sum(w_2n <= band)))
            k = min(k, w_n.size)
            change = float(np.max(np.abs(w_n[:k] - w_2n[:k]) / w_2n[:k]))
            if change <= FREQUENCY_TOLERANCE or 2 * n > MAX_ELEMENTS:
                break
            n, w_n = 2 * n, w_2n
        counts.append(n)
        worst.append(change)
    return counts, worst


def _clamped(link, n, load):
    """Clamped-free frequencies of one link on n elements with its outboard load (rad/s)."""
    omega, _ = clamped_link_modes(link_matrices(link.length, link.mass_per_length, link.EI, n),
                                  load)
    return np.asarray(omega)


def planning_elements(model, elements, req, T_min, intervals, warm_start=None, say=None):
    """The model a plan is solved on: the user's, or the same arm with converged element counts.

    Parameters
    ----------
    model : FlexibleArmModel
        The user's model.
    elements : "auto" or None
        ``Grid.elements``: "auto" raises the counts by :func:`converged_elements`; None keeps
        the model's.
    req : Request
        The validated request (its duration; free time: 1.5 × T_min is taken).
    T_min : float or None
        The rigid-arm minimum time.
    intervals : int
        The first mesh's interval count (the grid's resolution limit).
    warm_start : PlanResult, optional
        With a warm start of at least the model's counts on every link, the counts are its
        model's (a sequence of warm-started plans stays on one model).
    say : callable, optional
        Stage report; told the choice when the counts change.

    Returns
    -------
    model : FlexibleArmModel
        The model to plan on.
    notes : list of str
        Empty when the counts were kept, else one line saying what was chosen and why (also
        said).
    """
    model, note = _choose(model, elements, req, T_min, intervals, warm_start)
    if note and say is not None:
        say(note)
    return model, [note] if note else []


def _choose(model, elements, req, T_min, intervals, warm_start):
    """:func:`planning_elements`'s model and its note ("" when unchanged)."""
    if elements is None or model.modes is not None:
        return model, ""
    T = req.duration if req.duration is not None else (1.5 * T_min if T_min else None)
    if T is None:
        return model, ""
    counts, worst = converged_elements(model.arm, T, T / intervals)
    w = getattr(warm_start, "model", None)
    why = (f"the clamped frequencies below {BANDWIDTH_CYCLES:g} cycles per move converged to "
           f"{max(worst):.1e}")
    if w is not None and len(w.arm.links) == len(counts) \
            and all(a >= max(b, c) for a, b, c in zip(w.arm.n_elements, counts,
                                                     model.arm.n_elements)):
        counts, why = list(w.arm.n_elements), "the warm start's, at least the converged ones"
    if tuple(counts) == tuple(model.arm.n_elements):
        return model, ""
    arm = model.arm.with_elements(counts)
    if w is not None and w.arm == arm and w.stiffening == model.stiffening:
        chosen = w          # the warm start's model itself (its compiled functions kept)
    else:
        kind = {"off": False, "second-order": True, "exact": "exact"}[model.stiffening]
        with warnings.catch_warnings():   # the user's model has said it already
            warnings.simplefilter("ignore")
            chosen = type(model)(arm, geometric_stiffening=kind)
    return chosen, f"elements {list(model.arm.n_elements)} → {counts} per link ({why})"
