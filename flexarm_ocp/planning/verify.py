"""Built-in verification of a plan: open-loop replay on a finer model.

The planned torques (continuous, piecewise linear on the interval grid, so a linear hold
reproduces them exactly) drive a model with twice the elements per link and the planning
model's kind of stiffening (the default: the geometrically consistent model). After the motion
the final torque is held for ``hold`` seconds. When the goal is an unstable equilibrium under
constant torque (e.g. a link balanced upright under gravity) the joints are locked instead
during the hold — as a brake or a stiff servo would hold them — since an open-loop hold would
fall over and say nothing about vibration; the locked arm's free vibration is then computed
exactly from its clamped modes (small-vibration theory about the goal's static equilibrium)
instead of being integrated.

Figures: residual vibration = peak |w_tip(t) − w_tip*| over [T, T + hold], with w_tip* the
static tip deflection at the goal; tracking error = peak |θ(t) − θ_plan(t)| over [0, T];
final tip error = |tip(T) − tip*| (position, m).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..core.errors import StiffeningNote
from ..model.lagrangian import FlexibleArmModel
from ..simulation.driver import simulate
from ..simulation.results import SimulationResult


@dataclass
class Replay:
    """Result of replaying one plan.

    Attributes
    ----------
    simulation : SimulationResult
        The replay over [0, T + hold] (over [0, T] when the joints are locked after T).
    residual_vibration, tracking_error, final_tip_error : float
        The figures of the module docstring (m, rad, m); residual vibration inf when the
        replay failed.
    hold_mode : str
        "torque" or "locked joints".
    success : bool
        The replay ran to its end.
    message : str
        The simulation's message.
    hold_trace : (ndarray, ndarray) or None
        (t, tip − static) after T when the joints are locked.
    """

    simulation: SimulationResult  # over [0, T + hold]
    residual_vibration: float
    tracking_error: float
    final_tip_error: float
    hold_mode: str                # "torque" or "locked joints"
    success: bool
    message: str
    hold_trace: tuple | None = None  # (t, tip − static) after T when the joints are locked


def fine_model(model, start=None):
    """The verification model: twice the elements per link, the planning model's stiffening.

    A plan is verified on the kind of model it was planned on (docs/formulation.md §F8): the
    paper's unstiffened model, the exact inextensible kinematics, or the default second-order
    stiffened model, which at twice the elements may switch to the exact kinematics by itself
    where its mass matrix would be indefinite under the static sag (``note`` then says so).

    Parameters
    ----------
    model : FlexibleArmModel
        The user's model; its arm is rebuilt with twice the elements per link.
    start : array_like (n_joints,), optional
        Start joint angles (rad), default zeros; M(q) is checked at the static equilibrium
        there.

    Returns
    -------
    model : FlexibleArmModel
    note : str
        Empty, or how the verification model differs from the planning model's kind.
    """
    arm = model.arm.with_elements([2 * n for n in model.arm.n_elements])
    kind = {"off": False, "second-order": True, "exact": "exact"}[model.stiffening]
    with warnings.catch_warnings():   # the switch is reported in the note, not again
        warnings.simplefilter("ignore", StiffeningNote)
        fine = FlexibleArmModel(arm, geometric_stiffening=kind)
    note = ""
    if fine.stiffening != model.stiffening:
        note = f"verified with stiffening {fine.stiffening}: {fine.stiffening_note}"
    if fine.geometric_stiffening and not fine.exact_foreshortening:
        M = fine.mass_at(fine.static_equilibrium(start).q)
        if np.linalg.eigvalsh(0.5 * (M + M.T))[0] <= 0:
            fine = FlexibleArmModel(arm, geometric_stiffening="exact")
            note = ("verified with stiffening exact: the second-order mass matrix is "
                    "indefinite at this sagged start")
    return fine, note


def _simulate(*args, **kw):
    """The replay's simulation: fixed-step Rosenbrock, CVODES if that fails."""
    # fixed-step L-stable Rosenbrock at 1 ms: the stiff finite-element modes are damped
    # numerically instead of resolved, the modes that vibrate visibly (ω h < 0.3) are
    # integrated to better than 1e-4 — 15x faster than CVODES at rtol 1e-6 on 16 elements;
    # if the fixed step fails (large, fast elastic motion), CVODES at rtol 1e-6 decides
    res = simulate(*args, method="rosenbrock", step_size=1e-3, **kw)
    if not res.success:
        res = simulate(*args, method="cvodes", rtol=1e-6, atol=1e-9, **kw)
    return res


def _unstable_under_constant_torque(model, q_eq):
    M, K, _ = (np.array(m) for m in model.modal_matrices(q_eq))
    lam = scipy.linalg.eigh(0.5 * (K + K.T), 0.5 * (M + M.T), eigvals_only=True)
    return bool(lam[0] < -1e-9 * max(1.0, abs(lam[-1])))


