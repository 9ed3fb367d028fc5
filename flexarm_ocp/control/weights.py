"""Bryson-rule weights of the regulators: tolerances, the rows of each link's elastic tip
deflection, the vibration-energy Hessian, and the torque-rate tolerance of sampled designs
(used by :func:`flexarm_ocp.control.design.lqr`)."""
from __future__ import annotations

import numpy as np

from ..core.errors import ModelInputError
from ..core.validation import vector

__all__ = ["bryson_weights", "default_tolerances", "default_torque_rate_tolerance",
           "link_tip_rows"]


def _energy_hessian(model, x):
    """H with δxᵀ H δx / 2 = strain energy ½ δwᵀ K_e δw + kinetic energy of the elastic rates
    relative to the link frames ½ δẇᵀ M_ee δẇ: the vibration energy (PSD; the rigid joint
    motion is not penalised)."""
    M, _, Ke = (np.array(v) for v in model.modal_matrices(x[:model.nq]))
    e = model.elastic_indices
    H = np.zeros((model.nx, model.nx))
    H[:model.nq, :model.nq] = 0.5 * (Ke + Ke.T)
    H[np.ix_(model.nq + e, model.nq + e)] = 0.5 * (M + M.T)[np.ix_(e, e)]
    return H


def link_tip_rows(model):
    """Rows mapping the state to each link's elastic tip deflection.

    Parameters
    ----------
    model : FlexibleArmModel
        Full or reduced model.

    Returns
    -------
    ndarray (n_links, nx)
        Row i gives w_i(L_i) = tip_w · w_i (for one link: the ``tip_deflection`` output).
    """
    C = np.zeros((model.n_joints, model.nx))
    for i, (lm, sl) in enumerate(zip(model.links, model.elastic_slices)):
        C[i, sl] = lm.tip_w
    return C


def default_tolerances(model, tip_tolerance=None):
    """Bryson tolerances used by :func:`lqr` when none are given.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    tip_tolerance : float, optional
        A tip tolerance to use instead of the default (the energy tolerance follows it).

    Returns
    -------
    dict
        ``angle_tolerance`` (rad, one per joint): 2° scaled by L/L_i, L the arm's total length
        and L_i the length outboard of joint i, so that every joint's tolerance moves the tip
        by the same distance (2° for a single link); no ``rate_tolerance``; ``tip_tolerance``
        0.7 % of L (m); ``energy_tolerance`` 0.3 × the strain energy of the last link bent
        statically to that tip deflection, 0.3 · ½ (3 EI/L³) tol² (J), which damps every mode
        (and keeps them all in the cost, so the Riccati equations of the undamped FE modes are
        well posed).  With the torque-rate weight of sampled designs (:func:`lqr`) the
        regulator then settles a 10° offset faster than the rigid-arm PD baseline of
        :func:`pd_controller` while deflecting the tip less on the paper and lab-rig arms; the
        floppy two-link arm needs half this tip tolerance for that (see the tests).
    """
    last = model.arm.links[-1]
    lengths = np.array([l.length for l in model.arm.links])
    total = float(lengths.sum())
    outboard = np.cumsum(lengths[::-1])[::-1]
    tip = 7e-3 * total if tip_tolerance is None else float(tip_tolerance)
    return {"angle_tolerance": np.deg2rad(2.0) * total / outboard, "rate_tolerance": None,
            "tip_tolerance": tip,
            "energy_tolerance": 0.3 * 0.5 * 3 * last.EI / last.length**3 * tip**2}


def default_torque_rate_tolerance(model, x_eq, torque_scale=None):
    """Torque-rate tolerance of sampled designs: 0.3 τ_max ω₁ per joint (N m/s).

    ω₁ is the first clamped natural frequency at the operating angles: the torque may rise to
    its limit in about half a period of the first mode, which keeps the regulator from
    kicking the structure with torque steps.

    Parameters
    ----------
    model : FlexibleArmModel
    x_eq : ndarray (nx,)
        Operating state.
    torque_scale : array_like, optional
        τ_max per joint; default the torque limits (1 N m where there is none).

    Returns
    -------
    ndarray (n_joints,)
    """
    w1 = abs(float(model.natural_frequencies(clamped=True,
                                              angles=x_eq[model.joint_indices])[0]))
    lim = model.torque_limits if torque_scale is None else vector(torque_scale,
                                                                   model.n_joints,
                                                                   "torque_scale")
    lim = np.where(np.isfinite(lim), lim, 1.0)
    return 0.3 * lim * w1


