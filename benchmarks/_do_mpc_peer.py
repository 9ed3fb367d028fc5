"""do-mpc (https://www.do-mpc.com; optional peer) on the same linear MPC problem as
``fa.mpc(kind='linear')``: the same augmented prediction ζ = [Π (x − x*); δτ], input the torque
increment Δ, stage cost ζᵀ Qa ζ + Δᵀ Rd Δ and terminal ζᵀ S ζ (``MPCProblem.augmented``), the
torque limit as a bound on δτ, the scaled deflection bound as two soft constraints with do-mpc's
linear slack penalty (ours adds 1e-3 s² to it), horizon and period alike.  do-mpc builds its
NLP with CasADi and solves it with IPOPT, as its users run it (nothing generated, no QP
solver).  Each ``make_step`` is timed in the closed loop on the full model (``fa.simulate``).
"""
import time
import warnings

import numpy as np

import flexarm_ocp as fa


def available():
    """Whether do-mpc is installed (it is an optional peer, not a dependency)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc  # noqa: F401
    except ImportError:
        return False
    return True


def build(ctrl):
    """The do-mpc controller of ``ctrl``'s linear problem; returns (mpc, projection data)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import do_mpc
    p = ctrl.problem
    Phi, Gam, Qa, Rd = p.augmented()
    S = np.asarray(p.design.S)
    C, lo, hi = p.scaled_soft()
    lo_tau, hi_tau = p.torque_bounds
    na, nu = Gam.shape
    model = do_mpc.model.Model("discrete")
    z = model.set_variable("_x", "z", shape=(na, 1))
    d = model.set_variable("_u", "d", shape=(nu, 1))
    model.set_rhs("z", Phi @ z + Gam @ d)
    model.setup()
    mpc = do_mpc.controller.MPC(model)
    mpc.settings.n_horizon = int(p.horizon)
    mpc.settings.t_step = float(p.control_period)
    mpc.settings.store_full_solution = False
    mpc.settings.supress_ipopt_output()
    mpc.set_objective(mterm=z.T @ S @ z, lterm=z.T @ Qa @ z + d.T @ Rd @ d)
    mpc.set_rterm(d=0.0)
    lower = np.full(na, -np.inf)
    upper = np.full(na, np.inf)
    lower[na - nu:], upper[na - nu:] = lo_tau, hi_tau
    mpc.bounds["lower", "_x", "z"] = lower
    mpc.bounds["upper", "_x", "z"] = upper
    C = np.atleast_2d(C)
    pen = float(np.max(p.soft_penalty)) if C.size else 0.0
    for i in range(C.shape[0]):
        y = C[i:i + 1] @ z
        mpc.set_nl_cons(f"soft_hi_{i}", y, ub=float(hi[i]), soft_constraint=True,
                        penalty_term_cons=pen)
        mpc.set_nl_cons(f"soft_lo_{i}", -y, ub=-float(lo[i]), soft_constraint=True,
                        penalty_term_cons=pen)
    mpc.setup()
    return mpc


class Loop:
    """``controller(t, x)`` for ``fa.simulate``: ζ0 from the state, do-mpc's first increment,
    saturation and the held torque, as ``MPCController`` does; times every ``make_step``."""

    def __init__(self, ctrl):
        self.mpc = build(ctrl)
        self.Pi, self.x_eq = ctrl.problem.projection, np.asarray(ctrl.x_eq)
        self.tau_eq, self.limits = np.asarray(ctrl.tau_eq), np.asarray(ctrl.limits)
        self.prev = np.zeros_like(self.tau_eq)
        self.times, self.started = [], False

    def __call__(self, t, x):
        z0 = np.concatenate([self.Pi @ (np.asarray(x) - self.x_eq), self.prev])
        if not self.started:
            self.mpc.x0 = z0
            self.mpc.set_initial_guess()
            self.started = True
        t0 = time.perf_counter()
        d = np.asarray(self.mpc.make_step(z0)).ravel()
        self.times.append(time.perf_counter() - t0)
        u = np.clip(self.tau_eq + self.prev + d, -self.limits, self.limits)
        self.prev = u - self.tau_eq
        return u


def closed_loop(model, eq, x0, ctrl, t_final, period):
    """The do-mpc loop: (SimulationResult, step metrics, per-step times in s)."""
    loop = Loop(ctrl)
    r = fa.simulate(model, t_final, x0=x0, controller=loop, control_period=period)
    return r, fa.step_metrics(r, model, eq), np.asarray(loop.times)