def replay(fine, t_knots, tau_knots, start, goal, plan_angles, hold=3.0, output_dt=None):
    """Replay torques open-loop on ``fine`` and measure what is left.

    Parameters
    ----------
    fine : FlexibleArmModel
        Verification model.
    t_knots, tau_knots : ndarray
        Torque samples (linear hold) over [0, T].
    start, goal : ndarray
        Joint angles.
    plan_angles : callable
        t -> planned joint angles (for the tracking error).
    hold : float
        Seconds after T.
    output_dt : float, optional
        Output step of the replay (default T/1000, at most 2 ms).

    Returns
    -------
    Replay
    """
    T = float(t_knots[-1])
    dt = output_dt or min(2e-3, T / 1000)
    eq_g = fine.static_equilibrium(goal)
    tip_eq = float(fine.tip(eq_g.x)[2])
    pos_eq = np.array(fine.tip(eq_g.x)[0]).ravel()
    times = np.append(t_knots, T + hold + 1.0)
    vals = np.vstack([tau_knots, tau_knots[-1]])
    lock = _unstable_under_constant_torque(fine, eq_g.q)
    hold_trace = None
    if not lock:
        sim = _simulate(fine, T + hold, x0=start, torque=(times, vals), hold="linear",
                       output_dt=dt)
    else:
        sim = _simulate(fine, T, x0=start, torque=(times, vals), hold="linear", output_dt=dt)
        if sim.success:
            hold_trace = _locked_free_vibration(fine, sim.x[-1], eq_g, hold, dt)
    t = sim.t
    during = t <= T + 1e-12
    after = t >= T - 1e-12
    theta = sim.x[:, fine.joint_indices]
    ref = np.array([plan_angles(tt) for tt in t[during]])
    tracking = float(np.max(np.abs(theta[during] - ref))) if during.any() else np.nan
    if hold_trace is not None:
        resid = float(np.max(np.abs(hold_trace[1])))
    else:
        resid = float(np.max(np.abs(sim.tip_deflection[after] - tip_eq))) if after.any() \
            else np.inf
    kT = int(np.argmin(np.abs(t - T)))
    final_err = float(np.linalg.norm(sim.tip_position[kT] - pos_eq))
    ok = bool(sim.success) and (hold_trace is not None or t[-1] >= T + hold - 1e-6)
    return Replay(simulation=sim, residual_vibration=resid if ok else np.inf,
                  tracking_error=tracking, final_tip_error=final_err,
                  hold_mode="locked joints" if lock else "torque", success=ok,
                  message=sim.message, hold_trace=hold_trace)


def _locked_free_vibration(fine, xT, eq_g, hold, dt):
    """Tip vibration after T with the joints locked, from the clamped modes (exact, linear).

    The elastic state at T relative to the goal's static equilibrium is expanded in the
    mass-normalised clamped modes φ_k (joint entries zero): η_k = φ_kᵀ M δq, η̇_k = φ_kᵀ M δq̇,
    and the tip deflection is Σ_k c·φ_k (η_k cos ω_k t + η̇_k/ω_k sin ω_k t).  The lock stops
    the joints impulsively, keeping the elastic generalized momentum.

    Returns
    -------
    (t, tip) : ndarrays over [T, T + hold] (t from 0), tip relative to the static value.
    """
    nq = fine.nq
    modal = fine.modal_analysis(clamped=True, angles=eq_g.angles)
    M = fine.mass_at(eq_g.q)
    el = fine.elastic_indices
    dq = np.zeros(nq)
    dv = np.zeros(nq)
    dq[el] = xT[:nq][el] - eq_g.q[el]
    # locking is an impulsive constraint: the elastic momentum M_ee v_e + M_ej θ̇ is kept, so
    # the elastic rates take over the joint rates' share of the motion (important for light
    # hubs, where a joint rotation and an opposite deflection nearly cancel)
    j = fine.joint_indices
    dv[el] = xT[nq:][el] + np.linalg.solve(M[np.ix_(el, el)], M[np.ix_(el, j)] @ xT[nq:][j])
    Phi, w = modal.shapes, modal.frequencies
    eta, deta = Phi.T @ M @ dq, Phi.T @ M @ dv
    c = np.zeros(nq)
    last = fine.elastic_slices[-1]
    c[last] = fine.links[-1].tip_w
    cphi = c @ Phi
    t = np.arange(0.0, hold + dt / 2, dt)
    tip = (np.cos(np.outer(t, w)) * eta + np.sin(np.outer(t, w)) * deta / w) @ cphi
    return t, tip

