"""A study's cases: the full grid of ``[vary]``, times the rows of ``[zip]``, times the
Monte-Carlo draws of ``[sample]`` — each case a dict of inputs and a key hashed from them.

The key (16 hex digits of SHA-256 over the arm, the task, its fixed options and the case's
inputs) is what resuming matches: a case whose key is already in the output is not run again.
"""
from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Case:
    """One case of a study.

    Attributes
    ----------
    index : int
        Position in the study (the output is sorted by it).
    inputs : dict
        Varied quantity -> value (arm parameters as numbers, options as given).
    key : str
        Hash of the study's fingerprint and the inputs.
    """

    index: int
    inputs: dict
    key: str


def case_key(fingerprint, inputs) -> str:
    """The key of a case: 16 hex digits of SHA-256 over the study's fingerprint and its inputs.

    Parameters
    ----------
    fingerprint : dict
        :meth:`Study.fingerprint`.
    inputs : dict
        The case's inputs.

    Returns
    -------
    str
    """
    text = json.dumps({"study": fingerprint, "inputs": inputs}, sort_keys=True,
                      allow_nan=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def draws(study) -> list:
    """The Monte-Carlo inputs: ``study.samples`` dicts drawn with ``study.seed``.

    Quantities are drawn in the order the study lists them, each a vector of all samples, so
    the draws depend only on the ``[sample]`` table (not on the grid).

    Parameters
    ----------
    study : Study
        The study.

    Returns
    -------
    list of dict
        Empty without ``[sample]``.
    """
    if not study.sample:
        return []
    rng = np.random.default_rng(study.seed)
    cols = {}
    for name, d in study.sample.items():
        n = study.samples
        if d["distribution"] == "uniform":
            cols[name] = rng.uniform(d["low"], d["high"], n)
        elif d["distribution"] == "normal":
            cols[name] = rng.normal(d["mean"], d["std"], n)
        else:   # lognormal: median exp(sigma z)
            cols[name] = d["median"] * np.exp(d["sigma"] * rng.standard_normal(n))
    return [{k: float(v[i]) for k, v in cols.items()} for i in range(study.samples)]


def expand(study) -> list:
    """Every case of a study, in order.

    Parameters
    ----------
    study : Study
        The study.

    Returns
    -------
    list of Case
    """
    grid = [dict(zip(study.grid, combo)) for combo in itertools.product(*study.grid.values())]
    n_zip = len(next(iter(study.zip.values()))) if study.zip else 0
    zipped = [{k: v[i] for k, v in study.zip.items()} for i in range(n_zip)] or [{}]
    sampled = draws(study) or [{}]
    fp = study.fingerprint()
    out = []
    for g, z, s in itertools.product(grid, zipped, sampled):
        inputs = {**g, **z, **s}
        out.append(Case(index=len(out), inputs=inputs, key=case_key(fp, inputs)))
    return out
