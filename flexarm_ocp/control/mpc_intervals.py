"""The prediction intervals of the real-time iteration (docs/formulation.md §F12): for the N
guesses (x̄_k, τ̄_k) of a sample, the end states F(x̄_k, τ̄_k) of one control period and the
sensitivities A_k = ∂F/∂x, B_k = ∂F/∂τ of the QP.

Two integrators, the same interface (inputs ``xin``, ``uin``; outputs ``xn``, ``A``, ``B``,
all preallocated (N, ·) arrays):

* :class:`RK4Intervals`: ``substeps`` RK4 steps per period (ω_max h ≤ 1 for the fastest
  mode) and their exact Jacobians at every interval, one compiled CasADi call;
* :class:`ExponentialIntervals`: the second-order exponential integrator ETD2RK with the
  linear part L = ∂f/∂x at the first guess (the sample's predicted state),

      k1 = f(x̄, τ̄),  a = x̄ + Ψ1 k1,  k2 = f(a, τ̄),  F = a + Ψ2/h (k2 − k1 − L (a − x̄)),

  (Ψ1 = h φ1(hL), Ψ2 = h² φ2(hL), :func:`~flexarm_ocp.numerics.exponential.phi_functions`;
  Cox & Matthews, J. Comput. Phys. 176, 2002), exact for linear dynamics whatever the mode
  frequencies, two evaluations of f per interval; the sensitivities are those of the
  linearization at the sample's state, held over the horizon (A_k = e^{hL}, B_k = Ψ1 ∂f/∂τ),
  so the QP's derivatives are inexact away from that state while its defects, and so the
  iteration's fixed point, are the nonlinear prediction's.

:func:`choose_integrator` takes RK4 where its cost fits a quarter of the period and the
exponential integrator otherwise (a 7-mode seed arm: 140 M instructions per sample against
0.65 M).
"""
from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np
import scipy.linalg

from ..numerics.compiling import CompilerError, compile_function, compiler
from ..numerics.exponential import phi_functions

__all__ = ["INTEGRATORS", "ExponentialIntervals", "RK4Intervals", "choose_integrator",
           "interval_function"]

#: the prediction integrators of the real-time iteration ('auto' chooses between them)
INTEGRATORS = ("auto", "rk4", "exponential")
#: compiled CasADi instructions per second assumed by the choice (measured 0.7–1.2 ns each
#: on the 2-core benchmark machine)
INSTRUCTIONS_PER_S = 1e9


def _symbols(model):
    """SX symbols of (x, τ) for ``model.forward_dynamics``, MX for a function that needs it."""
    f = model.forward_dynamics
    try:
        x, u = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.n_joints)
        f(x, u)
    except (RuntimeError, NotImplementedError, TypeError):   # an MX model function
        x, u = ca.MX.sym("x", model.nx), ca.MX.sym("u", model.n_joints)
    return x, u


def interval_function(model, period, substeps):
    """(x, τ) -> (x⁺, ∂x⁺/∂x, ∂x⁺/∂τ) of ``substeps`` RK4 steps over one period.

    Parameters
    ----------
    model : FlexibleArmModel
        The prediction model.
    period : float
        Interval length (s).
    substeps : int
        RK4 steps per interval.

    Returns
    -------
    casadi.Function
    """
    f = model.forward_dynamics
    x, u = _symbols(model)
    h = period / substeps
    y = x
    for _ in range(substeps):
        k1 = f(y, u)
        k2 = f(y + 0.5 * h * k1, u)
        k3 = f(y + 0.5 * h * k2, u)
        k4 = f(y + h * k3, u)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rk4_interval", [x, u], [y, ca.jacobian(y, x), ca.jacobian(y, u)])


def _compiled(F):
    """``F`` compiled to C (cached on disk) when a compiler is found: several times faster
    than CasADi's virtual machine."""
    if compiler() is not None:
        try:
            return compile_function(F, jacobian=False)
        except CompilerError:
            pass
    return F


