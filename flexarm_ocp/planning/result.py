"""``PlanResult``: the planned trajectory, its solver statistics and its verification."""
from __future__ import annotations

import time

import numpy as np

from ..io.files import atomic_path
from ..io.trajectory_csv import write_trajectory_csv
from .collocation import collocation_matrices
from .verify import fine_model, replay


def _lagrange_weights(c, tau):
    """Lagrange basis on points c evaluated at tau (values and derivatives)."""
    n = c.size
    L = np.ones(n)
    dL = np.zeros(n)
    for j in range(n):
        others = [r for r in range(n) if r != j]
        terms = [(tau - c[r]) / (c[j] - c[r]) for r in others]
        L[j] = np.prod(terms)
        s = 0.0
        for m, r in enumerate(others):
            s += np.prod([t for k, t in enumerate(terms) if k != m]) / (c[j] - c[r])
        dL[j] = s
    return L, dL


class PlanResult:
    """A planned rest-to-rest motion.

    Attributes
    ----------
    success : bool
        IPOPT converged to a point satisfying the constraints.
    status : str
        IPOPT's return status.
    message : str
        One line: what happened, and on failure the likely cause.
    iterations : int
    build_time, solve_time : float
        Seconds to build the NLP (including the IPOPT set-up) and to solve it.
    objective : float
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
    rigid_min_time : float or None
        Minimum time of the rigid arm for the same torque limits (a bound, s).
    shortest_found : float or None
        After a fixed-duration solve reported infeasible: the duration of the free-time plan of
        the same move on the same grid (s; a local optimum), else None.
    residual_vibration, rigid_residual_vibration : float or None
        Peak |tip deflection − static| over [T, T + hold] when the plan, and the rigid arm's
        plan, are replayed on the verification model (m).
    tracking_error, final_tip_error : float or None
        Replay joint-angle error (rad) and tip position error at T (m).
    replay, rigid_replay : Replay or None
        Verification details, with the simulations.
    """

    def __init__(self):
        self.replay = self.rigid_replay = None
        self.residual_vibration = self.rigid_residual_vibration = None
        self.tracking_error = self.final_tip_error = None

    # ------------------------------------------------------------------ build
    @classmethod
    def build(cls, model, pm, to_user, req, out, rigid, T_min, constrained, eq_goal,
              verify, baseline, weights, replay_hold, total_start):
        """Assemble the result of a solve (see :func:`flexarm_ocp.plan.plan`)."""
        self = cls()
        self.model, self._pm, self._to_user, self._outcome = model, pm, to_user, out
        self.request, self.weights = req, weights
        self.replay_hold = float(replay_hold)
        self.success = bool(out.success)
        self.status = out.status
        self.iterations = out.iterations
        self.build_time, self.solve_time = out.build_time, out.solve_time
        self.objective = out.objective
        self.max_violation = out.max_violation
        self.rigid_min_time = T_min
        self.constrained_coordinates = constrained
        sol = out.sol
        self.duration = T = sol["T"]
        tr = out.transcription
        self._c = collocation_matrices(req.degree, req.scheme)[0]
        nq = pm.nq
        tb, tc = tr.time_grid(T)
        self.t_knots = tb
        self.tau_knots = sol["X"][:, 2 * nq:]
        t_all = np.concatenate([tb, tc.ravel()])
        X_all = np.vstack([sol["X"], sol["Xc"].reshape(-1, sol["X"].shape[1])])
        t_all, idx = np.unique(np.round(t_all, 12), return_index=True)
        X_all = X_all[idx]
        self.t = t_all
        self.x = self._user_state(X_all[:, :2 * nq])
        self.tau = X_all[:, 2 * nq:]
        self.rigid = rigid
        if self.success:
            self.message = (f"converged in {self.iterations} iterations "
                            f"({self.solve_time:.2f} s): duration {T:.4g} s, "
                            f"peak torque {np.max(np.abs(self.tau)):.4g} N m")
        else:
            self.message = cls._failure_message(out, req, T_min)
        if verify and self.success:
            self._verify(baseline)
        self.total_time = time.perf_counter() - total_start
        return self

    @staticmethod
    def _failure_message(out, req, T_min):
        st = out.status
        hint = ""
        if "Infeasible" in st or "Restoration" in st:
            hint = "the motion is probably infeasible for the limits"
            if T_min is not None and req.duration is not None:
                hint += (f" (the rigid-arm minimum time is {T_min:.4g} s, and the flexible "
                         "arm needs more: bringing its modes to rest takes time too; try a "
                         "longer duration, or free time (--free-time) to find the flexible "
                         "arm's minimum)")
        elif "Maximum_Iterations" in st or "Maximum_CpuTime" in st:
            hint = ("the solver ran out of iterations; try more intervals, a longer duration, "
                    "--modes 2, or a warm start")
        else:
            hint = "try a longer duration, more intervals, or --modes 2"
        return (f"planning failed: IPOPT returned {st} after {out.iterations} iterations "
                f"(constraint violation {out.max_violation:.2g}); {hint}")

    def _user_state(self, Xq):
        nq = self._pm.nq
        q = Xq[:, :nq] @ self._to_user.T
        dq = Xq[:, nq:2 * nq] @ self._to_user.T
        return np.hstack([q, dq])

    # --------------------------------------------------------------- sampling
    def _plan_state(self, times):
        """Planning-coordinate state (q, dq, τ) and acceleration at arbitrary times."""
        sol = self._outcome.sol
        T = self.duration
        N = sol["X"].shape[0] - 1
        h = T / N
        times = np.clip(np.atleast_1d(np.asarray(times, float)), 0.0, T)
        Xs, As = [], []
        nq = self._pm.nq
        for t in times:
            k = min(int(t / h), N - 1)
            s = (t - k * h) / h
            L, dL = _lagrange_weights(self._c, s)
            pts = np.vstack([sol["X"][k], sol["Xc"][k]])
            x = L @ pts
            Xs.append(x)
            As.append((dL @ pts)[nq:2 * nq] / h)
        return np.array(Xs), np.array(As)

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
        X, _ = self._plan_state(times)
        nq = self._pm.nq
        return self._user_state(X[:, :2 * nq]), X[:, 2 * nq:]

    def angles_at(self, t):
        """Planned joint angles at time t (rad)."""
        x, _ = self.sample([t])
        return x[0, self.model.joint_indices]

    # ----------------------------------------------------------- verification
    def _verify(self, baseline):
        req = self.request
        fine, note = fine_model(self.model, req.start)
        self.verification_model, self.verification_note = fine, note
        hold = self.replay_hold
        self.replay = replay(fine, self.t_knots, self.tau_knots, req.start, req.goal,
                             self.angles_at, hold=hold)
        self.residual_vibration = self.replay.residual_vibration
        self.tracking_error = self.replay.tracking_error
        self.final_tip_error = self.replay.final_tip_error
        if baseline:
            from .planner import rigid_baseline
            rb = rigid_baseline(self._pm, req, self.duration, self.weights)
            self.rigid_plan = rb
            if rb is not None:
                tb = rb["t_knots"]
                self.rigid_replay = replay(fine, tb, rb["tau_knots"], req.start, req.goal,
                                           rb["angles_at"], hold=hold)
                self.rigid_residual_vibration = self.rigid_replay.residual_vibration

    @property
    def vibration_ratio(self):
        """rigid_residual_vibration / residual_vibration (the headline figure), or None."""
        if not self.residual_vibration or self.rigid_residual_vibration is None:
            return None
        return self.rigid_residual_vibration / self.residual_vibration

    # -------------------------------------------------------------------- I/O
    def summary(self):
        """The figures of the plan as a JSON-ready dict (keys of ``flexarm plan --json``)."""
        def f(v):
            return None if v is None or not np.isfinite(v) else float(v)
        return {"status": self.status, "success": self.success,
                "iterations": self.iterations, "build_time_s": f(self.build_time),
                "solve_time_s": f(self.solve_time), "duration_s": f(self.duration),
                "max_torque_nm": f(np.max(np.abs(self.tau))),
                "residual_vibration_m": f(self.residual_vibration),
                "rigid_residual_vibration_m": f(self.rigid_residual_vibration),
                "vibration_ratio": f(self.vibration_ratio),
                "tracking_error_rad": f(self.tracking_error),
                "final_tip_error_m": f(self.final_tip_error),
                "rigid_min_time_s": f(self.rigid_min_time),
                "shortest_found_s": f(getattr(self, "shortest_found", None)),
                "objective": f(self.objective), "message": self.message,
                "verification": (None if self.replay is None else
                                 getattr(self, "verification_note", "") or
                                 "replayed on twice the elements with geometric stiffening")}

    def fine_grid(self, dt=None):
        """Times, states and torques sampled every ``dt`` (default T/1000)."""
        dt = dt or self.duration / 1000
        t = np.linspace(0.0, self.duration, int(round(self.duration / dt)) + 1)
        x, tau = self.sample(t)
        return t, x, tau

    def to_csv(self, path, dt=None):
        """Write the plan on a fine grid as CSV (columns of DESIGN §4), atomically."""
        t, x, tau = self.fine_grid(dt)
        write_trajectory_csv(path, t, x, tau, self.model)

    def to_npz(self, path):
        """Write the plan (grid, states, torques, knots and figures) as NPZ, atomically."""
        import json
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, t=self.t, x=self.x, tau=self.tau, t_knots=self.t_knots,
                         tau_knots=self.tau_knots, state_names=np.array(self.model.state_names),
                         summary=json.dumps(self.summary()))

    def plot(self, path=None):
        """Joint angles, torques and tip deflection, with the rigid plan's replay for comparison.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from .plots import plot_plan
        return plot_plan(self, path)

    def __repr__(self):
        return f"PlanResult(success={self.success}, status={self.status!r}, T={self.duration:.4g})"
