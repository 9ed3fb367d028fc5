"""Plans of the rigid twin: the minimum-time bound, the initial guess of the flexible plan, and
the rigid baseline a plan is compared with.

The rigid twin is the arm with every elastic coordinate held at zero (:func:`.systems.rigid_system`).
Its plans start from a rest-to-rest quintic in the joint angles and its inverse dynamics.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import FlexarmError, PlanInputError
from ..core.legacy import legacy_keywords
from ..core.options import Grid, Limits
from .collocation import Scales, Settings, Transcription
from .request import quintic, validate
from .solve import Bounds, solve
from .systems import rigid_inertia, rigid_system


def _rigid_torque(rs, theta):
    """Gravity holding torque of the rigid twin at given angles."""
    z = np.zeros_like(theta)
    return np.array(rs.residual(theta, z, z, z)).ravel()


def rigid_solve(rs, req, T, free, weights, progress=None, torque_state=True, max_iter=1000,
                min_time=False, T_guess=None):
    """Plan the rigid twin (the flexible plan's guess, the minimum-time bound, the baseline).

    Parameters
    ----------
    rs : System
        The rigid twin (:func:`.systems.rigid_system`).
    req : Request
        The move, its limits and its grid.
    T : float or None
        Fixed duration; None to take ``T_guess`` as the reference and first guess.
    free : bool
        Optimise the duration with ``weights`` (ignored with ``min_time``).
    weights : dict or None
        Objective weights (``time``, ``effort``, ``rate``); unused with ``min_time``.
    progress : callable, optional
        ``progress(iteration, objective, violation)`` after each IPOPT iteration.
    torque_state : bool, optional
        Torque as a state driven by its rate (continuous torques), else piecewise constant.
    max_iter : int, optional
        IPOPT iteration limit.
    min_time : bool, optional
        Minimise the duration alone (the bang-bang bound).
    T_guess : float, optional
        Reference duration when ``T`` is None.

    Returns
    -------
    Outcome
    """
    T0 = T if T is not None else T_guess
    tau_s, tau_g = _rigid_torque(rs, req.start), _rigid_torque(rs, req.goal)
    lim = req.torque_limit
    tau_ref = np.where(np.isfinite(lim), lim, np.maximum(np.abs(tau_s) + np.abs(tau_g), 1.0))
    tr = _rigid_transcription(rs, req, T0, tau_ref, free, weights, torque_state, min_time)
    guess = _quintic_guess(rs, req, tr, T0, torque_state)
    T_bounds = (T, T) if (T is not None and not free and not min_time) \
        else (0.05 * T0, 20.0 * T0)
    bounds = _rigid_bounds(req, tau_s, tau_g, torque_state, T_bounds)
    return solve(tr, bounds, guess, progress=progress, max_iter=max_iter)


def _rigid_transcription(rs, req, T0, tau_ref, free, weights, torque_state, min_time):
    """The rigid twin's NLP: scales from the move and the torque sizes, and its objective."""
    dth = np.abs(req.goal - req.start)
    scales = Scales(q=np.maximum(dth, 0.05), dq=np.maximum(2 * dth / T0, 0.05),
                    a=np.maximum(6 * dth / T0**2, 0.05), tau=tau_ref, u=tau_ref / T0,
                    residual=tau_ref, T=T0)
    if min_time:
        objective = dict(free_time=True, w_time=1.0, w_effort=0.0, w_rate=0.0)
    else:
        objective = dict(free_time=free, w_time=weights["time"], w_effort=weights["effort"],
                         w_rate=weights["rate"])
    st = Settings(intervals=req.intervals, degree=req.degree, scheme=req.scheme,
                  torque_state=torque_state, T_ref=T0, tau_ref=tau_ref,
                  fractions=getattr(req, "mesh", None), **objective)
    return Transcription(rs, scales, st)


def _quintic_guess(rs, req, tr, T0, torque_state):
    """Initial guess: the quintic in the joint angles over T0, its inverse-dynamics torques."""
    n, lim = rs.nq, req.torque_limit
    N, d = req.intervals, req.degree
    tb, tc = tr.time_grid(T0)
    th_b, dth_b, ath_b = quintic(req.start, req.goal, tb, T0)
    th_c, dth_c, ath_c = quintic(req.start, req.goal, tc.ravel(), T0)
    inv = rs.residual.map(tc.size)
    tau_c = np.array(inv(th_c.T, dth_c.T, ath_c.T, np.zeros((n, tc.size)))).T
    tau_c = np.clip(tau_c, -lim, lim)
    tau_b = np.clip(np.array(rs.residual.map(tb.size)(th_b.T, dth_b.T, ath_b.T,
                                                      np.zeros((n, tb.size)))).T, -lim, lim)
    if torque_state:
        X = np.hstack([th_b, dth_b, tau_b])
        Xc = np.hstack([th_c, dth_c, tau_c]).reshape(N, d, -1)
        U = np.diff(tau_b, axis=0) / (T0 / N)
    else:
        X = np.hstack([th_b, dth_b])
        Xc = np.hstack([th_c, dth_c]).reshape(N, d, -1)
        U = tau_c.reshape(N, d, n).mean(axis=1)
    return dict(T=T0, X=X, Xc=Xc, A=ath_c.reshape(N, d, n), U=U)


def _rigid_bounds(req, tau_s, tau_g, torque_state, T_bounds):
    """Rest at the start and the goal (and the holding torques, with the torque as a state),
    the angle and torque limits, and the given duration bounds."""
    n, lim = req.start.size, req.torque_limit
    inf = np.full(n, np.inf)
    if torque_state:
        lo = np.concatenate([req.angle_lower, -inf, -lim])
        hi = np.concatenate([req.angle_upper, inf, lim])
        start = np.concatenate([req.start, np.zeros(n), tau_s])
        end = {k: v for k, v in enumerate(np.concatenate([req.goal, np.zeros(n), tau_g]))}
        ulo, uhi = -req.torque_rate_limit, req.torque_rate_limit
    else:
        lo = np.concatenate([req.angle_lower, -inf])
        hi = np.concatenate([req.angle_upper, inf])
        start = np.concatenate([req.start, np.zeros(n)])
        end = {k: v for k, v in enumerate(np.concatenate([req.goal, np.zeros(n)]))}
        ulo, uhi = -lim, lim
    return Bounds(start=start, end=end, lo=lo, hi=hi, u_lo=ulo, u_hi=uhi, T=T_bounds)


def _legacy_minimum_time(old, new):
    """The current keywords of :func:`rigid_minimum_time` for the earlier release's."""
    new = dict(new)
    if "torque_limit" in old:
        if new.get("limits") is not None:
            raise PlanInputError("torque_limit (deprecated) and limits= were both given")
        new["limits"] = Limits(torque=old["torque_limit"])
    grid = {k: old[k] for k in ("intervals", "degree") if old.get(k) is not None}
    if grid:
        if new.get("grid") is not None:
            raise PlanInputError("intervals/degree (deprecated) and grid= were both given")
        new["grid"] = Grid(**grid)
    return new


@legacy_keywords(("torque_limit", "intervals", "degree"), _legacy_minimum_time,
                 positional=("start", "torque_limit", "intervals", "degree"))
def rigid_minimum_time(model, goal, *, start=None, limits=None, grid=None):
    """Minimum time of the rigid twin for the same move and torque limits (bang-bang bound).

    Parameters
    ----------
    model : FlexibleArmModel
        The arm (its rigid twin is used).
    goal, start : array_like
        Joint angles (rad); start defaults to zeros.
    limits : Limits, optional
        ``torque`` overrides the arm's torque limits (the other bounds are not used).
    grid : Grid, optional
        Collocation grid of the bound (piecewise-constant torque): ``intervals``,
        ``degree``.

    Returns
    -------
    float
        Seconds.

    Notes
    -----
    The earlier ``torque_limit``, ``intervals`` and ``degree`` keywords still work, with a
    DeprecationWarning.
    """
    limits = Limits() if limits is None else limits
    req = validate(model, goal, start=start, free_time=True,
                   limits=Limits(torque=limits.torque), grid=grid)
    return rigid_bound(model, req)


def rigid_bound(model, req):
    """The rigid twin's minimum time for a validated request (piecewise-constant torques).

    Parameters
    ----------
    model : FlexibleArmModel
        The arm (its rigid twin is used).
    req : Request
        The move, its torque limits (finite on every joint) and its grid.

    Returns
    -------
    float
        Seconds.

    Raises
    ------
    FlexarmError
        If the minimum-time problem does not converge.
    """
    rs = rigid_system(model)
    J = rigid_inertia(model, req.start)
    # a first estimate from the constant-inertia bang-bang time of each joint alone
    T0 = float(np.max(2 * np.sqrt(np.abs(req.goal - req.start) * np.diag(J) /
                                  req.torque_limit)))
    out = rigid_solve(rs, req, None, True, None, torque_state=False, min_time=True,
                      T_guess=max(T0, 1e-3))
    if not out.success:
        raise FlexarmError(f"could not compute the rigid-arm minimum time (IPOPT returned "
                           f"{out.status} after {out.iterations} iterations); check that the "
                           "torque limits exceed the holding torques, or use more intervals")
    return out.sol["T"]


def rigid_baseline(pm, req, T, weights):
    """The rigid arm's plan of the same move and duration: torque knots and angle history.

    Parameters
    ----------
    pm : FlexibleArmModel
        The planning model (its rigid twin is planned).
    req : Request
        The move, its limits and its grid.
    T : float
        Duration (s), that of the flexible plan.
    weights : dict
        Objective weights of the flexible plan (its ``effort`` and ``rate``; the duration
        is fixed).

    Returns
    -------
    dict or None
        ``t_knots``, ``tau_knots`` (torque at the interval boundaries), ``angles_at``
        (t -> planned joint angles) and ``outcome``; None when the rigid plan does not
        converge.
    """
    rs = rigid_system(pm)
    w = dict(weights)
    out = rigid_solve(rs, req, T, False, w)
    if not out.success:
        return None
    n = rs.nq
    tb, tc = out.transcription.time_grid(T)
    t_all = np.concatenate([tb, tc.ravel()])
    th_all = np.vstack([out.sol["X"][:, :n], out.sol["Xc"][:, :, :n].reshape(-1, n)])
    order = np.argsort(t_all)
    t_all, th_all = t_all[order], th_all[order]

    def angles_at(t):
        return np.array([np.interp(t, t_all, th_all[:, i]) for i in range(n)])
    return {"t_knots": tb, "tau_knots": out.sol["X"][:, 2 * n:], "angles_at": angles_at,
            "outcome": out}
