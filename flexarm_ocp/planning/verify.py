"""Built-in verification of a plan: open-loop replay on an independent and on a finer model.

The planned torques (continuous, piecewise linear on the interval grid, so a linear hold
reproduces them exactly) drive two models of the same arm: the geometrically exact beam model
(:func:`exact_model`, :data:`EXACT_ELEMENTS` elements per link and twice as many, the figure of
the finer one converged when the two agree, :func:`reference_converged`; the default
reference, docs/validation.md §V42), and the floating-frame model with twice the elements per
link and the planning model's kind of stiffening (:func:`fine_model`; a secondary figure, or
the reference with ``Verification(reference="floating-frame")``). After the motion
the final torque is held for ``hold`` seconds. When the goal is an unstable equilibrium under
constant torque (e.g. a link balanced upright under gravity) the joints are locked instead
during the hold — as a brake or a stiff servo would hold them — since an open-loop hold would
fall over and say nothing about vibration; the locked arm's free vibration is then computed
exactly from its clamped modes (small-vibration theory about the goal's static equilibrium)
instead of being integrated.

Figures: residual vibration = peak |w_tip(t) − w_tip*| over [T, T + hold], with w_tip* the
static tip deflection at the goal; tracking error = peak |θ(t) − θ_plan(t)| over [0, T];
final joint error = max_i |θ_i(T) − θ_goal,i|; final tip error = |tip(T) − tip*| (position, m).

The verdict (:func:`assess`, docs/validation.md §V25): the plan predicts rest at the goal at T,
so a replay confirms it when, with ε_θ = min(:data:`JOINT_TOLERANCE`, :data:`JOINT_FRACTION` ×
the largest joint move) and R the reach (sum of the link lengths),

* the final joint error is at most ε_θ;
* the final tip error is at most R ε_θ (the tip error of a joint error ε_θ);
* the residual vibration is at most :data:`VIBRATION_RATIO` × the rigid-arm plan's, replayed the
  same way (a plan that ignores the flexibility), or below :data:`VIBRATION_FLOOR` × R; with no
  rigid baseline, at most R ε_θ;
* the replay ran to its end.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from ..core.errors import FlexarmWarning, PlanInputError, StiffeningNote
from ..core.interrupt import check as check_interrupt
from ..core.options import Integrator
from ..model.exact_beam import ExactArmModel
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
    final_joint_error: float = np.nan


#: final joint error allowed (rad), at most :data:`JOINT_FRACTION` of the largest joint move
JOINT_TOLERANCE = 0.05
#: final joint error allowed, as a fraction of the largest joint move
JOINT_FRACTION = 0.1
#: residual vibration allowed, as a fraction of the rigid-arm plan's
VIBRATION_RATIO = 0.5
#: residual vibration always accepted, as a fraction of the reach (0.1 mm on a 1 m arm)
VIBRATION_FLOOR = 1e-4
#: elements per link of the exact reference (checked against twice as many)
EXACT_ELEMENTS = 4
#: largest relative change of the residual vibration from n to 2n elements accepted as converged
EXACT_CONVERGENCE = 0.05
#: relative tolerance of the exact replay's adaptive Radau IIA
EXACT_RTOL = 1e-6
#: output step of the exact replays (s): the peak of a mode of frequency ω is sampled to
#: (ω dt)²/8 (0.7 % at 120 rad/s)
EXACT_OUTPUT_DT = 2e-3
#: the models a plan can be verified on (``Verification.reference``)
REFERENCES = ("exact", "floating-frame")
_EXACT_CACHE_SIZE = 8
_EXACT_MODELS = {}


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


def exact_model(model, elements=None):
    """The exact reference: :class:`~flexarm_ocp.model.exact_beam.ExactArmModel` of the
    model's arm (kept for the next plan of the same arm, with its compiled functions).

    Parameters
    ----------
    model : FlexibleArmModel or ExactArmModel
        The user's model (its arm).
    elements : int or sequence of int, optional
        Elements per link, default :data:`EXACT_ELEMENTS` each.

    Returns
    -------
    ExactArmModel
    """
    n = tuple([EXACT_ELEMENTS] * len(model.arm.links) if elements is None else
              np.broadcast_to(np.asarray(elements, int), (len(model.arm.links),)).tolist())
    key = (model.arm, n)
    if key not in _EXACT_MODELS:
        if len(_EXACT_MODELS) >= _EXACT_CACHE_SIZE:
            del _EXACT_MODELS[next(iter(_EXACT_MODELS))]
        _EXACT_MODELS[key] = ExactArmModel(model.arm, elements=list(n))
    return _EXACT_MODELS[key]


def reference_converged(coarse, fine, tolerance):
    """Whether the exact replay's residual vibration is converged in the element count.

    Converged when the figures on n and 2n elements differ by at most
    :data:`EXACT_CONVERGENCE` of the finer one, or by at most that fraction of the residual
    vibration allowed (a change that small cannot change the verdict).

    Parameters
    ----------
    coarse, fine : float
        Residual vibration on n and 2n elements (m).
    tolerance : float
        The residual vibration allowed (m).

    Returns
    -------
    bool
    """
    if not (np.isfinite(coarse) and np.isfinite(fine)):
        return False
    return bool(abs(fine - coarse) <= EXACT_CONVERGENCE * max(abs(fine), tolerance))


def check_reference(reference):
    """``Verification.reference`` checked: "exact" or "floating-frame".

    Parameters
    ----------
    reference : str

    Returns
    -------
    str

    Raises
    ------
    PlanInputError
        For another value.
    """
    if reference not in REFERENCES:
        raise PlanInputError(f"reference = {reference!r} is not allowed: give one of "
                             + ", ".join(repr(r) for r in REFERENCES))
    return reference


def tip_gradient(model, q):
    """∂(tip deflection)/∂q at q (the floating-frame model's is constant).

    Parameters
    ----------
    model : FlexibleArmModel or ExactArmModel
    q : ndarray (nq,)

    Returns
    -------
    ndarray (nq,)
    """
    cache = model.cache("verification")
    if "tip gradient" not in cache:
        cache["tip gradient"] = ca.Function("tip_gradient", [model.q], [
            ca.jacobian(model.tip_deflection, model.q)])
    return np.array(cache["tip gradient"](q)).ravel()


def _simulate(*args, **kw):
    """The replay's simulation: on the exact model adaptive Radau IIA (compiled); on the
    floating-frame model fixed-step Rosenbrock; CVODES if that fails."""
    if getattr(args[0], "exact_kinematics", False):
        return _simulate_exact(*args, **kw)
    # fixed-step L-stable Rosenbrock at 1 ms: the stiff finite-element modes are damped
    # numerically instead of resolved, the modes that vibrate visibly (ω h < 0.3) are
    # integrated to better than 1e-4 — 15x faster than CVODES at rtol 1e-6 on 16 elements;
    # if the fixed step fails (large, fast elastic motion), CVODES at rtol 1e-6 decides
    with warnings.catch_warnings():
        # the model-validity warning: the planner gives it once, for the plan
        warnings.simplefilter("ignore", FlexarmWarning)
        res = simulate(*args, solver=Integrator(method="rosenbrock", step_size=1e-3), **kw)
        check_interrupt()
        if not res.success:
            res = simulate(*args, solver=Integrator(method="cvodes", rtol=1e-6, atol=1e-9), **kw)
            check_interrupt()
    return res


def _simulate_exact(*args, **kw):
    """The exact model's replay: adaptive RADAU5 at rtol :data:`EXACT_RTOL`, compiled stage
    residuals (cached per model, the libraries on disk); CVODES at rtol 1e-7 if that fails."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FlexarmWarning)
        res = simulate(*args, solver=Integrator(method="radau5", rtol=EXACT_RTOL), **kw)
        check_interrupt()
        if not res.success:
            res = simulate(*args, solver=Integrator(method="cvodes", rtol=1e-7, atol=1e-10),
                           **kw)
            check_interrupt()
    return res


def _unstable_under_constant_torque(model, q_eq):
    M, K, _ = (np.array(m) for m in model.modal_matrices(q_eq))
    lam = scipy.linalg.eigh(0.5 * (K + K.T), 0.5 * (M + M.T), eigvals_only=True)
    # a negative eigenvalue beyond the rounding of the largest (eigh: about n eps |λ_max|); a
    # fraction 1e-9 of |λ_max| hid the inverted pendulum's −3g/2L on 32 elements (λ_max 1e11)
    return bool(lam[0] < -100.0 * np.finfo(float).eps * max(1.0, abs(lam[-1])))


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
    joint_err = float(np.max(np.abs(theta[kT] - np.asarray(goal, float))))
    ok = bool(sim.success) and (hold_trace is not None or t[-1] >= T + hold - 1e-6)
    return Replay(simulation=sim, residual_vibration=resid if ok else np.inf,
                  tracking_error=tracking, final_tip_error=final_err,
                  hold_mode="locked joints" if lock else "torque", success=ok,
                  message=sim.message, hold_trace=hold_trace, final_joint_error=joint_err)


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
    cphi = tip_gradient(fine, eq_g.q) @ Phi
    t = np.arange(0.0, hold + dt / 2, dt)
    tip = (np.cos(np.outer(t, w)) * eta + np.sin(np.outer(t, w)) * deta / w) @ cphi
    return t, tip



@dataclass
class Verdict:
    """Whether a replay confirms a plan (:func:`assess`).

    Attributes
    ----------
    verified : bool
        Every check of the module docstring passed.
    message : str
        One line: the figures against their tolerances and, on failure, what to change.
    failed : list of str
        The checks that failed: "replay", "joints", "tip", "vibration", "convergence".
    tolerances : dict
        ``joint_rad``, ``tip_m``, ``vibration_m`` (the residual vibration allowed).
    """

    verified: bool
    message: str
    failed: list
    tolerances: dict


def _mm(x):
    return f"{1e3 * x:.3g} mm"


def assess(model, rep, rigid_rep, start, goal, converged=None):
    """Judge a replay against the tolerances of the module docstring.

    Parameters
    ----------
    model : FlexibleArmModel
        The model planned on (its reach and kind of stiffening).
    rep : Replay
        The plan's replay.
    rigid_rep : Replay or None
        The rigid-arm plan's replay (None: no baseline).
    start, goal : ndarray (n_joints,)
        Joint angles (rad).
    converged : bool, optional
        An exact replay: whether its residual vibration is converged in the element count
        (:func:`reference_converged`; False fails the check "convergence").

    Returns
    -------
    Verdict
    """
    move = float(np.max(np.abs(np.asarray(goal, float) - np.asarray(start, float))))
    reach = float(sum(link.length for link in model.arm.links))
    eps = min(JOINT_TOLERANCE, JOINT_FRACTION * move)
    tip_tol = reach * eps
    rigid = None if rigid_rep is None or not rigid_rep.success else rigid_rep.residual_vibration
    vib_tol = tip_tol if rigid is None else max(VIBRATION_RATIO * rigid, VIBRATION_FLOOR * reach)
    tol = {"joint_rad": eps, "tip_m": tip_tol, "vibration_m": vib_tol}
    vib_ref = "" if rigid is None else f", rigid plan {_mm(rigid)}"
    figures = [
        ("joints", rep.final_joint_error <= eps,
         f"final joint error {rep.final_joint_error:.2g} rad (allowed {eps:.2g})"),
        ("tip", rep.final_tip_error <= tip_tol,
         f"tip {rep.final_tip_error:.2g} m from the goal at T (allowed {tip_tol:.2g} m)"),
        ("vibration", rep.residual_vibration <= vib_tol,
         f"residual vibration {_mm(rep.residual_vibration)} where the plan predicts rest "
         f"(allowed {_mm(vib_tol)}{vib_ref})"),
    ]
    if converged is not None:
        figures.append(("convergence", converged, "the exact replay's residual vibration "
                        + ("is" if converged else "is not") + " converged in the element count"))
    failed = [] if rep.success else ["replay"]
    failed += [name for name, ok, _ in figures if not ok]
    if not failed:
        return Verdict(True, "verified by the replay: " + "; ".join(f for _, _, f in figures),
                       [], tol)
    shown = "; ".join(f for name, _, f in figures if name in failed) if rep.success else \
        f"the replay stopped early ({rep.message})"
    return Verdict(False, f"the replay does not confirm the plan: {shown}; "
                   + _advice(model, failed), failed, tol)


def _advice(model, failed):
    """What to change, for the checks that failed."""
    off = model.stiffening == "off"
    drift = bool({"joints", "tip", "replay"} & set(failed))
    tips = ["the stiffened model (the default; drop --no-stiffening)"] if off else []
    # a finer grid resolves (and plans) more modes: it fixed both kinds of failure in practice
    tips.append("more intervals (--intervals)")
    if drift:
        tips.append("more elements per link (--elements)")
    if off or not drift:
        tips.append("a longer duration")
    if drift:
        tips.append("feedback to track the plan (fa.plan_tracker; open-loop torques drift "
                    "where the motion is unstable)")
    return "try " + ", ".join(tips[:-1]) + (" or " if len(tips) > 1 else "") + tips[-1]