def _bound(F, arrays):
    """A no-argument call of ``F`` reading and writing the given C-contiguous arrays
    (``casadi.Function.buffer``: no conversion per call), inputs first."""
    buf, evaluate = F.buffer()
    for k, a in enumerate(arrays[:F.n_in()]):
        buf.set_arg(k, memoryview(a.reshape(-1)))
    for k, a in enumerate(arrays[F.n_in():]):
        buf.set_res(k, memoryview(a.reshape(-1)))
    return buf, evaluate


class _Intervals:
    """The preallocated inputs and outputs."""

    def __init__(self, model, period, N):
        nx, nu = model.nx, model.n_joints
        self.model, self.T, self.N = model, float(period), N
        self.xin, self.uin = np.zeros((N, nx)), np.zeros((N, nu))
        self.xn = np.zeros((N, nx))


class RK4Intervals(_Intervals):
    """RK4 end states and their exact Jacobians at every interval.

    Parameters
    ----------
    model : FlexibleArmModel
        The prediction model.
    period : float
        Interval length (s).
    N : int
        Number of intervals.
    substeps : int
        RK4 steps per interval.

    Attributes
    ----------
    xin, uin : ndarray (N, nx), (N, nu)
        The guesses, written by the caller.
    xn : ndarray (N, nx)
        End states.
    A, B : ndarray (N, nx, nx), (N, nx, nu)
        Sensitivities (views of CasADi's column-major results).
    """

    name = "rk4"
    #: new sensitivities at every call
    changed = True

    def __init__(self, model, period, N, substeps):
        super().__init__(model, period, N)
        nx, nu = model.nx, model.n_joints
        self.substeps = int(substeps)
        F = interval_function(model, period, substeps).map(N)
        ins = F.mx_in()
        F = _compiled(ca.Function("rti_intervals", ins, [ca.densify(o) for o in F.call(ins)]))
        self._At, self._Bt = np.zeros((N, nx, nx)), np.zeros((N, nu, nx))
        self._buf, self._eval = _bound(F, [self.xin, self.uin, self.xn, self._At, self._Bt])
        self.A, self.B = self._At.transpose(0, 2, 1), self._Bt.transpose(0, 2, 1)

    def __call__(self):
        """Evaluate at the guesses in ``xin``, ``uin``."""
        self._eval()


class ExponentialIntervals(_Intervals):
    """ETD2RK end states with the linearization at the first guess (module docstring).

    Parameters
    ----------
    model : FlexibleArmModel
        The prediction model.
    period : float
        Interval length (s).
    N : int
        Number of intervals.

    Attributes
    ----------
    xin, uin, xn, A, B
        As :class:`RK4Intervals` (A and B the same at every interval).
    changed : bool
        Whether the last call took a new linearization (A, B changed): it is held over the
        samples while it moves less than :attr:`HOLD_TOLERANCE` (a multi-level iteration:
        the sensitivities are an approximation already; the end states always use it
        consistently, so their second order is kept).
    refreshes : int
        Linearizations taken so far.
    """

    name = "exponential"
    substeps = 1
    #: the linearization is held while it moves less than this: ‖T D⁻¹(L − L_held)D‖₁ (D the
    #: balancing of L_held, in which ‖T L‖₁ is about 12 on the seed arm) and the largest
    #: change of ∂f/∂τ relative to its largest entry
    HOLD_TOLERANCE = 1e-3

    def __init__(self, model, period, N):
        super().__init__(model, period, N)
        nx, nu = model.nx, model.n_joints
        x, u = _symbols(model)
        y = model.forward_dynamics(x, u)
        f = _compiled(ca.Function("rti_rate", [x, u], [y]).map(N))
        jac = _compiled(ca.Function("rti_jacobian", [x, u], [ca.densify(ca.jacobian(y, x)),
                                                             ca.densify(ca.jacobian(y, u))]))
        self._k1, self._k2, self._a = np.zeros((N, nx)), np.zeros((N, nx)), np.zeros((N, nx))
        self._x0, self._u0 = np.zeros(nx), np.zeros(nu)
        self._Lt, self._Jut = np.zeros((nx, nx)), np.zeros((nu, nx))   # column-major results
        self._bufs = [_bound(f, [self.xin, self.uin, self._k1]),
                      _bound(f, [self._a, self.uin, self._k2]),
                      _bound(jac, [self._x0, self._u0, self._Lt, self._Jut])]
        self.A, self.B = np.zeros((N, nx, nx)), np.zeros((N, nx, nu))
        self._held = None                # (L, ∂f/∂τ, balancing, Ψ1ᵀ, Ψ2ᵀ/T)
        self.changed, self.refreshes = True, 0

    def _moved(self, L, Ju):
        """Whether (L, ∂f/∂τ) moved beyond :attr:`HOLD_TOLERANCE` from the held ones."""
        if self._held is None:
            return True
        L0, Ju0, d = self._held[:3]
        dL = np.abs(L - L0) * (d[None, :] / d[:, None])
        if self.T * dL.sum(axis=0).max() > self.HOLD_TOLERANCE:
            return True
        return np.abs(Ju - Ju0).max() > self.HOLD_TOLERANCE * np.abs(Ju0).max()

    def __call__(self):
        """Evaluate at the guesses in ``xin``, ``uin``."""
        (_, rate1), (_, rate2), (_, jacobian) = self._bufs
        self._x0[:] = self.xin[0]
        self._u0[:] = self.uin[0]
        jacobian()
        L, Ju = self._Lt.T, self._Jut.T
        self.changed = self._moved(L, Ju)
        if self.changed:
            _, (d, _) = scipy.linalg.matrix_balance(L, permute=False, separate=True)
            E, P1, P2 = phi_functions(L, self.T, balancing=d)
            self._held = (L.copy(), Ju.copy(), d, P1.T.copy(), P2.T / self.T)
            self.A[:] = E
            self.B[:] = P1 @ Ju
            self.refreshes += 1
        L, P1t, P2t = self._held[0], self._held[3], self._held[4]
        rate1()
        np.add(self.xin, self._k1 @ P1t, out=self._a)
        rate2()
        d = self._k2 - self._k1 - (self._a - self.xin) @ L.T
        np.add(self._a, d @ P2t, out=self.xn)