def bryson_weights(model, x_eq, tau_eq, angle_tolerance, rate_tolerance=None,
                   tip_tolerance=None, energy_tolerance=None, torque_scale=None):
    """Bryson-rule LQR weights: each term is (quantity / acceptable size)².

    Q = Σ_i e_θiᵀ e_θi / tol_θ² + Σ_i e_θ̇iᵀ e_θ̇i / tol_θ̇² + Σ_i c_iᵀ c_i / tol_tip²
        + H / (2 E_tol),       R = diag(1 / τ_max²),

    with c_i the row giving link i's elastic tip deflection (for one link: the
    ``tip_deflection`` output) and H = blockdiag(K_e, M_ee) the Hessian of the strain energy
    and of the kinetic energy of the elastic rates, so δxᵀ H δx / 2 is the vibration energy.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    x_eq : ndarray (nx,)
        Operating state.
    tau_eq : ndarray (n_joints,)
        Holding torque (for joints without a torque limit).
    angle_tolerance : float or array_like
        Acceptable joint-angle error (rad), or one per joint.
    rate_tolerance : float or array_like, optional
        Acceptable joint rate (rad/s), or one per joint; None: no rate term.
    tip_tolerance : float, optional
        Acceptable elastic tip deflection of each link (m); None: no tip term.
    energy_tolerance : float, optional
        Acceptable vibration energy (J); None: no energy term.
    torque_scale : array_like, optional
        τ_max per joint; default the torque limits, or for a joint without one its holding
        torque magnitude if above 1 N m, else 1 N m.

    Returns
    -------
    Q : ndarray (nx, nx)
    R : ndarray (n_joints, n_joints)
    """
    nq, nu = model.nq, model.n_joints
    for v, what in ((angle_tolerance, "angle_tolerance"), (rate_tolerance, "rate_tolerance"),
                    (tip_tolerance, "tip_tolerance"), (energy_tolerance, "energy_tolerance")):
        if v is None:
            continue
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            arr = np.array([np.nan])
        if isinstance(v, bool) or arr.ndim > 1 or not np.all(np.isfinite(arr)) \
                or np.any(arr <= 0) or (arr.ndim == 1 and arr.size not in (1, nu)):
            raise ModelInputError(f"{what} = {v!r} is not allowed: must be a finite number > 0"
                                  + (" (or one per joint)" if "angle" in what or "rate" in what
                                     else ""))
    if angle_tolerance is None:
        raise ModelInputError("angle_tolerance = None is not allowed: give the acceptable "
                              "joint-angle error (rad)")
    Q = np.zeros((model.nx, model.nx))
    j = model.joint_indices
    Q[j, j] = 1.0 / np.asarray(angle_tolerance, dtype=float)**2
    if rate_tolerance is not None:
        Q[nq + j, nq + j] = 1.0 / np.asarray(rate_tolerance, dtype=float)**2
    if tip_tolerance is not None:
        C = link_tip_rows(model)
        Q += C.T @ C / tip_tolerance**2
    if energy_tolerance is not None:
        Q += _energy_hessian(model, x_eq) / (2.0 * energy_tolerance)
    if torque_scale is None:
        lim = model.torque_limits
        scale = np.where(np.isfinite(lim), lim, np.maximum(np.abs(tau_eq), 1.0))
    else:
        scale = vector(torque_scale, nu, "torque_scale")
        if np.any(scale <= 0):
            raise ModelInputError("torque_scale must be > 0 for every joint")
    return 0.5 * (Q + Q.T), np.diag(1.0 / scale**2)
