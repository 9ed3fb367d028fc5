"""Forward simulation of a :class:`~flexarm_ocp.model.FlexibleArmModel`: :func:`simulate`.

The model M(q) q̈ + f(q, q̇) = B τ is integrated as ẋ = [q̇; a] with a = M⁻¹(B τ − f), solved
numerically (sparse LDL) inside CasADi.  Stiff integrators need ∂ẋ/∂x; since the residual
R(y, a) = M a + f − B τ is linear in a, the implicit function theorem gives
∂a/∂y = −M⁻¹ ∂R/∂y at the solved a: one factorization and a few back-substitutions, about ten
times cheaper than differentiating through the solve.  CasADi gets it as a custom Jacobian.

Time is normalized per output interval: interval [t_k, t_k + h_k] is the unit interval
s ∈ [j, j+1] of its chunk, t = c + h s, dx/ds = h ẋ.  One integrator with the output grid
s = 1..K then serves every chunk of K intervals of any lengths; (h, c) and the torque, affine in t
on each interval (τ = τ0 + σ t), are its piecewise-constant input u.  On a uniform grid u does not
change between outputs, so the integrator is not restarted there.
"""
from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from .results import SimulationResult
from .inputs import (_checked, _err, _initial_state, _interval_torque, _merge,
                         _motion_function, _motion_samples, _positive, _torque_samples,
                         _vector_fn, _blowup_check, _PyFunction)

#: method name -> (CasADi plugin, extra options)
METHODS = {"cvodes": ("cvodes", {}), "adams": ("cvodes", {"linear_multistep_method": "adams"}),
           "idas": ("idas", {}), "rosenbrock": ("rosenbrock", {}),
           "rk4": ("erk", {"method": "rk4"}), "radau": ("radau", {})}
_FIXED = ("rosenbrock", "rk4", "radau")
_MAX_STEPS = 100000  # per output interval (CVODES/IDAS)


# ----------------------------------------------------------------- CasADi building blocks
def _acceleration_function(name, y, a, r):
    """MX Function y -> a solving r(y, a) = 0 for r linear in a, with the custom Jacobian
    ∂a/∂y = −(∂r/∂a)⁻¹ ∂r/∂y (y, a)."""
    A = ca.Function(name + "_A", [y], [ca.jacobian(r, a)])
    r0 = ca.Function(name + "_r0", [y], [ca.substitute(r, a, ca.SX.zeros(a.shape))])
    dr = ca.Function(name + "_dr", [y, a], [ca.jacobian(r, y)])
    ym, out = ca.MX.sym("y", y.numel()), ca.MX.sym("out_a", a.numel())
    Am = A(ym)
    jac = ca.Function("jac_" + name, [ym, out], [-ca.solve(Am, dr(ym, out), "ldl")],
                      ["y", "out_a"], ["jac_a_y"])
    return ca.Function(name, [ym], [ca.solve(Am, -r0(ym), "ldl")], ["y"], ["a"],
                       {"custom_jacobian": jac, "jac_penalty": 0})


def _forward_acceleration(model):
    """a(y), y = [x; τ]: accelerations of the free arm."""
    c = model.cache("simulation")
    if "acc" not in c:
        a = ca.SX.sym("a", model.nq)
        r = model.implicit_dynamics(model.x, a, model.tau)
        c["acc"] = _acceleration_function("acc", ca.vertcat(model.x, model.tau), a, r)
    return c["acc"]


def _driven_acceleration(model):
    """a_e(y), y = [q_e; q̇_e; θ; θ̇; θ̈]: the elastic rows M_ee a_e = −f_e − M_ej θ̈ with the
    joints prescribed (B τ has no elastic rows)."""
    c = model.cache("simulation")
    if "acc_driven" not in c:
        e, j, nj = model.elastic_indices, model.joint_indices, model.n_joints
        xe, ae = ca.SX.sym("xe", 2 * e.size), ca.SX.sym("ae", e.size)
        th, dth, ddth = (ca.SX.sym(s, nj) for s in ("th", "dth", "ddth"))
        q, dq, acc = (ca.SX.zeros(model.nq) for _ in range(3))
        q[j], q[e], dq[j], dq[e], acc[j], acc[e] = th, xe[:e.size], dth, xe[e.size:], ddth, ae
        r = model.implicit_dynamics(ca.vertcat(q, dq), acc, ca.SX.zeros(nj))[e]
        c["acc_driven"] = _acceleration_function("acc_driven", ca.vertcat(xe, th, dth, ddth),
                                                 ae, r)
    return c["acc_driven"]


