"""``PlanResult``: the planned trajectory, its solver statistics and its verification."""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from ..io.files import atomic_path
from ..io.trajectory_csv import write_trajectory_csv
from ..model.lagrangian import FlexibleArmModel
from ..model.validity import nodal_deflection_rows
from .grid import collocation_matrices
from .plots import plot_plan
from .request import Request
from .sampling import plan_state
from .solve import Outcome, failure_message
from .verify import Replay


def peak_tip_deflection(model, x):
    """Each link's largest tip deflection from its base tangent over the samples x (m).

    Parameters
    ----------
    model : FlexibleArmModel
        The model of the states.
    x : ndarray (K, nx)
        States.

    Returns
    -------
    ndarray (n_links,)
    """
    q = np.atleast_2d(x)[:, :model.nq]
    return np.array([np.max(np.abs(q @ D[-1]), initial=0.0) if D.shape[0] else 0.0
                     for D in nodal_deflection_rows(model)])


def _convergence(check):
    """``reference_convergence`` as JSON (None where not finite)."""
    return None if check is None else {"elements": check["elements"], "converged": bool(check["converged"]),
            "residual_vibration_m": [float(v) if np.isfinite(v) else None
                                     for v in check["residual_vibration_m"]]}


@dataclass(eq=False, repr=False, frozen=True)   # identity comparison; __repr__ below
class PlanResult:
    """A planned rest-to-rest motion (immutable: built once by the planner).

    Attributes
    ----------
    success : bool
        The plan can be used: IPOPT converged and the replay on the verification model
        confirms it (``verified``), or IPOPT converged and no verification was asked for
        (``verified`` None).
    kind : str
        ``"plan"`` for :func:`~flexarm_ocp.planning.plan`; a profile move's kind otherwise
        (e.g. ``"zvd-shaped"``, :meth:`from_profile`).
    status : str
        IPOPT's return status (a profile move: its kind).
    message : str
        One line: what happened, and on failure the likely cause and what to change.
    converged : bool
        IPOPT converged to a point satisfying the constraints (of the planning model).
    verified : bool or None
        The replay confirms the plan within the tolerances of :mod:`.verify` (None: not
        replayed, ``verify=False`` or no convergence).
    verification_message : str
        The replay's figures against those tolerances ("" when not replayed).
    verification_tolerances : dict
        ``joint_rad``, ``tip_m``, ``vibration_m`` of the verdict (empty when not replayed).
    outcome : str
        "success" (converged and verified), "converged" (not replayed),
        "verification_failed" or "solver_failed"; the ``status`` of ``flexarm plan --json``.
    iterations : int
    build_time, solve_time : float
        Seconds to build the NLP (including the IPOPT set-up) and to solve it.
    total_time : float
        Seconds of the whole :func:`~flexarm_ocp.planning.plan` call (with verification).
    objective : float
    max_violation : float
        Largest constraint violation at the returned point.
    duration : float
        T (s).
    t : ndarray (K,)
        Time grid: interval boundaries and collocation points.
    x : ndarray (K, nx)
        States in the user's model coordinates.
    tau : ndarray (K, n_joints)
        Torques (N m) — continuous and piecewise linear between interval boundaries.
    t_knots, tau_knots : ndarray
        Interval boundaries and the torque there (exact description of the torque).
    model : FlexibleArmModel
        The user's model.
    request : Request
        The validated request (goal, start, limits, grid, weights).
    weights : dict
        The objective weights used.
    replay_hold : float
        Seconds of replay after the motion.
    constrained_coordinates : list of int
        Planning coordinates whose terminal rest is constrained (the resolved modes).
    rigid_min_time : float or None
        Minimum time of the rigid arm for the same torque limits (a bound, s).
    shortest_found : float or None
        After a fixed duration that did not converge: the shortest duration the continuation
        converged at (s; :mod:`.continuation`), else None.
    residual_vibration, rigid_residual_vibration : float or None
        Peak |tip deflection − static| over [T, T + hold] when the plan, and the rigid arm's
        plan, are replayed on the verification model (m): by default the geometrically exact
        model (``verification_reference``).
    tracking_error, final_tip_error : float or None
        Replay joint-angle error (rad) and tip position error at T (m).
    replay, rigid_replay : Replay or None
        Verification details, with the simulations.
    rigid_plan : dict or None
        The rigid arm's plan of the same move (see :func:`.rigid.rigid_baseline`), when a
        baseline was asked for.
    verification_model : ExactArmModel or FlexibleArmModel or None
        The model of the replay the verdict is taken on.
    verification_reference : str
        ``"exact"`` or ``"floating-frame"`` (``Verification.reference``; "" when not
        replayed).
    reference_convergence : dict or None
        An exact reference's element check: ``elements`` (per link, n and 2n),
        ``residual_vibration_m`` on each and ``converged``.
    floating_frame_replay : Replay or None
        The replay on the floating-frame model with twice the elements (the secondary figure
        with the exact reference; the same as ``replay`` with the floating-frame one).
    floating_frame_residual_vibration : float or None
        Its residual vibration (m).
    floating_frame_model : FlexibleArmModel or None
        Its model.
    verification_note : str
        Empty, or how the floating-frame replay model's stiffening differs from the planning
        model's.
    shaper : Shaper or None
        The input shaper of a shaped move (:func:`flexarm_ocp.shaping.shaped_move`).
    robust : RobustReport or None
        A robust plan's instances and their residuals (:mod:`.robust_report`).
    mesh : MeshReport or None
        The mesh refinement's rounds (:mod:`.refine`).
    peak_deflection : ndarray (n_links,) or None
        Each link's largest tip deflection from its base tangent along the planned move
        (m; 0 for a rigid link).
    planning_model : FlexibleArmModel
        The model the plan was solved on (modal coordinates; the user's for a profile move).
    coordinate_map : ndarray (model.nq, planning_model.nq)
        Planning → user coordinates.
    solver_outcome : Outcome or None
        The IPOPT solve behind the plan (None for a profile move).
    collocation_points : ndarray or None
        The collocation points of the grid on [0, 1].
    """

    success: bool = False
    kind: str = "plan"
    status: str = ""
    message: str = ""
    converged: bool = False
    verified: bool | None = None
    verification_message: str = ""
    verification_tolerances: dict = field(default_factory=dict)
    outcome: str = ""
    iterations: int = 0
    build_time: float = 0.0
    solve_time: float = 0.0
    total_time: float = 0.0
    objective: float = np.nan
    max_violation: float = np.nan
    duration: float = np.nan
    t: np.ndarray | None = None
    x: np.ndarray | None = None
    tau: np.ndarray | None = None
    t_knots: np.ndarray | None = None
    tau_knots: np.ndarray | None = None
    model: FlexibleArmModel | None = None
    request: Request | None = None
    weights: dict = field(default_factory=dict)
    replay_hold: float = 3.0
    constrained_coordinates: list = field(default_factory=list)
    rigid_min_time: float | None = None
    shortest_found: float | None = None
    residual_vibration: float | None = None
    rigid_residual_vibration: float | None = None
    tracking_error: float | None = None
    final_tip_error: float | None = None
    replay: Replay | None = None
    rigid_replay: Replay | None = None
    rigid_plan: dict | None = None
    verification_model: object | None = None
    verification_note: str = ""
    verification_reference: str = ""
    reference_convergence: dict | None = None
    floating_frame_replay: Replay | None = None
    floating_frame_residual_vibration: float | None = None
    floating_frame_model: FlexibleArmModel | None = None
    shaper: object | None = None
    robust: object | None = None
    mesh: object | None = None
    peak_deflection: np.ndarray | None = None
    planning_model: FlexibleArmModel | None = None
    coordinate_map: np.ndarray | None = None
    solver_outcome: Outcome | None = None
    collocation_points: np.ndarray | None = None

    # ------------------------------------------------------------------ build
    @classmethod
    def from_solve(cls, model, pm, to_user, req, out, T_min, constrained):
        """The solved, not yet verified plan (the planner's verification stage completes it;
        see :func:`flexarm_ocp.planning.conclusion.conclude`).

        Parameters
        ----------
        model : FlexibleArmModel
            The user's model.
        pm : FlexibleArmModel
            The planning model (modal coordinates).
        to_user : ndarray (model.nq, pm.nq)
            Planning → user coordinates.
        req : Request
            The validated request.
        out : Outcome
            The flexible solve.
        T_min : float or None
            The rigid-arm minimum time.
        constrained : list of int
            Terminally constrained planning coordinates.

        Returns
        -------
        PlanResult
            ``outcome`` "converged" or "solver_failed".
        """
        sol = out.sol
        T = sol["T"]
        nq = pm.nq
        tb, tc = out.transcription.time_grid(T)
        t_all = np.concatenate([tb, tc.ravel()])
        X_all = np.vstack([sol["X"], sol["Xc"].reshape(-1, sol["X"].shape[1])])
        t_all, idx = np.unique(np.round(t_all, 12), return_index=True)
        X_all = X_all[idx]
        Xq = X_all[:, :2 * nq]
        x = np.hstack([Xq[:, :nq] @ to_user.T, Xq[:, nq:2 * nq] @ to_user.T])
        if out.success:
            message = (f"converged in {out.iterations} iterations ({out.solve_time:.2f} s): "
                       f"duration {T:.4g} s, peak torque {np.max(np.abs(X_all[:, 2 * nq:])):.4g} "
                       "N m")
        else:
            message = failure_message(out, req, T_min)
        return cls(success=bool(out.success), converged=bool(out.success), status=out.status,
                   message=message, outcome="converged" if out.success else "solver_failed",
                   iterations=out.iterations, build_time=out.build_time,
                   solve_time=out.solve_time, objective=out.objective,
                   max_violation=out.max_violation, duration=T, t=t_all, x=x,
                   tau=X_all[:, 2 * nq:], t_knots=tb, tau_knots=sol["X"][:, 2 * nq:],
                   model=model, request=req, weights=req.weights,
                   replay_hold=float(req.replay_hold), constrained_coordinates=constrained,
                   rigid_min_time=T_min, peak_deflection=peak_tip_deflection(model, x),
                   planning_model=pm, coordinate_map=to_user,
                   solver_outcome=out,
                   collocation_points=collocation_matrices(req.degree, req.scheme)[0])

    @classmethod
    def from_profile(cls, model, req, t, x, tau, kind, message, *, converged=True, shaper=None):
        """A move given by its torque profile rather than planned (e.g. a shaped move), not
        yet verified; it is replayed, written and drawn as a plan.

        Parameters
        ----------
        model : FlexibleArmModel
            The user's model (also the rigid baseline's).
        req : Request
            The validated move (:func:`.request.validate`).
        t : ndarray (K,)
            Knot times over [0, T], increasing.
        x : ndarray (K, nx)
            The model's predicted states at ``t``.
        tau : ndarray (K, n_joints)
            Torques at ``t`` (linear between knots).
        kind : str
            What the move is, e.g. ``"zvd-shaped"`` (the ``status``).
        message : str
            One line describing the move (or why it cannot be used).
        converged : bool, optional
            False for a move that cannot be used (``outcome`` "solver_failed").
        shaper : Shaper, optional
            The input shaper of a shaped move.

        Returns
        -------
        PlanResult
            ``sample`` interpolates the profile linearly between knots.
        """
        t = np.asarray(t, float)
        return cls(success=bool(converged), converged=bool(converged), status=kind, kind=kind,
                   message=message, outcome="converged" if converged else "solver_failed",
                   duration=float(t[-1]), t=t, x=np.asarray(x, float),
                   tau=np.asarray(tau, float), t_knots=t, tau_knots=np.asarray(tau, float),
                   model=model, request=req, weights=req.weights,
                   replay_hold=float(req.replay_hold), shaper=shaper,
                   peak_deflection=peak_tip_deflection(model, np.asarray(x, float)),
                   planning_model=model, coordinate_map=np.eye(model.nq))

    def _user_state(self, Xq):
        nq = self.planning_model.nq
        q = Xq[:, :nq] @ self.coordinate_map.T
        dq = Xq[:, nq:2 * nq] @ self.coordinate_map.T
        return np.hstack([q, dq])

    # --------------------------------------------------------------- sampling
    def _plan_state(self, times):
        """Planning-coordinate state (q, dq, τ) and acceleration at arbitrary times."""
        return plan_state(self, times)

    def interpolation_table(self):
        """What :meth:`sample` interpolates, for code that must sample the same way.

        Returns
        -------
        dict or None
            ``X`` (N+1, nx) and ``Xc`` (N, d, nx): planning-coordinate states (q, q̇, τ) at
            the interval boundaries and collocation points, ``c`` the points (Lagrange basis
            through c on each interval), ``to_user`` planning → user coordinates; None for a
            move given by its profile (linear between ``t``).
        """
        if self.solver_outcome is None:
            return None
        sol = self.solver_outcome.sol
        return {"X": sol["X"], "Xc": sol["Xc"], "c": self.collocation_points,
                "nq": self.planning_model.nq, "to_user": self.coordinate_map}

    def sample(self, times):
        """States and torques at any times, from the collocation polynomials.

        Parameters
        ----------
        times : array_like
            Times in [0, T] (clipped).

        Returns
        -------
        x : ndarray (len(times), nx)
            States in the user's model coordinates.
        tau : ndarray (len(times), n_joints)
        """
        if self.solver_outcome is None:   # a profile (from_profile): linear between knots
            ts = np.clip(np.atleast_1d(np.asarray(times, float)), 0.0, self.duration)
            x = np.column_stack([np.interp(ts, self.t, c) for c in self.x.T])
            tau = np.column_stack([np.interp(ts, self.t, c) for c in self.tau.T])
            return x, tau
        X, _ = self._plan_state(times)
        nq = self.planning_model.nq
        return self._user_state(X[:, :2 * nq]), X[:, 2 * nq:]

    def angles_at(self, t):
        """Planned joint angles at time t (rad).

        Parameters
        ----------
        t : float
            Time (s), clipped to [0, T].

        Returns
        -------
        ndarray (n_joints,)
            Joint angles (rad).
        """
        x, _ = self.sample([t])
        return x[0, self.model.joint_indices]

    @property
    def vibration_ratio(self):
        """rigid_residual_vibration / residual_vibration (the headline figure), or None."""
        if not self.residual_vibration or self.rigid_residual_vibration is None:
            return None
        return self.rigid_residual_vibration / self.residual_vibration

    # -------------------------------------------------------------------- I/O
    def summary(self):
        """The figures of the plan as a JSON-ready dict (keys of ``flexarm plan --json``).

        Returns
        -------
        dict
            ``status`` (the :attr:`outcome`), ``success``, ``solver_status``, ``converged``,
            ``verified``, iterations, times, the grid, duration, peak torque, verification
            figures (None where not computed or not finite), message and notes.
        """
        def f(v): return None if v is None or not np.isfinite(v) else float(v)   # noqa: E704
        return {"status": self.outcome, "kind": self.kind, "success": self.success,
                "solver_status": self.status, "converged": self.converged,
                "verified": self.verified,
                "verification_message": self.verification_message or None,
                "final_joint_error_rad": f(None if self.replay is None
                                           else self.replay.final_joint_error),
                "iterations": self.iterations, "build_time_s": f(self.build_time),
                "solve_time_s": f(self.solve_time), "duration_s": f(self.duration),
                "intervals": None if self.solver_outcome is None else self.request.intervals,
                "elements": None if self.model is None else list(self.model.arm.n_elements),
                "mesh_error_m": None if self.mesh is None else f(self.mesh.errors[-1]),
                "max_torque_nm": f(np.max(np.abs(self.tau))),
                "residual_vibration_m": f(self.residual_vibration),
                "rigid_residual_vibration_m": f(self.rigid_residual_vibration),
                "vibration_ratio": f(self.vibration_ratio),
                "tracking_error_rad": f(self.tracking_error),
                "final_tip_error_m": f(self.final_tip_error),
                "rigid_min_time_s": f(self.rigid_min_time),
                "shortest_found_s": f(self.shortest_found),
                "objective": f(self.objective), "message": self.message,
                "peak_tip_deflection_m": (None if self.peak_deflection is None else
                                          [float(v) for v in self.peak_deflection]),
                "floating_frame_residual_vibration_m": f(
                    self.floating_frame_residual_vibration),
                "verification_reference": self.verification_reference or None,
                "reference_convergence": _convergence(self.reference_convergence),
                "verification": self._verification_line(),
                **({} if self.robust is None else {"robust": self.robust.summary()})}

    def _verification_line(self):
        """What the replays were run on (the ``verification`` entry of :meth:`summary`)."""
        if self.replay is None:
            return None
        ff = ("floating frame on twice the elements, stiffening "
              f"{self.floating_frame_model.stiffening}")
        if self.verification_note:
            ff += f" ({self.verification_note})"
        if self.verification_reference != "exact":
            return "replayed on the " + ff
        per_link = "+".join(str(n) for n in self.verification_model.arm.n_elements)
        return f"replayed on the exact model, {per_link} elements per link; secondary: {ff}"

    def fine_grid(self, dt=None):
        """Times, states and torques sampled every ``dt`` (default T/1000).

        Parameters
        ----------
        dt : float, optional
            Sampling step (s); rounded so that the samples span [0, T] evenly.

        Returns
        -------
        t : ndarray (K,)
            Times (s), from 0 to T.
        x : ndarray (K, nx)
            States in the user's model coordinates.
        tau : ndarray (K, n_joints)
            Joint torques (N m).
        """
        dt = dt or self.duration / 1000
        t = np.linspace(0.0, self.duration, int(round(self.duration / dt)) + 1)
        x, tau = self.sample(t)
        return t, x, tau

    def to_csv(self, path, dt=None):
        """Write the plan on a fine grid as CSV (columns of docs/conventions.md §C4), atomically.

        Parameters
        ----------
        path : str or path-like
            The CSV file.
        dt : float, optional
            Sampling step (s), default T/1000 (see :meth:`fine_grid`).
        """
        t, x, tau = self.fine_grid(dt)
        write_trajectory_csv(path, t, x, tau, self.model)

    def to_npz(self, path):
        """Write the plan (grid, states, torques, knots and figures) as NPZ, atomically.

        Parameters
        ----------
        path : str or path-like
            The ``.npz`` file; arrays ``t, x, tau, t_knots, tau_knots, state_names`` and the
            JSON of :meth:`summary` as ``summary``.
        """
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, t=self.t, x=self.x, tau=self.tau, t_knots=self.t_knots,
                         tau_knots=self.tau_knots, state_names=np.array(self.model.state_names),
                         summary=json.dumps(self.summary()))

    def plot(self, path=None):
        """Joint angles, torques and tip deflection, with the rigid plan's replay for comparison.

        Parameters
        ----------
        path : str, optional
            Save the figure there (atomically) when given.

        Returns
        -------
        matplotlib.figure.Figure
        """
        return plot_plan(self, path)

    def __repr__(self):
        return (f"PlanResult(success={self.success}, outcome={self.outcome!r}, "
                f"status={self.status!r}, T={self.duration:.4g})")
