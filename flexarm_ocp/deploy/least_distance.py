"""The export-time data of the exported MPC's QP in least-distance form (the solver is
:mod:`flexarm_ocp.deploy.mpc_solver_c`; the transformation is in its docstring and
docs/validation.md §V36)."""
from __future__ import annotations

import numpy as np

__all__ = ["least_distance_data"]


def least_distance_data(qp):
    """The export-time matrices of the least-distance form.

    Parameters
    ----------
    qp : dict
        :meth:`~flexarm_ocp.control.mpc.MPCController.linear_qp`.

    Returns
    -------
    dict
        ``M`` (NR × NV rows m_iᵀ), stored as ``dense`` (its first ``ni`` columns),
        ``dense_rows`` (rows whose dense part is nonzero), ``tail_col``, ``tail_val`` (each
        row's one entry beyond them, column −1 for none), ``simple`` (rows that are that
        entry alone, each in a column of its own: they fix one coordinate), ``lo_map``,
        ``lo_off``, ``hi_map``, ``hi_off`` (bounds of m_iᵀ u as affine maps of ζ0, ±inf where
        absent), ``d_map`` (nu × NA), ``d_off`` (nu), ``d_u`` (nu × NV):
        Δ_0 = d_u u + d_map ζ0 + d_off; ``seed``: the rows of the cold start's working set
        (the slacks' lower bounds).
    """
    H = np.asarray(qp["H"], float)
    A = np.asarray(qp["A"], float).reshape(-1, H.shape[0])
    nv, na = H.shape[0], np.asarray(qp["g_map"]).shape[1]
    nu = np.asarray(qp["tau_eq"]).size
    R = np.linalg.cholesky(H).T                      # H = RᵀR
    Rinv = np.linalg.solve(R, np.eye(nv))
    Hinv = Rinv @ Rinv.T
    Vm, Vo = -Hinv @ qp["g_map"], -Hinv @ qp["g_offset"]
    Af = np.vstack([np.eye(nv), A])
    lo_map = np.vstack([np.zeros((nv, na)), qp["lba_map"]])
    hi_map = np.vstack([np.zeros((nv, na)), qp["uba_map"]])
    lo_off = np.concatenate([qp["lbx"], qp["lba_offset"]])
    hi_off = np.concatenate([qp["ubx"], qp["uba_offset"]])
    keep = np.isfinite(lo_off) | np.isfinite(hi_off)
    Af, lo_map, hi_map, lo_off, hi_off = (a[keep] for a in (Af, lo_map, hi_map, lo_off,
                                                              hi_off))
    shift_map, shift_off = Af @ Vm, Af @ Vo
    out = _split_rows(Af @ Rinv)
    for side, mp, off in (("lo", lo_map, lo_off), ("hi", hi_map, hi_off)):
        finite = np.isfinite(off)
        out[f"{side}_map"] = np.where(finite[:, None], mp - shift_map, 0.0)
        out[f"{side}_off"] = np.where(finite, off - shift_off, off)
    out.update(d_map=Vm[:nu], d_off=Vo[:nu], d_u=Rinv[:nu])
    # the cold start's working set: the slacks' lower bounds (rows of v beyond the increments)
    kept = np.flatnonzero(keep)
    n_inc = nv - int(np.count_nonzero(qp["g_offset"]))    # the slacks have their penalty
    out["seed"] = np.flatnonzero((kept >= n_inc) & (kept < nv))
    return out


def _split_rows(M):
    """M as a dense block of its first ``NI`` columns plus at most one entry per row beyond
    them: the least ``NI`` for which that holds (the slacks' columns, H being diagonal there)."""
    nr, nv = M.shape
    nz = M != 0.0
    ni = nv
    while ni > 0 and (nz[:, ni - 1:].sum(axis=1) <= 1).all():
        ni -= 1
    tail = nz[:, ni:]
    has = tail.any(axis=1)
    col = np.where(has, ni + tail.argmax(axis=1), -1)
    val = np.where(has, M[np.arange(nr), np.maximum(col, 0)], 0.0)
    dense_rows = nz[:, :ni].any(axis=1)
    pure = ~dense_rows & has
    cols, counts = np.unique(col[pure], return_counts=True)
    simple = pure & np.isin(col, cols[counts == 1])
    return {"M": M, "dense": M[:, :ni], "ni": ni, "dense_rows": dense_rows,
            "tail_col": col, "tail_val": val, "simple": simple}
