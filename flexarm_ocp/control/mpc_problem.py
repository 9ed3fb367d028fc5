"""The MPC problem shared by :func:`~flexarm_ocp.control.mpc.mpc`, its two engines and
:class:`~flexarm_ocp.control.mpc.MPCController` (docs/formulation.md §F12).

:func:`~flexarm_ocp.control.mpc.mpc` prepares one :class:`MPCProblem` — the prediction model
and its regulator, the limits in the deviation coordinates of the prediction, the soft outputs
and the solver settings — and the controller builds its engine from it
(:class:`~flexarm_ocp.control.mpc_qp.LinearEngine` for ``kind='linear'``,
:class:`~flexarm_ocp.control.mpc_nmpc.RTIEngine` for ``kind='nmpc'``).  Both engines follow
:class:`MPCEngine`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np
import scipy.linalg

from .mpc_qp import zoh

__all__ = ["MPCProblem", "MPCEngine"]


@dataclass(frozen=True, eq=False)
class MPCProblem:
    """One MPC problem: what both engines and the controller read (immutable).

    Deviations are taken about the goal: ζ = [Π (x − x*); δτ_{k−1}] with δτ = τ − τ*, the
    input is the torque increment Δ_k = δτ_k − δτ_{k−1} (docs/formulation.md §F12).

    Parameters
    ----------
    kind : {'linear', 'nmpc'}
        Linear MPC or the real-time iteration.
    horizon : int
        N, predicted samples.
    control_period : float
        T (s).
    design : LQRResult
        Torque-rate-weighted sampled LQR on the prediction model (stage weights ``Q``, ``R``,
        ``torque_rate_tolerance``, terminal weight ``S``, fallback gains).
    prediction_model : FlexibleArmModel
        The model it predicts with.
    x_prediction : ndarray
        The prediction model's goal state.
    x_eq, tau_eq : ndarray
        Goal state of the controlled model and its holding torque τ*.
    projection : ndarray
        Π: controlled-model states → prediction-model states.
    torque_limit : ndarray
        |τ| ≤ torque_limit per joint (N m, inf: none); hard.
    torque_rate : ndarray
        |Δ_k| / T ≤ torque_rate per joint (N m/s, inf: none); hard.
    soft_rows : ndarray (ns, na)
        Soft outputs y = C ζ (deviations about the goal).
    soft_lower, soft_upper, soft_scale : ndarray (ns,)
        Their bounds and the scale a violation is measured in (the bound; 1° for angles).
    soft_penalty : ndarray (ns,)
        L1 penalty per unit of scaled violation.
    solver : str
        QP solver, one of :data:`~flexarm_ocp.control.mpc_qp.SOLVER_NAMES`.
    warm_start : bool, optional
        Start each QP from the last solution or working set.
    max_iter : int, optional
        Iteration cap of the ``'daqp'`` solver per sample.
    deadline : float, optional
        Time budget of one controller call (s); None: the control period.
    integrator : str, optional
        NMPC-RTI prediction integrator, one of
        :data:`~flexarm_ocp.control.mpc_intervals.INTEGRATORS`.
    reference : callable, optional
        ``reference(t, N)`` of a tracked plan (:func:`~flexarm_ocp.control.mpc_support.plan_reference`).
    estimator : SampledLQGController, optional
        The Kalman filter that estimates the state from measurements.
    spillover_radius : float, optional
        Spectral radius of the unconstrained law on the controlled model's sampled
        linearization.
    """

    kind: str
    horizon: int
    control_period: float
    design: object = field(repr=False)
    prediction_model: object = field(repr=False)
    x_prediction: np.ndarray = field(repr=False)
    x_eq: np.ndarray = field(repr=False)
    tau_eq: np.ndarray = field(repr=False)
    projection: np.ndarray = field(repr=False)
    torque_limit: np.ndarray
    torque_rate: np.ndarray
    soft_rows: np.ndarray = field(repr=False)
    soft_lower: np.ndarray
    soft_upper: np.ndarray
    soft_scale: np.ndarray = field(repr=False)
    soft_penalty: np.ndarray = field(repr=False)
    solver: str = "daqp"
    warm_start: bool = True
    max_iter: int = 500
    deadline: float | None = None
    integrator: str = "auto"
    reference: Callable | None = field(default=None, repr=False)
    estimator: object = field(default=None, repr=False)
    spillover_radius: float = float("nan")

    @property
    def n_joints(self):
        """int: inputs nu."""
        return int(np.asarray(self.tau_eq).size)

    @property
    def n_soft(self):
        """int: soft outputs ns."""
        return int(np.asarray(self.soft_rows).shape[0])

    @property
    def torque_bounds(self):
        """(lower, upper) of δτ = τ − τ* (N m) from the torque limit."""
        lim = np.asarray(self.torque_limit, dtype=float)
        return -lim - self.tau_eq, lim - self.tau_eq

    @property
    def has_torque_bounds(self):
        """bool: whether any torque bound is finite (then the QP has torque rows)."""
        lo, hi = self.torque_bounds
        return bool(np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)))

    def scaled_soft(self):
        """Soft outputs and bounds divided by their scales (the slacks' units).

        Returns
        -------
        C, lower, upper : ndarray
        """
        C, s = np.asarray(self.soft_rows), np.asarray(self.soft_scale)
        return (C / s[:, None] if C.size else C), self.soft_lower / s, self.soft_upper / s

    def augmented(self):
        """The torque-rate-augmented ZOH prediction and its stage weights.

        Returns
        -------
        Phi, Gam : ndarray
            ζ_{k+1} = Phi ζ_k + Gam Δ_k.
        Qa, Rd : ndarray
            Stage weights ζᵀ Qa ζ + Δᵀ Rd Δ (the sampled LQR cost).
        """
        d, T, nu = self.design, self.control_period, self.n_joints
        Ad, Bd = zoh(np.asarray(d.sys.A), np.asarray(d.sys.B), T)
        nx = Ad.shape[0]
        Phi = np.block([[Ad, Bd], [np.zeros((nu, nx)), np.eye(nu)]])
        Gam = np.vstack([Bd, np.eye(nu)])
        Qa = scipy.linalg.block_diag(d.Q * T, d.R * T)
        Rd = np.diag(1.0 / d.torque_rate_tolerance**2) / T
        return Phi, Gam, Qa, Rd


class MPCEngine(Protocol):
    """What :class:`~flexarm_ocp.control.mpc.MPCController` needs of an engine.

    An engine is built from an :class:`MPCProblem` (``Engine(problem)``) and keeps the
    solver's state between samples.

    Attributes
    ----------
    problem : MPCProblem
        The problem it was built from.
    solve_times : list of float
        Wall time of each solve since the last reset (s).
    """

    problem: MPCProblem
    solve_times: list

    def reset(self):
        """Forget the warm start and the timings."""

    def step(self, t, dx, prev, time_left=None):
        """One sample.

        Parameters
        ----------
        t : float
            Sample time (s).
        dx : ndarray
            Prediction-model state minus its goal.
        prev : ndarray
            δτ held over the last period.
        time_left : float, optional
            Seconds the QP solver may take.

        Returns
        -------
        delta : ndarray (N, nu)
            The planned torque increments; the first is applied.
        ok : bool
            Whether the solver succeeded.
        slack : float
            Largest scaled slack.
        """
