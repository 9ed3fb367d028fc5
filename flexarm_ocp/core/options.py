"""Option objects shared by the entry points (docs/architecture.md §A5, "One vocabulary").

Each is a frozen dataclass: it prints its settings and completes in an IDE.  Its values are
checked by the entry point that uses it, when the call is made (it knows the arm's joint count
and raises its own error class, e.g. ``PlanInputError`` for ``plan``), with the same one-line
messages as the keywords they replace.  ``dataclasses.replace(opts, field=value)`` derives a
variant.

* :class:`Limits` — torque, torque-rate, joint-angle and tip-deflection bounds, one layout for
  ``plan``, ``mpc`` and the CLI: ``angles`` is one (lower, upper) row per joint.
* :class:`Grid` — the collocation grid of ``plan``.
* :class:`FreeTime` — a duration to optimise (``plan(duration=FreeTime())``).
* :class:`Robustness` — a robust plan's uncertainty box and how it is weighed.
* :class:`Verification` — how ``plan`` checks its result by replay.
* :class:`Solver` — iteration limit, warm start and progress of an optimisation
  (``plan``, ``identify``).
* :class:`Integrator` — the ODE integrator of ``simulate``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ModelInputError
from .validation import not_allowed

__all__ = ["Limits", "Grid", "FreeTime", "Robustness", "Verification", "Solver", "Integrator",
           "angle_bounds"]


def angle_bounds(angles, n, error=ModelInputError, what="angle limits"):
    """Lower and upper joint-angle bounds from one (lower, upper) row per joint.

    Parameters
    ----------
    angles : array_like (n, 2) or None
        ``[[lower_1, upper_1], [lower_2, upper_2], ...]`` (rad, ±inf for no bound); for one
        joint also ``(lower, upper)``.  None: no bounds.
    n : int
        Joint count.
    error : type, optional
        The exception class.
    what : str, optional
        The name in the message.

    Returns
    -------
    lower, upper : ndarray (n,)

    Raises
    ------
    error
        On another shape, NaN, or lower >= upper.
    """
    if angles is None:
        return np.full(n, -np.inf), np.full(n, np.inf)
    try:
        lims = np.asarray(angles, dtype=float)
    except (TypeError, ValueError):
        lims = None
    if lims is not None and lims.shape == (2,) and n == 1:
        lims = lims[None, :]
    if lims is None or lims.shape != (n, 2) or np.any(np.isnan(lims)) \
            or np.any(lims[:, 0] >= lims[:, 1]):
        shown = angles if lims is None else lims.tolist()
        raise not_allowed(what, shown, f"give one (lower, upper) row per joint ({n} rows, "
                          "rad), lower < upper", error)
    return lims[:, 0].copy(), lims[:, 1].copy()


@dataclass(frozen=True)
class Limits:
    """Bounds on a motion, shared by ``plan``, ``mpc`` and the command line.

    Parameters
    ----------
    torque : float or array_like, optional
        |τ| ≤ torque (N m), one value or one per joint; None: the arm file's
        ``torque_limit`` (inf where it has none).
    torque_rate : float or array_like, optional
        |τ̇| ≤ torque_rate (N m/s); None: unlimited.
    angles : array_like (n_joints, 2), optional
        One (lower, upper) row per joint (rad); for one joint also ``(lower, upper)``.
    deflection : float or array_like, optional
        Bound on each link's tip deflection from its base tangent (m), one value or one per
        link; ``mpc`` keeps it as a soft constraint.  None: unbounded.
    """

    torque: object = None
    torque_rate: object = None
    angles: object = None
    deflection: object = None


    def angle_bounds(self, n, error=ModelInputError):
        """The angle bounds for ``n`` joints, see :func:`angle_bounds`.

        Parameters
        ----------
        n : int
            Joint count.
        error : type, optional
            The exception class.

        Returns
        -------
        lower, upper : ndarray (n,)
        """
        return angle_bounds(self.angles, n, error)


@dataclass(frozen=True)
class FreeTime:
    """A duration to optimise: minimum time, or the time/effort trade-off of the weights.

    Parameters
    ----------
    guess : float, optional
        First guess of the duration (s); None: from the rigid-arm minimum time.
    """

    guess: float | None = None



@dataclass(frozen=True)
class Grid:
    """The collocation grid of a plan (docs/formulation.md §F8).

    Parameters
    ----------
    intervals : "auto" or int, optional
        "auto" (default): start from 100 equal intervals and refine the mesh where the
        estimated discretisation error exceeds its share of ``tolerance`` (docs/formulation.md
        §F8, Mesh refinement); an int N (2…5000): N equal intervals, no refinement.
    degree : int, optional
        Collocation points per interval (1…9).
    scheme : {"radau", "legendre"}, optional
        Collocation points.
    planning_modes : "auto", "all" or int, optional
        Elastic modes kept in the planning dynamics: by default those the grid resolves.
    tolerance : float, optional
        With ``intervals="auto"``: the bound on each interval's estimated local error, as a
        tip length (m); default 1e-3 of the arm's reach (the vibration such errors leave
        measured at 0.035–0.11 of the largest, docs/validation.md §V44).
    elements : "auto" or None, optional
        "auto" (default): the model's element counts are the minimum, doubled per link until
        the clamped frequencies inside the move's bandwidth (10 cycles per duration) change by
        less than 1e-3 between n and 2n elements; the plan is then solved on (and its result's
        ``model`` is) the same arm with those counts.  None: the model as given.  Robust plans
        and modally reduced models keep the model's.
    """

    intervals: object = "auto"
    degree: int = 3
    scheme: str = "radau"
    planning_modes: object = "auto"
    tolerance: float | None = None
    elements: object = "auto"



@dataclass(frozen=True)
class Robustness:
    """A robust plan: one torque profile for a box of model parameters (formulation §F11).

    Parameters
    ----------
    uncertainty : dict
        ``{parameter path: (low, high)}``, e.g. ``{"payload.mass": (0.0, 0.05),
        "links[0].EI": ("-10%", "+10%")}``.
    samples : int, optional
        Model instances K including the nominal, 2…33 (default max(5, 2^d + 1)).
    measure : {"worst", "mean"}, optional
        The residual energy weighed over the instances.
    residual_tolerance : float, optional
        Bound each instance's residual tip vibration to this amplitude (m) instead of weighing
        it.
    refine : int, optional
        Rounds of instance refinement (0 keeps the first K).
    weight : float, optional
        Weight of the residual-energy term (default 1e4).
    """

    uncertainty: dict = field(default_factory=dict)
    samples: int | None = None
    measure: str = "worst"
    residual_tolerance: float | None = None
    refine: int = 3
    weight: float | None = None



@dataclass(frozen=True)
class Verification:
    """How a plan is checked by replay (docs/validation.md §V25).

    Parameters
    ----------
    replay : bool, optional
        Replay the planned torques on a finer model and judge the plan by the replay.
    baseline : bool, optional
        Also plan the rigid arm for the same move and replay it the same way.
    hold : float, optional
        Seconds of replay after the motion, holding the final torque (at most 600).
    reference : {"exact", "floating-frame"}, optional
        The model the verdict is taken on: ``"exact"`` (default) the geometrically exact
        beam model of the same arm (``ExactArmModel``, its element count checked for
        convergence), the floating-frame replay on twice the elements then a secondary figure;
        ``"floating-frame"`` the floating-frame model on twice the elements alone (the model
        kind planned on, sharing its assumptions).
    """

    replay: bool = True
    baseline: bool = True
    hold: float = 3.0
    reference: str = "exact"



@dataclass(frozen=True)
class Solver:
    """Iteration limit, warm start and progress of an optimisation (``plan``, ``identify``).

    Parameters
    ----------
    max_iter : int, optional
        IPOPT iteration limit; None: the entry point's default (``plan`` 1000, ``identify``
        200).
    warm_start : object, optional
        An earlier result of the same problem to start from (``plan``: a PlanResult of the
        same arm).
    progress : callable, optional
        ``progress(event)`` with one :class:`~flexarm_ocp.core.progress.Progress` per
        stage and solver iteration; an exception it raises stops the solve and propagates.
    """

    max_iter: int | None = None
    warm_start: object = None
    progress: object = None


    def iterations(self, default):
        """The iteration limit, ``default`` when none was set.

        Parameters
        ----------
        default : int

        Returns
        -------
        int
        """
        return default if self.max_iter is None else int(self.max_iter)


@dataclass(frozen=True)
class Integrator:
    """The ODE integrator of ``simulate`` (docs/formulation.md §F9).

    Parameters
    ----------
    method : str, optional
        ``"auto"`` (adaptive Radau IIA on the consistent model, CVODES on the unstiffened
        one) or a name of ``flexarm_ocp.METHODS``.
    rtol, atol : float, optional
        Tolerances of an adaptive method; None: the method's default.
    step_size : float, optional
        Step of a fixed-step method (s).
    compiled : "auto", bool, optional
        Compile the adaptive Radau method's stage residuals to C when a compiler is found.
    max_deflection : float, optional
        Stop (``success = False``) when a link deflects more than this (m); None: 10 link
        lengths.
    """

    method: str = "auto"
    rtol: float | None = None
    atol: float | None = None
    step_size: float | None = None
    compiled: object = "auto"
    max_deflection: float | None = None

