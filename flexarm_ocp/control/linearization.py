"""Exact linearization of the nonlinear arm model about an operating point, to python-control.

About an operating point (x*, τ*) the nonlinear model ẋ = F(x, τ) of
:attr:`FlexibleArmModel.forward_dynamics` is replaced by

    δẋ = A δx + B δτ,    A = ∂F/∂x (x*, τ*),  B = ∂F/∂τ (x*, τ*),    δy = C δx,

with A, B the exact Jacobians from CasADi's automatic differentiation (no finite differences;
F solves M(q) a = B τ − f numerically and AD goes through that solve).  C holds the
Jacobians of the chosen outputs h(x) (:data:`OUTPUTS`).

Root strain convention: a strain gauge at distance c (``gauge_offset``) from the neutral axis,
on the +y side of link i at its root, reads ε_i = −c w_i''(0): positive curvature (bending
towards +y) compresses that side.  w''(0) comes from the Hermite shape functions of the link's
first element, w''(0) = φ₃''(0) w₂ + φ₄''(0) w'₂ = 6/l² w₂ − 2/l w'₂ (the root node is clamped),
mapped through the link's basis for modally reduced models.

The regulator and estimator designs built on this live in :mod:`flexarm_ocp.control.design`.
"""
from __future__ import annotations

import casadi as ca
import control as ct
import numpy as np
import scipy.linalg

from ..core.errors import ModelInputError
from ..core.validation import vector
from ..model.fem import shape_functions
from ..model.modes import Equilibrium, check_mass_matrix

#: output kinds accepted by :func:`linearize` (and as LQG measurements)
OUTPUTS = ("angles", "tip", "tip_deflection", "root_strain", "root_curvature", "state")

#: default measurement-noise standard deviations per output kind (units of the output):
#: a 12-bit-class encoder, a strain-gauge bridge of ~1 µε noise, ...
DEFAULT_NOISE = {"angles": 1e-3, "tip": 1e-3, "tip_deflection": 1e-4, "root_strain": 1e-6,
                 "root_curvature": 1e-3, "state": 1e-4}

DEFAULT_GAUGE_OFFSET = 1e-3  # m, half the thickness of a 2 mm strip


# ------------------------------------------------------------------ equilibrium, point
def equilibrium(model, angles=None):
    """Static equilibrium under gravity at given joint angles.

    Parameters
    ----------
    model : FlexibleArmModel
        Full or modally reduced model.
    angles : float or array_like, optional
        Joint angles (rad), one per joint; zeros by default.

    Returns
    -------
    Equilibrium
        ``angles``, ``q`` (with the elastic coordinates balancing gravity), ``x = [q; 0]`` and
        the holding torques ``tau``.
    """
    return model.static_equilibrium(angles)


def operating_point(model, x_eq=None, tau_eq=None):
    """Resolve an operating point given in any of the accepted forms.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    x_eq : None, Equilibrium or array_like, optional
        None: static equilibrium at zero angles.  An :class:`Equilibrium`.  ``n_joints``
        values: joint angles of a static equilibrium.  ``nx`` values: a state.
    tau_eq : array_like, optional
        Torques; by default the equilibrium's holding torques (for a bare state, the joint
        rows of ∂V/∂q, which hold the arm if the state is a static one).

    Returns
    -------
    x, tau : ndarray
        State (nx,) and torque (n_joints,).
    """
    nu = model.n_joints
    if x_eq is None or isinstance(x_eq, Equilibrium):
        eq = equilibrium(model) if x_eq is None else x_eq
        x, tau = np.asarray(eq.x, float).copy(), np.asarray(eq.tau, float).copy()
    else:
        v = vector(x_eq, np.size(x_eq), "x_eq")
        if v.size == nu:
            eq = equilibrium(model, v)
            x, tau = eq.x.copy(), eq.tau.copy()
        elif v.size == model.nx:
            x = v
            grad = np.array(model.potential_gradient(x[:model.nq])).ravel()
            tau = grad[model.joint_indices]
        else:
            raise ModelInputError(f"x_eq has {v.size} values: give {nu} joint angles, the "
                                  f"full state of {model.nx} values or an Equilibrium")
    if tau_eq is not None:
        tau = vector(tau_eq, nu, "tau_eq")
    return x, tau


