"""The flexible plan's problem data: its grid and objective settings, and its bounds (the
formulation of :mod:`.planner`'s docstring, docs/formulation.md §F8)."""
from __future__ import annotations

import numpy as np

from .collocation import Settings
from .solve import Bounds
from .systems import tip_deflection_rows

__all__ = ["flexible_settings", "flexible_bounds"]


def flexible_settings(pm, req, rigid, T_guess, tip_ref):
    """Grid and objective of the flexible plan, normalised by the rigid plan's torque size so
    that the objective is of order one.

    Parameters
    ----------
    pm : FlexibleArmModel
        The planning model.
    req : Request
        The validated request (its grid, mesh, weights, limits).
    rigid : Outcome
        The rigid twin's plan (its torque sizes).
    T_guess : float
        The duration the scales are taken at (s).
    tip_ref : float
        Size of the guess's tip deflection (m), the tip objective's unit.

    Returns
    -------
    Settings
    """
    w = req.weights
    tau_ref = np.maximum(np.max(np.abs(rigid.sol["X"][:, 2 * pm.n_joints:]), axis=0),
                         1e-3 * np.where(np.isfinite(req.torque_limit), req.torque_limit, 1.0))
    rows, scale, bound = tip_deflection_rows(pm, req.deflection_limit)
    return Settings(intervals=req.intervals, degree=req.degree, scheme=req.scheme,
                    torque_state=True, free_time=req.free_time, w_time=w["time"],
                    w_effort=w["effort"], w_rate=w["rate"], w_tip=w["tip"],
                    w_elastic=w["elastic"], elastic=pm.elastic_indices, T_ref=T_guess,
                    tau_ref=tau_ref, tip_ref=max(tip_ref, 1e-9), deflection_rows=rows,
                    deflection_scale=scale, deflection_bound=bound, fractions=req.mesh)


def flexible_bounds(pm, req, eq_s, eq_g, T, T_min):
    """Start state, fixed end entries, state, input and duration bounds, and the terminally
    constrained modes of the flexible plan (the formulation of :mod:`.planner`).

    Parameters
    ----------
    pm : FlexibleArmModel
        The planning model (modal coordinates, unit modal mass).
    req : Request
        The validated request.
    eq_s, eq_g : Equilibrium
        Static equilibria at the start and goal angles.
    T : float
        The duration guess (s); a mode is constrained at rest when ω h ≤ π with h = T/N.
    T_min : float or None
        The rigid-arm minimum time (the free-time lower bound).

    Returns
    -------
    Bounds
    """
    nq, n = pm.nq, pm.n_joints
    lim = req.torque_limit
    h = T / req.intervals
    constrained = []
    end = {}
    j = pm.joint_indices
    for i in range(n):
        end[j[i]] = req.goal[i]
        end[nq + j[i]] = 0.0
        end[2 * nq + i] = eq_g.tau[i]
    for sl, lm in zip(pm.elastic_slices, pm.links):
        # unit loaded modal mass, so diag(K) holds ω_k² (reduction.clamped_link_modes)
        omega = np.sqrt(np.maximum(np.diag(lm.K), 0.0))
        idx = np.arange(nq)[sl]
        for k, (col, om) in enumerate(zip(idx, omega)):
            if k == 0 or om * h <= np.pi:
                end[col] = eq_g.q[col]
                end[nq + col] = 0.0
                constrained.append(int(col))
    inf = np.full(nq, np.inf)
    qlo, qhi = -inf.copy(), inf.copy()
    qlo[j], qhi[j] = req.angle_lower, req.angle_upper
    T_bounds = (0.05 * T, 20 * T) if req.free_time else (req.duration, req.duration)
    if req.free_time and T_min is not None:
        T_bounds = (0.5 * T_min, 20 * T)
    return Bounds(start=np.concatenate([eq_s.q, np.zeros(nq), eq_s.tau]), end=end,
                  lo=np.concatenate([qlo, -inf, -lim]), hi=np.concatenate([qhi, inf, lim]),
                  u_lo=-req.torque_rate_limit, u_hi=req.torque_rate_limit, T=T_bounds,
                  constrained=constrained)
