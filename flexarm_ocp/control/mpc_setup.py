"""The checked settings of :func:`~flexarm_ocp.control.mpc.mpc`: the earlier release's
keywords, the limits in the prediction's deviation coordinates, the soft outputs and the
prediction model with its regulator (docs/formulation.md §F12)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..core.errors import ModelInputError
from ..core.legacy import take_over
from ..core.options import Limits, angle_bounds
from ..core.validation import integer, not_allowed, one_of, positive, vector
from ..model.lagrangian import FlexibleArmModel
from .design import lqr
from .mpc_intervals import INTEGRATORS
from .mpc_qp import SOLVER_NAMES, available
from .mpc_realtime import MPCSolver
from .mpc_support import projection, spillover_radius
from .weights import link_tip_rows

__all__ = ["LIMIT_KEYWORDS", "KeywordLimits", "limit_name", "legacy_mpc", "positive_limits",
           "soft_rows", "prediction_setup", "holdable", "checked", "KINDS"]

KINDS = ("linear", "nmpc")


#: the keywords of the earlier ``mpc`` and the field of :class:`Limits` each became
LIMIT_KEYWORDS = {"torque_limit": "torque", "torque_rate_limit": "torque_rate",
                   "angle_limits": "angles", "deflection_limit": "deflection"}


@dataclass(frozen=True)
class KeywordLimits(Limits):
    """Limits made from the deprecated keywords: the messages name those keywords."""


def limit_name(limits, field):
    """How a limit is named in a message: the deprecated keyword it came from, or
    ``limits.<field>``.

    Parameters
    ----------
    limits : Limits
        The limits given.
    field : str
        The field of :class:`~flexarm_ocp.core.options.Limits`.

    Returns
    -------
    str
    """
    if isinstance(limits, KeywordLimits):
        return next(k for k, f in LIMIT_KEYWORDS.items() if f == field)
    return f"limits.{field}"


def legacy_mpc(old, new):
    """The keywords of the earlier ``mpc`` → ``limits=`` and ``prediction=``.

    Parameters
    ----------
    old, new : dict
        The deprecated and the current keywords given.

    Returns
    -------
    dict
        The current keywords.

    Raises
    ------
    ModelInputError
        When a deprecated limit and ``limits=`` are both given.
    """
    given = {f: old[k] for k, f in LIMIT_KEYWORDS.items() if k in old}
    if given:
        if new.get("limits") is not None:
            raise ModelInputError(f"{', '.join(k for k in LIMIT_KEYWORDS if k in old)}= "
                                  "(deprecated) and limits= were both given: give limits= "
                                  "only")
        new["limits"] = KeywordLimits(**given)
    take_over(old, new, "prediction_model", "prediction")
    take_over(old, new, "modes", "prediction")
    return new


def positive_limits(value, n, what, default):
    """A per-joint bound > 0 (inf: none), or ``default`` when not given.

    Parameters
    ----------
    value : float, array_like or None
        One bound, or one per joint.
    n : int
        Joint count.
    what : str
        Its name in a message.
    default : ndarray
        The bound when ``value`` is None.

    Returns
    -------
    ndarray (n,)
    """
    if value is None:
        return default
    v = vector(value, n, what, allow_inf=True)
    if np.any(v <= 0):
        raise not_allowed(what, value, f"must be a number > 0 (or one per joint, {n}), inf "
                          "for none")
    return v


def soft_rows(pred, x_goal, limits):
    """Soft outputs y = C ζ (deviations about the goal), their bounds and scales.

    Parameters
    ----------
    pred : FlexibleArmModel
        The prediction model.
    x_goal : ndarray
        Its goal state.
    limits : Limits
        The deflection bound (per link) and the angle rows (one per joint).

    Returns
    -------
    C : ndarray (rows, nx + n_joints)
    lo, hi, scale : ndarray (rows,)
    """
    na = pred.nx + pred.n_joints
    rows, lo, hi, scale = [], [], [], []
    if limits.deflection is not None:
        what = limit_name(limits, "deflection")
        d = vector(limits.deflection, pred.n_joints, what)
        if np.any(~np.isfinite(d)) or np.any(d <= 0):
            raise not_allowed(what, limits.deflection, "must be a finite number > 0 (m), or "
                              "one per link")
        for i, row in enumerate(link_tip_rows(pred)):
            rows.append(np.concatenate([row, np.zeros(na - pred.nx)]))
            lo.append(-d[i])
            hi.append(d[i])
            scale.append(d[i])
    if limits.angles is not None:
        what = limit_name(limits, "angles")
        a_lo, a_hi = angle_bounds(limits.angles, pred.n_joints, what=what)
        th = x_goal[pred.joint_indices]
        if np.any(th < a_lo) or np.any(th > a_hi):
            raise not_allowed(what, limits.angles, "the goal angles "
                              f"{np.round(th, 6).tolist()} must be inside the bounds")
        for i, j in enumerate(pred.joint_indices):
            row = np.zeros(na)
            row[j] = 1.0
            rows.append(row)
            lo.append(a_lo[i] - th[i])
            hi.append(a_hi[i] - th[i])
            scale.append(np.deg2rad(1.0))
    C = np.array(rows).reshape(-1, na)
    return C, np.array(lo), np.array(hi), np.array(scale)


def prediction_setup(model, prediction, x_p, tau_p, T, lqr_options):
    """The prediction model, its goal equilibrium, the LQR design on it, the projection and
    the spillover radius; ``prediction='auto'`` raises the mode count from 2 until the
    unconstrained law stabilises ``model``'s linearization (docs/formulation.md §F12).

    Parameters
    ----------
    model : FlexibleArmModel
        The controlled model.
    prediction : "auto", int or FlexibleArmModel
        The prediction model or its mode count.
    x_p, tau_p : ndarray
        The goal state and holding torque of ``model``.
    T : float
        Control period (s).
    lqr_options : dict
        Keywords of :func:`~flexarm_ocp.control.design.lqr`.

    Returns
    -------
    pred, eq, design, Pi, radius
        The prediction model, its equilibrium, the LQR on it, the state projection and the
        spillover radius.
    """
    angles = x_p[model.joint_indices]
    given = prediction if isinstance(prediction, FlexibleArmModel) else None
    if given is not None or model.modes is not None:
        counts = [None]
    elif prediction == "auto":
        top = max(lm.n_dof for lm in model.links)
        counts = list(range(min(2, top), top + 1))
    else:
        counts = [prediction]
    stiff = {"off": False, "exact": "exact"}.get(model.stiffening, True)
    for k in counts:
        if k is None:
            pred = model if given is None else given
        else:
            pred = FlexibleArmModel(model.arm, geometric_stiffening=stiff,
                                    modes=[min(k, lm.n_dof) for lm in model.links])
        eq = pred.static_equilibrium(angles)
        design = lqr(pred, eq, control_period=T, **lqr_options)
        if design.torque_gain is None:
            raise ModelInputError("mpc needs the torque-rate-weighted design: "
                                  "torque_rate_tolerance=None is not allowed")
        Pi = projection(model, pred)
        radius = spillover_radius(model, x_p, tau_p, design, Pi, T)
        if radius <= 1.0 + 1e-7:
            break
    return pred, eq, design, Pi, radius


def holdable(model, tau_eq, limit, limits):
    """Refuse a goal whose holding torque exceeds the torque limit (the arm would fall).

    Parameters
    ----------
    model : FlexibleArmModel
        The controlled model.
    tau_eq : ndarray
        Holding torque at the goal (N m).
    limit : ndarray
        Torque limit per joint (N m).
    limits : Limits
        The limits given (for the name in the message).

    Raises
    ------
    ModelInputError
        Naming the holding torque and the joint.
    """
    over = np.abs(tau_eq) > limit * (1 + 1e-12)
    if np.any(over):
        j = int(np.argmax(over))
        raise ModelInputError(
            f"{limit_name(limits, 'torque')} = {limit[j]:g} N m cannot hold the goal: its "
            f"holding torque is {abs(tau_eq[j]):.4g} N m at joint {j + 1} (gravity); raise the "
            "torque limit above it or choose another goal")


def checked(horizon, control_period, kind, prediction, soft_penalty, solver, limits):
    """The scalar settings of :func:`mpc`, checked.

    Parameters
    ----------
    horizon, control_period, kind, prediction, soft_penalty, solver, limits
        As given to :func:`~flexarm_ocp.control.mpc.mpc`.

    Returns
    -------
    tuple
        (N, T, MPCSolver, limits).
    """
    N = integer(horizon, "horizon", 1, 500)
    T = positive(control_period, "control_period")
    one_of(kind, "kind", KINDS)
    if not (prediction == "auto" if isinstance(prediction, str) else
            isinstance(prediction, FlexibleArmModel) or (
                isinstance(prediction, (int, np.integer)) and not isinstance(prediction, bool)
                and prediction >= 1)):
        raise not_allowed("prediction", prediction, "use 'auto', a mode count >= 1 per link "
                          "or a FlexibleArmModel")
    positive(soft_penalty, "soft_penalty")
    settings = solver if isinstance(solver, MPCSolver) else MPCSolver(qp=solver)
    name = settings.name()
    if not isinstance(name, str) or name not in SOLVER_NAMES or not available(name):
        raise not_allowed("solver", solver, "use one of "
                          + ", ".join(k for k in SOLVER_NAMES if available(k))
                          + " or fa.MPCSolver(qp=, deadline=, max_iter=, integrator=)")
    if settings.deadline is not None:
        positive(settings.deadline, "solver.deadline")
    integer(settings.max_iter, "solver.max_iter", 1, 10**6)
    one_of(settings.integrator, "solver.integrator", INTEGRATORS)
    settings = dataclasses.replace(settings, qp=name)
    limits = Limits() if limits is None else limits
    if not isinstance(limits, Limits):
        raise not_allowed("limits", limits, "give Limits(torque=, torque_rate=, angles=, "
                          "deflection=)")
    return int(N), float(T), settings, limits