# --------------------------------------------------------------------------- outputs
def _root_curvature_rows(model):
    """(n_links, nq): w_i''(0) = row_i · q, from element 0's shape functions and the basis."""
    C = np.zeros((model.n_joints, model.nq))
    for i, (lm, sl) in enumerate(zip(model.links, model.elastic_slices)):
        l = lm.length / lm.n_elements
        _, _, dd = shape_functions(0.0, l)
        C[i, sl] = dd[0, 2:4] @ np.asarray(lm.basis)[0:2, :]  # nodal (w_2, w'_2) rows
    return C


def _output_expressions(model, outputs, gauge_offset):
    """SX expressions h(x) of the requested outputs and their names."""
    if isinstance(outputs, str):
        outputs = (outputs,)
    outputs = tuple(outputs)
    if not outputs:
        raise ModelInputError("outputs is empty: choose from " + ", ".join(OUTPUTS))
    for o in outputs:
        if o not in OUTPUTS:
            raise ModelInputError(f"output {o!r} is not allowed: choose from "
                                  + ", ".join(OUTPUTS))
    if len(set(outputs)) != len(outputs):
        raise ModelInputError(f"outputs {list(outputs)} repeat an output kind")
    x, q = model.x, model.q
    n = model.n_joints
    pos, _, defl, _ = model.tip(x)
    exprs, names, kinds = [], [], []
    for o in outputs:
        if o == "angles":
            e = q[model.joint_indices.tolist()]
            nm = [f"theta{i}" for i in range(1, n + 1)]
        elif o == "tip":
            e, nm = pos, ["tip_x", "tip_y"]
        elif o == "tip_deflection":
            e, nm = defl, ["tip_deflection"]
        elif o in ("root_strain", "root_curvature"):
            kappa = ca.mtimes(ca.DM(_root_curvature_rows(model)), q)
            if o == "root_strain":
                c = float(gauge_offset)
                if not np.isfinite(c) or c <= 0:
                    raise ModelInputError(f"gauge_offset = {gauge_offset!r} is not allowed: "
                                          "must be a finite distance > 0 (m)")
                e, nm = -c * kappa, [f"strain{i}" for i in range(1, n + 1)]
            else:
                e, nm = kappa, [f"curvature{i}" for i in range(1, n + 1)]
        else:  # "state"
            e, nm = x, [f"y_{s}" for s in model.state_names]
        exprs.append(e)
        names += nm
        kinds += [o] * len(nm)
    return ca.vertcat(*exprs), names, kinds


def output_function(model, outputs=("angles",), gauge_offset=DEFAULT_GAUGE_OFFSET):
    """The nonlinear outputs y = h(x) and their Jacobian as a CasADi Function.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    outputs : sequence of str, optional
        Output kinds from :data:`OUTPUTS`.
    gauge_offset : float, optional
        Strain-gauge distance from the neutral axis (m), for ``root_strain``.

    Returns
    -------
    function : casadi.Function
        x -> (y, ∂y/∂x).
    names : list of str
        One name per output channel.
    kinds : list of str
        The output kind of each channel.
    """
    h, names, kinds = _output_expressions(model, outputs, gauge_offset)
    fn = ca.Function("outputs", [model.x], [h, ca.jacobian(h, model.x)], ["x"], ["y", "C"])
    return fn, names, kinds


