"""Bounds, initial guess and IPOPT solve of a :class:`~.collocation.Transcription`."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..core.interrupt import check as check_interrupt
from ..core.interrupt import requested as interrupt_requested
from .collocation import Transcription


class _Progress(ca.Callback):
    """IPOPT iteration callback: reports (iteration, objective, constraint violation).

    CasADi catches whatever the callback raises, so an exception of the user's ``report`` (or
    a Ctrl-C while it runs) is kept in ``error`` and the callback returns 1, which stops
    IPOPT; :func:`solve` raises it again after the solve.  A Ctrl-C recorded by
    :func:`~flexarm_ocp.core.interrupt.interruptible` stops IPOPT the same way.
    """

    def __init__(self, nx, ng, lbg, ubg, report):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.report = nx, ng, report
        self.lbg, self.ubg = np.asarray(lbg), np.asarray(ubg)
        self.iteration = 0
        self.error = None
        self.construct("plan_progress", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n in ("f",):
            return ca.Sparsity.dense(1)
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        if self.error is not None or interrupt_requested():
            return [1]
        try:
            g = np.array(arg[2]).ravel()
            viol = float(np.max(np.maximum(self.lbg - g, g - self.ubg), initial=0.0))
            self.report(self.iteration, float(arg[1]), viol)
        except BaseException as exc:   # noqa: B036 - kept and raised again after the solve
            self.error = exc
            return [1]
        self.iteration += 1
        return [0]


@dataclass
class Outcome:
    """What one IPOPT solve returned."""

    transcription: Transcription
    w: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    sol: dict
    success: bool
    status: str
    iterations: int
    build_time: float
    solve_time: float
    objective: float
    max_violation: float


@dataclass
class Bounds:
    """Fixed ends and bounds of one transcription's variables (physical units).

    Attributes
    ----------
    start : ndarray (nxs,)
        Fixed initial state.
    end : dict
        {index: value} of final-state entries to fix; the others are free within the bounds.
    lo, hi : ndarray (nxs,)
        Path bounds of the state.
    u_lo, u_hi : ndarray (nu,)
        Bounds of the piecewise-constant input (torque rate, or torque).
    T : (float, float)
        Duration bounds; equal values fix the duration.
    constrained : list of int
        Coordinates whose terminal rest is constrained (reported with the plan).
    """

    start: np.ndarray
    end: dict
    lo: np.ndarray
    hi: np.ndarray
    u_lo: np.ndarray
    u_hi: np.ndarray
    T: tuple
    constrained: list = field(default_factory=list)


def variable_bounds(tr, bounds):
    """Scaled lower and upper bounds of every decision variable of a transcription.

    Parameters
    ----------
    tr : Transcription
        The NLP.
    bounds : Bounds
        Ends and bounds in physical units.

    Returns
    -------
    lbx, ubx : ndarray (n,)
    """
    lay, s = tr.layout, tr.settings
    xs = tr.state_scale()
    us = tr.scales.u if s.torque_state else tr.scales.tau
    lbx = np.full(lay.n, -np.inf)
    ubx = np.full(lay.n, np.inf)
    for i, sl in enumerate(lay.X):
        lo, hi = bounds.lo / xs, bounds.hi / xs
        if i == 0:
            lo = hi = bounds.start / xs
        elif i == len(lay.X) - 1:
            lo, hi = lo.copy(), hi.copy()
            for k, v in bounds.end.items():
                lo[k] = hi[k] = v / xs[k]
        lbx[sl], ubx[sl] = lo, hi
    for sl in lay.Xc:
        lbx[sl] = np.tile(bounds.lo / xs, s.degree)
        ubx[sl] = np.tile(bounds.hi / xs, s.degree)
    for sl in lay.U:
        lbx[sl], ubx[sl] = bounds.u_lo / us, bounds.u_hi / us
    lbx[lay.T], ubx[lay.T] = bounds.T[0] / tr.scales.T, bounds.T[1] / tr.scales.T
    if tr.terminal is not None:
        lbx[lay.S], ubx[lay.S] = tr.terminal.s_lo, tr.terminal.s_hi
    return lbx, ubx


def solve(tr, bounds, guess, warm=None, progress=None, max_iter=1000, build_time=0.0,
          near=False):
    """Solve the transcription with IPOPT.

    Parameters
    ----------
    tr : Transcription
        The NLP.
    bounds : Bounds
        Fixed ends, path, input and duration bounds (physical).
    guess : dict
        Physical initial guess (``T, X, Xc, A, U`` as in :meth:`Transcription.unpack`).
    warm : Outcome, optional
        An earlier solve of the same transcription: its multipliers warm-start IPOPT.
    progress : callable, optional
        ``progress(iteration, objective, violation)`` after each IPOPT iteration.
    max_iter : int
        IPOPT iteration limit.
    build_time : float
        Time already spent building (reported).
    near : bool, optional
        The guess is a solution of the same problem on another mesh (no multipliers): start
        IPOPT's barrier parameter small, as near a solution.

    Returns
    -------
    Outcome
    """
    t0 = time.perf_counter()
    lay = tr.layout
    lbx, ubx = variable_bounds(tr, bounds)
    lbg, ubg = tr.constraint_bounds()
    w0 = np.clip(tr.pack(**guess), lbx, ubx)
    opts = {"ipopt.max_iter": int(max_iter)}
    cb = None
    if progress is not None:
        cb = _Progress(lay.n, tr.ng, lbg, ubg, progress)
        opts["iteration_callback"] = cb
    args = dict(x0=w0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    if near and warm is None:
        opts.update({"ipopt.mu_init": 1e-5, "ipopt.bound_push": 1e-6,
                     "ipopt.bound_frac": 1e-6})
    if warm is not None:
        opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
                     "ipopt.warm_start_mult_bound_push": 1e-6, "ipopt.mu_init": 1e-4})
        args.update(lam_x0=warm.lam_x, lam_g0=warm.lam_g)
    solver = tr.solver(opts)
    t1 = time.perf_counter()
    res = solver(**args)
    t2 = time.perf_counter()
    # a Ctrl-C inside IPOPT ends the solve with an IPOPT status (NonIpopt_Exception_Thrown):
    # raise it here, before the status can be taken for a failed plan
    if cb is not None and cb.error is not None:
        raise cb.error
    check_interrupt()
    stats = solver.stats()
    w = np.array(res["x"]).ravel()
    g = np.array(res["g"]).ravel()
    viol = float(np.max(np.maximum(lbg - g, g - ubg), initial=0.0))
    status = stats.get("return_status", "unknown")
    return Outcome(transcription=tr, w=w, lam_x=np.array(res["lam_x"]).ravel(),
                   lam_g=np.array(res["lam_g"]).ravel(), sol=tr.unpack(w),
                   success=bool(stats.get("success", False)), status=status,
                   iterations=int(stats.get("iter_count", 0)),
                   build_time=build_time + (t1 - t0), solve_time=t2 - t1,
                   objective=float(res["f"]), max_violation=viol)


def failure_message(out, req, T_min):
    """One line on a failed solve: IPOPT's status and what to change.

    Parameters
    ----------
    out : Outcome
        The failed solve.
    req : Request
        The request (its duration).
    T_min : float or None
        The rigid-arm minimum time.

    Returns
    -------
    str
    """
    st = out.status
    hint = ""
    if "Infeasible" in st or "Restoration" in st:
        hint = "the motion is probably infeasible for the limits"
        if T_min is not None and req.duration is not None:
            hint += (f" (the rigid-arm minimum time is {T_min:.4g} s, and the flexible "
                     "arm needs more: bringing its modes to rest takes time too; try a "
                     "longer duration, or free time (--free-time) to find the flexible "
                     "arm's minimum)")
        lim = getattr(req, "deflection_limit", None)
        if lim is not None and np.any(np.isfinite(lim)):
            hint += ("; the links' tip deflection is bounded (by default at 10 % of each "
                     "link's length, where the model's small-slope kinematics holds): a faster "
                     "move must bend them further (limits=Limits(deflection=...); CLI "
                     "--deflection-limit)")
    elif "Maximum_Iterations" in st or "Maximum_CpuTime" in st:
        hint = ("the solver ran out of iterations; try more intervals, a longer duration, "
                "--modes 2, or a warm start")
    else:
        hint = "try a longer duration, more intervals, or --modes 2"
    return (f"planning failed: IPOPT returned {st} after {out.iterations} iterations "
            f"(constraint violation {out.max_violation:.2g}); {hint}")
