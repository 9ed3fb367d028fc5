"""Ready-made prescribed joint motions for ``simulate(..., joint_motion=...)``."""
from __future__ import annotations

import casadi as ca


def spin_up(rate, ramp_time, casadi=False):
    """Smooth spin-up of joint 1 to a constant rate.

    The rate follows the smoothstep Ω(t) = Ω (3s² − 2s³), s = t/ramp_time, up to ``ramp_time``
    (zero acceleration at both ends), then stays at Ω.

    Parameters
    ----------
    rate : float
        Final rate Ω (rad/s).
    ramp_time : float
        Duration of the ramp (s), > 0.
    casadi : bool, optional
        Return the motion as a ``casadi.Function`` t → [θ, θ̇, θ̈] instead, which
        :func:`flexarm_ocp.simulate` evaluates inside the integrator (no Python callback).

    Returns
    -------
    callable or casadi.Function
        ``f(t) -> (angles, rates, accelerations)``, one value each (a single joint).
    """
    om, tr = float(rate), float(ramp_time)
    if casadi:
        t = ca.SX.sym("t")
        s = t / tr
        ramp = ca.vertcat(om * tr * (s**3 - s**4 / 2), om * (3 * s**2 - 2 * s**3),
                          om * (6 * s - 6 * s**2) / tr)
        steady = ca.vertcat(om * tr / 2 + om * (t - tr), om, 0.0)
        return ca.Function("spin_up", [t], [ca.if_else(t < tr, ramp, steady)])

    def motion(t):
        if t < tr:
            s = t / tr
            return ([om * tr * (s**3 - s**4 / 2)], [om * (3 * s**2 - 2 * s**3)],
                    [om * (6 * s - 6 * s**2) / tr])
        return [om * tr / 2 + om * (t - tr)], [om], [0.0]
    return motion