# ----------------------------------------------------------------------- linearize
def jacobians(model, x, tau):
    """Exact A = ∂F/∂x and B = ∂F/∂τ of the forward dynamics at (x, τ).

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    x : array_like (nx,)
        State.
    tau : array_like (n_joints,)
        Torque.

    Returns
    -------
    A : ndarray (nx, nx)
    B : ndarray (nx, n_joints)
    """
    c = model.cache("control")
    if "jac" not in c:
        # forward_dynamics is an MX Function (numeric LDL solve inside): differentiate it in MX
        xm, um = ca.MX.sym("x", model.nx), ca.MX.sym("tau", model.n_joints)
        f = model.forward_dynamics(xm, um)
        c["jac"] = ca.Function("linearization", [xm, um],
                               [ca.jacobian(f, xm), ca.jacobian(f, um)], ["x", "tau"],
                               ["A", "B"])
    A, B = c["jac"](vector(x, model.nx, "x"), vector(tau, model.n_joints, "tau"))
    return np.array(A), np.array(B)


def linearize(model, x_eq=None, tau_eq=None, outputs=("angles",),
              gauge_offset=DEFAULT_GAUGE_OFFSET, name=None):
    """Linearize the nonlinear model exactly (automatic differentiation) about a point.

    Parameters
    ----------
    model : FlexibleArmModel
        Full or modally reduced model.
    x_eq : None, Equilibrium or array_like, optional
        Operating point (see :func:`operating_point`); default the static equilibrium at zero
        joint angles, with its holding torque.
    tau_eq : array_like, optional
        Operating torque; default the holding torque.
    outputs : sequence of str, optional
        Output kinds, in order, from :data:`OUTPUTS`: ``"angles"`` (θ_i, named ``theta1``…),
        ``"tip"`` (``tip_x``, ``tip_y``, world frame), ``"tip_deflection"`` (elastic, in the
        last link's frame), ``"root_strain"`` (``strain1``…, ε = −c w''(0)),
        ``"root_curvature"`` (``curvature1``…, w''(0) in 1/m) and ``"state"`` (``y_theta1``…).
    gauge_offset : float, optional
        c of the root-strain convention (m), default 1 mm.
    name : str, optional
        System name.

    Returns
    -------
    control.StateSpace
        Deviation model δẋ = A δx + B δτ, δy = C δx about (x*, τ*), with states
        ``model.state_names`` and inputs ``model.input_names``.  The operating point is kept
        as ``sys.x_eq``, ``sys.tau_eq`` and ``sys.y_eq`` (attributes added to the object).
    """
    x, tau = operating_point(model, x_eq, tau_eq)
    A, B = jacobians(model, x, tau)
    fn, names, _ = output_function(model, outputs, gauge_offset)
    y, C = (np.array(v) for v in fn(x))
    sys = ct.ss(A, B, C, np.zeros((C.shape[0], model.n_joints)),
                states=list(model.state_names), inputs=list(model.input_names),
                outputs=names, name=name or f"{model.arm.name}_linear")
    sys.x_eq, sys.tau_eq, sys.y_eq = x, tau, y.ravel()
    return sys


def pole_table(poles):
    """Natural frequency and damping ratio of each pole.

    Parameters
    ----------
    poles : array_like of complex
        Continuous-time poles.

    Returns
    -------
    wn : ndarray
        |p| (rad/s).
    zeta : ndarray
        −Re(p)/|p| (1 for a pole at 0 by convention).
    """
    p = np.asarray(poles, dtype=complex)
    wn = np.abs(p)
    zeta = np.where(wn > 0, -p.real / np.where(wn > 0, wn, 1.0), 1.0)
    return wn, zeta


def sorted_poles(p):
    """Poles sorted by magnitude, then by imaginary part.

    Parameters
    ----------
    p : array_like
        Poles (complex).

    Returns
    -------
    ndarray of complex
    """
    p = np.asarray(p, dtype=complex)
    return p[np.lexsort((p.imag, np.abs(p)))]


# ------------------------------------------------------- helpers for the designs
def _mass(model, q):
    """M(q), symmetrized against round-off."""
    M = model.mass_at(q)
    return 0.5 * (M + M.T)


def _mass_and_stiffness(model, A, x):
    """M at the operating state and K = −M ∂q̈/∂q from A = [[0, I], [−M⁻¹K, −M⁻¹D]]."""
    nq = model.nq
    M = _mass(model, np.asarray(x, dtype=float)[:nq])
    return M, -M @ A[nq:, :nq]