def _rate_seconds(model, N):
    """Seconds of one evaluation of the model's vector field: an SX function's instruction
    count at :data:`INSTRUCTIONS_PER_S` (it is compiled), an MX one's (a numeric mass-matrix
    factorization inside) timed on N evaluations in CasADi's virtual machine."""
    x, u = _symbols(model)
    f = ca.Function("f", [x, u], [model.forward_dynamics(x, u)])
    if isinstance(x, ca.SX):
        return f.n_instructions() / INSTRUCTIONS_PER_S
    fm = f.map(N)
    X, U = np.zeros((model.nx, N)), np.zeros((model.n_joints, N))
    fm(X, U)
    t0 = time.perf_counter()
    fm(X, U)
    return (time.perf_counter() - t0) / N


def rk4_substeps(w_max, period):
    """RK4 steps per period for ω_max h ≤ 1.

    Parameters
    ----------
    w_max : float
        Fastest eigenvalue magnitude of the prediction model (rad/s).
    period : float
        Control period (s).

    Returns
    -------
    int
    """
    return max(1, math.ceil(w_max * period))


def choose_integrator(model, period, N, w_max, integrator="auto"):
    """The prediction intervals of a real-time iteration.

    Parameters
    ----------
    model : FlexibleArmModel
        The prediction model.
    period : float
        Control period (s).
    N : int
        Horizon.
    w_max : float
        Fastest eigenvalue magnitude of its linearization (rad/s).
    integrator : {'auto', 'rk4', 'exponential'}
        'auto': RK4 with exact sensitivities when its estimated cost — N intervals ×
        substeps × 4 stages × (1 + nx + nu) forward directions × one evaluation of f —
        fits a quarter of the period, else the exponential integrator.

    Returns
    -------
    RK4Intervals or ExponentialIntervals
    """
    substeps = rk4_substeps(w_max, period)
    if integrator == "auto":
        cost = N * substeps * 4 * (1 + model.nx + model.n_joints) * _rate_seconds(model, N)
        integrator = "rk4" if cost <= 0.25 * period else "exponential"
    if integrator == "rk4":
        return RK4Intervals(model, period, N, substeps)
    return ExponentialIntervals(model, period, N)
