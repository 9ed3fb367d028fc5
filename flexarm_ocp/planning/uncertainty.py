"""The uncertainty box of a robust plan and the model instances chosen in it.

A box gives each uncertain parameter (a path of :mod:`flexarm_ocp.model.parameters`) a range
[lo, hi]; a robust plan (docs/formulation.md §F11) is designed on the nominal arm and on K − 1
further arms at points of the box: its corners first, then the points of a Halton sequence
(scrambling off, so that the choice is reproducible), skipping any point equal to the nominal.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.parameters import get_parameter, parse_value, set_parameter
from .request import PlanInputError

#: most model instances of one robust plan (the NLP grows linearly with them)
MAX_SAMPLES = 33


@dataclass
class Box:
    """Ranges of the uncertain parameters.

    Attributes
    ----------
    paths : list of str
        Parameter paths, e.g. ``"payload.mass"``.
    lo, hi : ndarray
        Range of each, in the parameter's units.
    nominal : ndarray
        The nominal arm's values.
    """

    paths: list
    lo: np.ndarray
    hi: np.ndarray
    nominal: np.ndarray

    def describe(self) -> str:
        """The box as text, e.g. ``payload.mass in [0, 0.032]``.

        Returns
        -------
        str
        """
        return ", ".join(f"{p} in [{a:.4g}, {b:.4g}]"
                         for p, a, b in zip(self.paths, self.lo, self.hi))


def parse_box(arm, uncertainty):
    """Validate an uncertainty specification into a :class:`Box`.

    Parameters
    ----------
    arm : Arm
        The nominal arm.
    uncertainty : dict
        ``{path: (lo, hi)}``; each bound a number or a change relative to the nominal value
        (``"-10%"``, ``"x1.2"``); a ``"lo:hi"`` string is accepted for the pair.

    Returns
    -------
    Box

    Raises
    ------
    PlanInputError
        An empty specification, a range that is not a pair or has lo > hi, a non-finite
        bound; :class:`~flexarm_ocp.core.errors.ArmConfigError` for a path that does not
        exist or a value the arm refuses.
    """
    if not isinstance(uncertainty, dict) or not uncertainty:
        raise PlanInputError("uncertainty: give a dict {parameter path: (low, high)}, e.g. "
                             "{'payload.mass': (0.0, 0.05)}")
    paths, lo, hi, nom = [], [], [], []
    for path, rng in uncertainty.items():
        nominal = get_parameter(arm, path)          # an unknown path lists the allowed ones
        if isinstance(rng, str):
            rng = rng.split(":")
        if isinstance(rng, (str, bytes)) or np.ndim(rng) != 1 or len(rng) != 2:
            raise PlanInputError(f"uncertainty[{path!r}] = {rng!r} is not allowed: give a "
                                 "pair (low, high), e.g. (0, 0.05) or ('-10%', '+10%')")
        a, b = (parse_value(v, nominal, f"uncertainty[{path!r}]") for v in rng)
        if not (np.isfinite(a) and np.isfinite(b)) or a > b:
            raise PlanInputError(f"uncertainty[{path!r}] = [{a:.4g}, {b:.4g}] is not allowed: "
                                 "give finite bounds with low <= high")
        for v in (a, b):
            set_parameter(arm, path, v)             # the arm must accept both ends
        paths.append(path)
        lo.append(a)
        hi.append(b)
        nom.append(nominal)
    return Box(paths, np.array(lo), np.array(hi), np.array(nom))


def _halton(n, dim):
    """The first n points (n, dim) of the Halton sequence in [0, 1]^dim (bases: primes)."""
    primes = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53]
    out = np.zeros((n, dim))
    for j in range(dim):
        b = primes[j % len(primes)]
        for i in range(n):
            f, r, k = 1.0, 0.0, i + 1
            while k > 0:
                f /= b
                r += f * (k % b)
                k //= b
            out[i, j] = r
    return out


def default_samples(box):
    """Instances used when none is asked for: the nominal and the 2^d corners, at least 5.

    Parameters
    ----------
    box : Box

    Returns
    -------
    int
    """
    return int(min(MAX_SAMPLES, max(5, 2 ** len(box.paths) + 1)))


def instance_points(box, samples=None):
    """Parameter values of the model instances: the nominal first, then the box's corners and
    Halton points, none repeated.

    Parameters
    ----------
    box : Box
    samples : int, optional
        Number of instances K including the nominal (default :func:`default_samples`),
        2 … :data:`MAX_SAMPLES`.

    Returns
    -------
    ndarray (K, d)
        Row 0 is the nominal.
    """
    K = default_samples(box) if samples is None else samples
    if isinstance(K, bool) or not isinstance(K, (int, np.integer)) \
            or not 2 <= K <= MAX_SAMPLES:
        raise PlanInputError(f"samples = {samples!r} is not allowed: give an integer from 2 to "
                             f"{MAX_SAMPLES} (model instances, the nominal included)")
    pts = _distinct(box, [box.nominal.copy()], K)
    if len(pts) < K:
        raise PlanInputError(f"samples = {K}: the box has only {len(pts)} distinct points "
                             "(a zero-width range?); ask for fewer")
    return np.array(pts)


def _distinct(box, pts, K):
    """``pts`` extended by the box's corners and Halton points, none repeated, up to K."""
    d = len(box.paths)
    corners = np.array([[(i >> j) & 1 for j in range(d)] for i in range(2 ** d)], float)
    unit = np.vstack([corners, _halton(4 * K + 8, d)])
    scale = np.maximum(np.abs(box.hi - box.lo), 1e-300)
    pts = [np.asarray(p, float) for p in pts]
    for p in box.lo + unit * (box.hi - box.lo):
        if len(pts) >= K:
            break
        if all(np.max(np.abs(p - q) / scale) > 1e-9 for q in pts):
            pts.append(p)
    return pts


def candidate_points(box, points, count=16):
    """Points of the box that are not instances yet (the next corners and Halton points), where
    a robust plan is checked between its instances.

    Parameters
    ----------
    box : Box
    points : ndarray (K, d)
        The instances so far.
    count : int, optional
        Candidates wanted.

    Returns
    -------
    ndarray (≤ count, d)
    """
    K = len(points)
    return np.array(_distinct(box, list(points), K + count)[K:])


def instance_arms(arm, box, points):
    """The arm at each point of the box.

    Parameters
    ----------
    arm : Arm
        Nominal arm.
    box : Box
    points : ndarray (K, d)

    Returns
    -------
    list of Arm
    """
    arms = []
    for p in points:
        a = arm
        for path, v in zip(box.paths, p):
            a = set_parameter(a, path, float(v))
        arms.append(a)
    return arms