def _reason(text):
    """One readable line from a CasADi/SUNDIALS error message."""
    for code, msg in (("TOO_MUCH_WORK", f"more than {_MAX_STEPS} steps in one output interval"),
                      ("CONV_FAIL", "the Newton iteration did not converge"),
                      ("ERR_FAIL", "the error test failed repeatedly (step size too small)"),
                      ("RHSFUNC", "the dynamics gave NaN or Inf"),
                      ("RES_FAIL", "the dynamics gave NaN or Inf")):
        if code in text:
            return msg
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()] or ["unknown error"]
    return lines[-1].split(": ", 1)[-1][:160]


# ------------------------------------------------------------------------- the runner
class _Runner:
    """Builds the integrators of one simulate() call and marches chunks of intervals, stopping
    at an integrator failure or a blown-up state (``failure`` then says when and why)."""

    def __init__(self, model, method, rtol, atol, sub, limits, check, compiled=False):
        self.model, self.method, self.rtol, self.atol, self.sub = model, method, rtol, atol, sub
        self.limits, self.check, self.compiled = limits, check, compiled
        self.compiled_used = False
        self.steps, self.failure, self.build_time, self.callback = 0, None, 0.0, None

    def integrator(self, kind, K):
        """Integrator over s = 1..K; ``kind`` is 'input', 'callback' or 'joint'."""
        key = (kind, K, self.method, self.rtol, self.atol, self.sub, self.limits is None,
               self.compiled)
        cache = self.model.cache("simulation")
        if kind == "input" and key in cache:
            return cache[key]
        t0 = time.perf_counter()
        m, nu = self.model, self.model.n_joints
        if self.method == "radau":
            F = self._radau_march(kind, K)
            if kind == "input":
                cache[key] = F
            self.build_time += time.perf_counter() - t0
            return F
        s, u = ca.MX.sym("s"), ca.MX.sym("u", 2 + 2 * nu)
        t = u[1] + u[0] * s  # t = c + h s
        if kind == "joint":
            ne = m.elastic_indices.size
            x = ca.MX.sym("x", 2 * ne)
            xdot = ca.vertcat(x[ne:], _driven_acceleration(m)(ca.vertcat(x, self.callback(t))))
        else:
            x = ca.MX.sym("x", m.nx)
            tau = self.callback(t, x) if kind == "callback" else u[2:2 + nu] + u[2 + nu:] * t
            if self.limits is not None:
                tau = ca.fmin(ca.fmax(tau, -self.limits), self.limits)
            xdot = ca.vertcat(x[m.nq:], _forward_acceleration(m)(ca.vertcat(x, tau)))
        ode = u[0] * xdot
        if self.compiled and not isinstance(self.callback, _PyFunction):
            ode = self._compiled_ode(kind, s, x, u, ode)
        plugin, opts = METHODS[self.method]
        opts = dict(opts, show_eval_warnings=False)
        if plugin in ("cvodes", "idas"):
            opts.update(reltol=self.rtol, abstol=self.atol, max_num_steps=_MAX_STEPS,
                        disable_internal_warnings=True, linear_solver="csparse")  # sparse LU
        else:
            opts["step_size"] = 1.0 / self.sub
        F = ca.integrator(f"sim_{kind}_{K}", plugin, {"t": s, "x": x, "u": u, "ode": ode},
                          0.0, [float(k) for k in range(1, K + 1)], opts)
        if kind == "input":
            if sum(isinstance(k, tuple) for k in cache) >= 16:  # bound the cache
                del cache[next(k for k in cache if isinstance(k, tuple))]
            cache[key] = F
        self.build_time += time.perf_counter() - t0
        return F

    def _compiled_ode(self, kind, s, x, u, ode):
        """The right-hand side as compiled C (cached per model for prescribed torques)."""
        from ..numerics.compiling import compile_function
        cache = self.model.cache("simulation")
        key = f"compiled {kind} {self.limits is None}"   # not a tuple: outside the FIFO bound
        fn = cache.get(key) if kind == "input" else None
        if fn is None:
            fn = compile_function(ca.Function(f"sim_ode_{kind}", [s, x, u], [ode]))
            if kind == "input":
                cache[key] = fn
        self.compiled_used = True
        return fn(s, x, u)

    def _call(self, F, x0, U):
        cb = self.callback
        if cb is not None:
            cb.bad_t = None
        if self.method == "radau":
            return self._call_radau(F, x0, U)
        try:
            X = np.array(F(x0=x0, u=U)["xf"]).T
        except RuntimeError as exc:
            if cb is not None and cb.error is not None:
                raise cb.error
            if cb is not None and cb.bad_t is not None:
                return None, f"{cb.label} returned NaN or Inf at t = {cb.bad_t:.6g} s"
            return None, _reason(str(exc))
        st = F.stats()
        self.steps += int(st.get("nsteps", st.get("n_steps", st.get("n_call_step", 0))))
        return X, None

    def _radau_march(self, kind, K, groups=1):
        """The Radau march (pieces cached per model for prescribed torques, per run else)."""
        from .radau import simulate_march
        self.compiled_used |= self.compiled
        return simulate_march(self.model, kind, K, self.sub, self.limits, self.callback,
                              self.compiled, self.model.cache("simulation") if kind == "input"
                              else self.__dict__, groups)

    def _call_radau(self, F, x0, U):
        """One call of the Radau march; a single interval whose Newton iteration does not
        converge is retried with 2, 4, … 64 times more steps (and factorizations)."""
        from .radau import NEWTON_LIMIT
        for k in range(7 if U.shape[1] == 1 else 1):
            if k:
                F = self._radau_march(self._kind, 1, 2 ** k)
            out = F(x0=x0, u=U)
            worst = float(np.max(np.nan_to_num(np.array(out["newton"]), nan=np.inf)))
            self.steps += self.sub * 2 ** k * int(np.count_nonzero(U[0] > 0))
            if worst <= NEWTON_LIMIT:
                return np.array(out["xf"]).T, None
        return None, ("the dynamics gave NaN or Inf" if not np.isfinite(worst) else
                      f"the Newton iteration did not converge (relative increment {worst:.1e} "
                      f"> {NEWTON_LIMIT:g}, also with 64 times smaller steps)")

    def march(self, kind, K, t, x0, tau0, slope, embed=None):
        """States at t[0], t[1], … (to the end or the last good sample) with the torque
        τ0 + σ t on each interval of the grid t."""
        N, nu, h = t.size - 1, self.model.n_joints, np.diff(t)
        rows, k, self._kind = [np.asarray(x0, float)], 0, kind
        F = self.integrator(kind, K)
        while k < N and self.failure is None:
            n = min(K, N - k)
            U = np.zeros((2 + 2 * nu, K))
            U[0, :n] = h[k:k + n]
            U[1, :] = t[k + n]  # padding intervals: h = 0, time frozen at the chunk end
            U[1, :n] = t[k:k + n] - h[k:k + n] * np.arange(n)
            U[2:2 + nu, :n], U[2 + nu:, :n] = tau0[k:k + n].T, slope[k:k + n].T
            X, why = self._call(F, rows[-1], U)
            if X is None:  # replay interval by interval to locate the failure
                F1, X = self.integrator(kind, 1), []
                for i in range(n):
                    Ui = U[:, i:i + 1].copy()
                    Ui[1] = t[k + i]  # the one-interval integrator starts at s = 0
                    Xi, why = self._call(F1, X[-1] if X else rows[-1], Ui)
                    if Xi is None:
                        self.failure = (f"integrator failed between t = {t[k + i]:.6g} s and "
                                        f"t = {t[k + i + 1]:.6g} s: {why}")
                        break
                    X.append(Xi[0])
                X = np.array(X).reshape(-1, rows[0].size)
            X = X[:n]
            bad = self.check(embed(X) if embed else X, t[k + 1:k + 1 + X.shape[0]])
            if bad is not None:
                X, self.failure = X[:bad[0]], bad[1]
            rows.extend(X)
            k += n
        return np.array(rows)