def rigid_joint_inertia(model, angles):
    """Inertia about each joint of the straight (undeformed) arm, outboard joints locked.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    angles : array_like
        Joint angles (rad).

    Returns
    -------
    ndarray (n_joints,)
        Diagonal joint entries of M(q) at zero elastic deflection (kg m²).
    """
    return np.diag(_mass(model, model.angles_to_q(angles)))[model.joint_indices]


def modal_basis(model, A, x):
    """Similarity transform x = T z to scaled modal coordinates, for well-conditioned Riccati
    equations.

    With M the mass matrix and K = −M ∂q̈/∂q the stiffness of the linearization at x,
    K Φ = M Φ Ω² (mass-normalised Φ); T = blockdiag(Φ / max(ω, 1), Φ), so modal displacements
    are scaled to the size of modal velocities.  In these coordinates the undamped FE modes
    are decoupled and of similar size, and the Riccati solvers converge where they fail in the
    raw coordinates (millimetre deflections next to radians, ω from 1 to 10⁴ rad/s).

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    A : ndarray (nx, nx)
        State matrix of the linearization.
    x : ndarray (nx,)
        Operating state.

    Returns
    -------
    ndarray (nx, nx)
        T.
    """
    M, K = _mass_and_stiffness(model, A, x)
    check_mass_matrix(model, M)
    lam, phi = scipy.linalg.eigh(0.5 * (K + K.T), M)
    scale = np.maximum(np.sqrt(np.abs(lam)), 1.0)
    return scipy.linalg.block_diag(phi / scale, phi)


#: a sampled design warns below this many samples per period of its fastest controlled mode
SAMPLES_PER_PERIOD = 5


def controlled_mode_frequency(model, A, x):
    """The fastest vibration mode a regulator designed here is meant to act on (Hz).

    The default weights (:func:`~flexarm_ocp.control.weights.bryson_weights`: joint angles,
    tip deflection, vibration energy) act on the joint motion and on the first vibration mode
    of each link, so this is the ``n_joints``-th lowest natural frequency of the linearization
    at x, joint modes (the ``n_joints`` eigenvalues nearest zero) excluded.  The higher finite
    element modes are not counted: the regulator barely moves them, and a fine mesh's highest
    modes lie above any practical sampling rate.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    A : ndarray (nx, nx)
        State matrix of the linearization.
    x : ndarray (nx,)
        Operating state.

    Returns
    -------
    float
        Frequency in Hz (0 if the model has no vibration mode).
    """
    M, K = _mass_and_stiffness(model, A, x)
    try:
        lam = scipy.linalg.eigh(0.5 * (K + K.T), M, eigvals_only=True)
    except (np.linalg.LinAlgError, ValueError):
        return 0.0
    w = np.sort(np.sqrt(np.abs(lam[np.argsort(np.abs(lam))[model.n_joints:]])))
    return float(w[min(model.n_joints, w.size) - 1]) / (2 * np.pi) if w.size else 0.0


def sampling_warning(model, A, x, period):
    """One line when ``period`` gives fewer than :data:`SAMPLES_PER_PERIOD` samples per period
    of :func:`controlled_mode_frequency` (else ``""``).

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    A : ndarray (nx, nx)
        State matrix of the linearization.
    x : ndarray (nx,)
        Operating state.
    period : float or None
        Sampling period (s); None (continuous) gives ``""``.

    Returns
    -------
    str
    """
    if period is None:
        return ""
    f = controlled_mode_frequency(model, A, x)
    if f <= 0 or period * f * SAMPLES_PER_PERIOD <= 1:
        return ""
    return (f"control_period = {period:g} s gives {1 / (period * f):.3g} samples per period "
            f"of the fastest mode the regulator acts on ({f:.4g} Hz, the first vibration mode"
            f"{' of each link' if model.n_joints > 1 else ''}): a sampled regulator needs at "
            f"least {SAMPLES_PER_PERIOD} to act on it reliably (control_period <= "
            f"{1 / (SAMPLES_PER_PERIOD * f):.3g} s)")