def _chunk(n):
    """Intervals per integrator call: a sixteenth of the run, so that a blow-up is caught early
    and a failure is replayed over a short span only."""
    return max(1, min(n, math.ceil(n / 16)))


# ------------------------------------------------------------------------------ simulate
def simulate(model, t_final, x0=None, torque=None, controller=None, joint_motion=None,
             output_dt=None, method="cvodes", rtol=1e-8, atol=1e-10, control_period=None,
             hold="zoh", step_size=None, saturate=False, max_deflection=None, compiled=False):
    """Simulate the arm forward in time.

    Parameters
    ----------
    model : FlexibleArmModel
        The model.
    t_final : float
        Final time (s), > 0.
    x0 : array_like, optional
        None: at rest at zero joint angles in the static equilibrium under gravity (the joints
        are then released unless a torque holds them).  ``n_joints`` values: joint angles, at
        rest in the static equilibrium there.  ``nq`` values: coordinates q, zero rates.
        ``nx`` values: the full state [q; q̇].
    torque : float, array_like, tuple or callable, optional
        Joint torques (N m): None (zero); a constant (scalar or one per joint); samples
        ``(times, values)`` held by ``hold``; or ``torque(t, x)`` evaluated continuously.
    controller : callable or object, optional
        ``controller(t, x) -> torque``; its ``reset()``, if any, is called first.  With
        ``control_period`` it is evaluated at t = k*period only and its output held (zero-order
        hold, as a digital controller); otherwise continuously.
    joint_motion : callable or tuple, optional
        ``joint_motion(t) -> (angles, rates, accelerations)`` prescribes every joint; or
        samples ``(times, angles)`` (at least 4, from t <= 0), interpolated by a C² cubic
        spline evaluated inside the integrator (much faster than a Python callable), the last
        pose held after the last sample; or a ``casadi.Function`` t → [angles; rates;
        accelerations], also evaluated inside the integrator (e.g.
        ``profiles.spin_up(..., casadi=True)``).  The
        elastic coordinates obey M_ee a_e = −f_e − M_ej θ̈ and ``res.tau`` is the drive torque,
        the joint rows of M a + f.  The output holds the prescribed joint states; the initial
        elastic state comes from ``x0`` (None: static equilibrium at the initial angles).
    output_dt : float, optional
        Output spacing (s), default ``max(1e-3, t_final/2000)``.  The grid has
        N = ceil(t_final/output_dt) equal intervals.  Torque sample times and control instants
        are integration breakpoints but are not reported.
    method : {'cvodes', 'adams', 'idas', 'rosenbrock', 'rk4', 'radau'}, optional
        Adaptive: 'cvodes' (default; variable-order BDF, stiff, exact Jacobian), 'adams'
        (CVODES Adams-Moulton: fewer steps when undamped high modes, not stiffness, limit the
        step) and 'idas' (BDF); they resolve every finite-element mode to ``rtol``.  Fixed
        step ``step_size``: 'rosenbrock' (linearly implicit, L-stable, order 5) damps modes
        with ω·step ≫ 1 numerically and may fail on violent transients; 'rk4' (explicit) is
        only for non-stiff models (ω_max·step < 2.8); 'radau' (:mod:`flexarm_ocp.radau`:
        Radau IIA, order 5, L-stable, on the implicit equations; with ``compiled=True`` the
        fastest method here, seed arm 8 elements 10 s at 1 ms: 0.2 s, tip within 3e-6 m).
        The fixed-step methods resolve the modes their step resolves and damp the others;
        where those carry much energy (the default start below: released from the static
        equilibrium) that changes the motion, so check against an adaptive run.  'radau'
        retries an interval whose Newton iteration does not converge with up to 64 times
        smaller steps; it cannot call Python (no ``torque(t, x)``, no continuous controller).
    rtol, atol : float, optional
        Tolerances of the adaptive methods.
    control_period : float, optional
        Sampling period (s) of ``controller``.
    hold : {'zoh', 'linear'}, optional
        Hold of torque samples; before the first and after the last sample the end value is
        held.  With 'zoh' the torque reported at a sample time is the new value.
    step_size : float, optional
        Step of the fixed-step methods (s); default ``min(1e-3, output spacing)``.
    saturate : bool, optional
        Clip applied torques to the links' ``torque_limit`` (default False: unlimited).
    max_deflection : float, optional
        Blow-up threshold (m) on every elastic nodal deflection; default each link's length.
    compiled : bool, optional
        Evaluate the right-hand side and its Jacobian as C compiled with the system compiler
        (:mod:`flexarm_ocp.compiled`; cached on disk, about 1 s to compile at 8 elements the
        first time): 2.3× faster on the seed arm at 8 elements.  A right-hand side that calls
        Python — torque(t, x), a continuous controller, a callable joint motion — is not
        compiled (a digital controller's is: the controller runs between integrator calls).
        ``stats["compiled"]`` says whether compiled code ran.

    Returns
    -------
    SimulationResult
        ``success`` is False when the integrator failed or the state blew up (non-finite, or a
        nodal deflection beyond the threshold); the samples before are kept and ``message``
        says when and why.  With a digital controller the last sample reports the torque held
        over the last period.

    Raises
    ------
    ModelInputError
        For invalid arguments, with a one-line message.
    """
    wall0 = time.perf_counter()
    if not all(hasattr(model, a) for a in ("forward_dynamics", "implicit_dynamics", "nx")):
        raise _err(f"model = {model!r} is not allowed: must be a FlexibleArmModel")
    T = _positive(t_final, "t_final")
    dt = max(1e-3, T / 2000) if output_dt is None else _positive(output_dt, "output_dt")
    if method not in METHODS:
        raise _err(f"method = {method!r} is not allowed: use one of {', '.join(METHODS)}")
    rtol, atol = _positive(rtol, "rtol"), _positive(atol, "atol")
    given = [n for n, v in (("torque", torque), ("controller", controller),
                            ("joint_motion", joint_motion)) if v is not None]
    if len(given) > 1:
        raise _err(f"give at most one of torque, controller and joint_motion, not {given}")
    for what, fn in (("controller(t, x)", controller), ("joint_motion(t)", joint_motion)):
        if what[0] == "j" and isinstance(fn, tuple):
            continue  # joint-motion samples, checked below
        if fn is not None and not callable(fn):
            raise _err(f"{what.split('(')[0]} must be callable as {what}")
    if control_period is not None:
        control_period = _positive(control_period, "control_period")
        if controller is None:
            raise _err("control_period needs a controller")
    if hold not in ("zoh", "linear"):
        raise _err(f"hold = {hold!r} is not allowed: use 'zoh' or 'linear'")
    dmax = None if max_deflection is None else _positive(max_deflection, "max_deflection")
    grid = np.linspace(0.0, T, max(1, math.ceil(T / dt - 1e-9)) + 1)
    sub = 1
    if method in _FIXED:
        step = min(1e-3, grid[1]) if step_size is None else _positive(step_size, "step_size")
        sub = max(1, math.ceil(grid[1] / step - 1e-9))  # fixed steps per output interval
    nu, nq = model.n_joints, model.nq
    if method == "radau":
        from .radau import check_allowed
        check_allowed(model, torque, controller, control_period, joint_motion)
    limits = model.torque_limits
    sat = (lambda v: np.clip(v, -limits, limits)) if saturate else (lambda v: v)
    run = _Runner(model, method, rtol, atol, sub, limits if saturate else None,
                  _blowup_check(model, dmax), compiled=bool(compiled))
    zeros = np.zeros((grid.size - 1, nu))
    if joint_motion is not None:
        if isinstance(joint_motion, ca.Function):
            jm, run.callback = _motion_function(joint_motion, nu)
        elif callable(joint_motion):
            def flat(t):
                return np.concatenate([np.atleast_1d(np.asarray(v, float)).ravel()
                                       for v in joint_motion(t)])
            jm = _vector_fn(flat, 3 * nu, "joint_motion(t)")
            run.callback = _PyFunction("joint_motion(t)", jm, 0, 3 * nu)
        else:
            jm, run.callback = _motion_samples(joint_motion, nu)
        x0 = _initial_state(model, x0, _checked(jm, (0.0,), "joint_motion(t)")[:nu])
        e = model.elastic_indices
        Xe = run.march("joint", _chunk(grid.size - 1), grid, np.r_[x0[e], x0[nq + e]], zeros,
                       zeros, embed=lambda X: _embed(model, X, e))
        n_out = Xe.shape[0]
        if isinstance(run.callback, _PyFunction):
            P = np.array([jm(ti) for ti in grid[:n_out]]).reshape(-1, 3 * nu)
        else:  # spline samples: one mapped evaluation
            P = np.array(run.callback.fn.map(n_out)(grid[None, :n_out])).T
        x = _embed(model, Xe, e, P)
        tau = _drive_torque(model, x, Xe, P, e)
    elif controller is not None and control_period is not None:
        if hasattr(controller, "reset"):
            controller.reset()
        x0 = _initial_state(model, x0)
        ctrl = _vector_fn(controller, nu, "controller(t, x)")
        tc = np.arange(0.0, T * (1 - 1e-12), control_period)
        g, mask = _merge(grid, tc)
        starts = np.searchsorted(g, tc - 2e-9 * T)  # instants were snapped within 1e-9 T
        ends = np.append(starts[1:], g.size - 1)
        K = int(np.max(ends - starts))
        X, held = [x0], np.zeros((g.size, nu))
        for k0, k1 in zip(starts, ends):  # one integrator call per control period
            u = sat(ctrl(float(g[k0]), X[-1]))
            if not np.all(np.isfinite(u)):
                run.failure = f"controller(t, x) returned NaN or Inf at t = {g[k0]:.6g} s"
                break
            held[k0:k1 + 1] = u
            rows = run.march("input", K, g[k0:k1 + 1], X[-1], np.tile(u, (k1 - k0, 1)),
                             np.zeros((k1 - k0, nu)))
            X.extend(rows[1:])
            if run.failure:
                break
        n = len(X)
        x, tau = np.array(X)[mask[:n]], held[:n][mask[:n]]
    elif controller is not None or callable(torque):
        what = "controller(t, x)" if controller is not None else "torque(t, x)"
        fn = _vector_fn(controller if controller is not None else torque, nu, what)
        if hasattr(controller, "reset"):
            controller.reset()
        x0 = _initial_state(model, x0)
        _checked(fn, (0.0, x0), what)
        run.callback = _PyFunction(what, fn, model.nx, nu)
        x = run.march("callback", _chunk(grid.size - 1), grid, x0, zeros, zeros)
        tau = np.array([sat(fn(ti, xi)) for ti, xi in zip(grid, x)]).reshape(-1, nu)
    else:
        x0 = _initial_state(model, x0)
        times, vals = _torque_samples(torque, nu, hold)
        g, mask = _merge(grid, times)
        tau0, slope = _interval_torque(g, times, sat(vals), hold)
        X = run.march("input", _chunk(g.size - 1), g, x0, tau0, slope)
        seg = np.minimum(np.arange(len(X)), g.size - 2)  # the last point: the last interval
        tau_all = tau0[seg] + slope[seg] * g[:len(X), None]
        x, tau = X[mask[:len(X)]], tau_all[mask[:len(X)]]
    ok = run.failure is None
    stats = {"method": method, "rtol": rtol, "atol": atol, "build_time": run.build_time,
             "compiled": run.compiled_used,
             "step_size": grid[1] / sub if method in _FIXED else None}
    t_out = grid[:x.shape[0]]
    return SimulationResult.from_model(model, t_out, x, tau, success=ok,
                                       message=f"reached t = {T:g} s" if ok else run.failure,
                                       wall_time=time.perf_counter() - wall0,
                                       steps=run.steps or t_out.size, stats=stats)


def _embed(model, Xe, e, P=None):
    """Full states from elastic states (and prescribed joint states P = [θ, θ̇, θ̈])."""
    nq, nu, j = model.nq, model.n_joints, model.joint_indices
    x = np.zeros((Xe.shape[0], model.nx))
    x[:, e], x[:, nq + e] = Xe[:, :e.size], Xe[:, e.size:]
    if P is not None:
        x[:, j], x[:, nq + j] = P[:, :nu], P[:, nu:2 * nu]
    return x


def _drive_torque(model, x, Xe, P, e):
    """τ = joint rows of M a + f with a = [θ̈ prescribed; a_e solved]."""
    n, nu = x.shape[0], model.n_joints
    ae = np.array(_driven_acceleration(model).map(n)(np.hstack([Xe, P]).T)).T
    a = np.zeros((n, model.nq))
    a[:, model.joint_indices], a[:, e] = P[:, 2 * nu:], ae
    r = np.array(model.implicit_dynamics.map(n)(x.T, a.T, np.zeros((nu, n)))).T
    return r[:, model.joint_indices]
