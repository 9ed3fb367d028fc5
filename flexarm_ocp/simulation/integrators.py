"""The integrators of :func:`~flexarm_ocp.simulation.driver.simulate` behind one interface
(docs/formulation.md §F9) and the accelerations they integrate.

The model M(q) q̈ + f(q, q̇) = B τ is integrated as ẋ = [q̇; a] with a = M⁻¹(B τ − f), solved
numerically (sparse LDL) inside CasADi, without a symbolic inverse (docs/formulation.md §F5).
Stiff integrators need ∂ẋ/∂x; since the residual R(y, a) = M a + f − B τ is linear in a, the
implicit function theorem gives ∂a/∂y = −M⁻¹ ∂R/∂y at the solved a: one factorization and a few
back-substitutions, about ten times cheaper than differentiating through the solve.  CasADi
gets it as a custom Jacobian.

Time is normalized per output interval: interval [t_k, t_k + h_k] is the unit interval
s ∈ [j, j+1] of its chunk, t = c + h s, dx/ds = h ẋ.  One integrator with the output grid
s = 1..K then serves every chunk of K intervals of any lengths; (h, c) and the torque, affine in t
on each interval (τ = τ0 + σ t), are its piecewise-constant input u.  On a uniform grid u does not
change between outputs, so the integrator is not restarted there.

Every integrator (:class:`CasadiMarch`, :class:`RadauMarch`,
:class:`~flexarm_ocp.simulation.radau5.AdaptiveRadauMarch`) is a
:class:`~flexarm_ocp.simulation.marching.March` and offers what
:func:`~flexarm_ocp.simulation.marching.march_chunks` uses: ``build(kind, K, callback)``
gives a function of (x0, U) over K output intervals, ``run``
calls it and returns the states or a failure reason, and ``steps``, ``build_time`` and
``compiled_used`` count the work.  ``kind`` is 'input' (the torque is the affine input u),
'callback' (a Python ``torque(t, x)``) or 'joint' (prescribed joints, elastic states only).
:func:`integrator_class` is the one place that turns a method name into its integrator.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..core.errors import ModelInputError
from ..core.validation import one_line, one_of
from ..numerics.compiling import compile_function
from . import radau
from .callables import PyFunction, compilable
from .marching import March
from .radau5 import AdaptiveRadauMarch

#: method name -> (CasADi plugin, extra options)
METHODS = {"cvodes": ("cvodes", {}), "adams": ("cvodes", {"linear_multistep_method": "adams"}),
           "idas": ("idas", {}), "rosenbrock": ("rosenbrock", {}),
           "rk4": ("erk", {"method": "rk4"}), "radau": ("radau", {}), "radau5": ("radau5", {})}
#: most steps of CVODES/IDAS in one output interval
MAX_STEPS = 100000


# ----------------------------------------------------------------- CasADi building blocks
def acceleration_function(name, y, a, r):
    """The accelerations solving r(y, a) = 0, with the implicit-function Jacobian.

    Parameters
    ----------
    name : str
        Function name.
    y : casadi.SX
        Arguments (states, inputs).
    a : casadi.SX
        Accelerations; ``r`` must be linear in them.
    r : casadi.SX
        Residual r(y, a).

    Returns
    -------
    casadi.Function
        MX function y -> a, solved by sparse LDL, with the custom Jacobian
        ∂a/∂y = −(∂r/∂a)⁻¹ ∂r/∂y (y, a) (implicit function theorem, docs/formulation.md §F5).
    """
    A = ca.Function(name + "_A", [y], [ca.jacobian(r, a)])
    r0 = ca.Function(name + "_r0", [y], [ca.substitute(r, a, ca.SX.zeros(a.shape))])
    dr = ca.Function(name + "_dr", [y, a], [ca.jacobian(r, y)])
    ym, out = ca.MX.sym("y", y.numel()), ca.MX.sym("out_a", a.numel())
    Am = A(ym)
    jac = ca.Function("jac_" + name, [ym, out], [-ca.solve(Am, dr(ym, out), "ldl")],
                      ["y", "out_a"], ["jac_a_y"])
    return ca.Function(name, [ym], [ca.solve(Am, -r0(ym), "ldl")], ["y"], ["a"],
                       {"custom_jacobian": jac, "jac_penalty": 0})


def forward_acceleration(model):
    """The accelerations of the free arm (built once per model).

    Parameters
    ----------
    model : FlexibleArmModel
        The model.

    Returns
    -------
    casadi.Function
        a(y), y = [x; τ], see :func:`acceleration_function`.
    """
    c = model.cache("simulation")
    if "acc" not in c:
        a = ca.SX.sym("a", model.nq)
        r = model.implicit_dynamics(model.x, a, model.tau)
        c["acc"] = acceleration_function("acc", ca.vertcat(model.x, model.tau), a, r)
    return c["acc"]


def driven_acceleration(model):
    """The elastic accelerations with every joint prescribed (built once per model).

    They solve the elastic rows M_ee a_e = −f_e − M_ej θ̈ (B τ has no elastic rows).

    Parameters
    ----------
    model : FlexibleArmModel
        The model.

    Returns
    -------
    casadi.Function
        a_e(y), y = [q_e; q̇_e; θ; θ̇; θ̈], see :func:`acceleration_function`.
    """
    c = model.cache("simulation")
    if "acc_driven" not in c:
        e, nj = model.elastic_indices, model.n_joints
        xe, ae = ca.SX.sym("xe", 2 * e.size), ca.SX.sym("ae", e.size)
        th, dth, ddth = (ca.SX.sym(s, nj) for s in ("th", "dth", "ddth"))
        q, dq = model.compose(th, xe[:e.size]), model.compose(dth, xe[e.size:])
        acc = model.compose(ddth, ae)
        r = model.implicit_dynamics(ca.vertcat(q, dq), acc, ca.SX.zeros(nj))[e]
        c["acc_driven"] = acceleration_function("acc_driven", ca.vertcat(xe, th, dth, ddth),
                                                ae, r)
    return c["acc_driven"]


def failure_reason(text):
    """One readable line from a CasADi/SUNDIALS error message.

    Parameters
    ----------
    text : str
        The error message.

    Returns
    -------
    str
    """
    for code, msg in (("TOO_MUCH_WORK", f"more than {MAX_STEPS} steps in one output interval"),
                      ("CONV_FAIL", "the Newton iteration did not converge"),
                      ("ERR_FAIL", "the error test failed repeatedly (step size too small)"),
                      ("RHSFUNC", "the dynamics gave NaN or Inf"),
                      ("RES_FAIL", "the dynamics gave NaN or Inf"),
                      ("REP_RES_ERR", "the dynamics gave NaN or Inf"),
                      ("LSETUP_FAIL", "the Newton matrix could not be factorized (the state "
                                      "diverged or the Jacobian is singular)"),
                      ("ILL_INPUT", "the state or its rates are beyond floating point range"),
                      ("Evaluation failed", "the dynamics gave NaN or Inf (the state diverged)")):
        if code in text:
            return msg
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()] or ["unknown error"]
    return lines[-1].split(": ", 1)[-1][:160]


#: a weighted rate |h ẋ| / (atol + rtol |x|) beyond which SUNDIALS' error norms overflow (they
#: square it: IDAS then loops in its initial-condition search, CVODES takes steps of size 0)
RATE_LIMIT = 1e100


# --------------------------------------------------------------------- the integrators
class _Chunk:
    """A CasADi integrator over K output intervals and its rate function (s, x, u) -> h ẋ
    (None: no overflow check)."""

    def __init__(self, integrator, rate, K):
        self.integrator, self.rate, self.K = integrator, rate, K


class CasadiMarch(March):
    """The CasADi integrators (``ca.integrator``): cvodes, adams, idas, rosenbrock and rk4.

    Parameters are those of :class:`March`.
    """

    cache_bound = 16

    @staticmethod
    def fixed_step(method):
        """Whether ``method`` takes fixed steps (``step_size``): all but CVODES and IDAS.

        Parameters
        ----------
        method : str
            A key of :data:`METHODS`.

        Returns
        -------
        bool
        """
        return METHODS[method][0] not in ("cvodes", "idas")

    def _build(self, kind, K, callback):
        m, nu = self.model, self.model.n_joints
        s, u = ca.MX.sym("s"), ca.MX.sym("u", 2 + 2 * nu)
        t = u[1] + u[0] * s  # t = c + h s
        if kind == "joint":
            ne = m.elastic_indices.size
            x = ca.MX.sym("x", 2 * ne)
            xdot = ca.vertcat(x[ne:], driven_acceleration(m)(ca.vertcat(x, callback(t))))
        else:
            x = ca.MX.sym("x", m.nx)
            tau = callback(t, x) if kind == "callback" else u[2:2 + nu] + u[2 + nu:] * t
            if self.limits is not None:
                tau = ca.fmin(ca.fmax(tau, -self.limits), self.limits)
            xdot = ca.vertcat(x[m.nq:], forward_acceleration(m)(ca.vertcat(x, tau)))
        ode = u[0] * xdot
        if self.compiled and compilable(callback):
            ode = self._compiled_ode(kind, s, x, u, ode)
        plugin, opts = METHODS[self.method]
        opts = dict(opts, show_eval_warnings=False)
        rate = None
        if plugin in ("cvodes", "idas"):
            opts.update(reltol=self.rtol, abstol=self.atol, max_num_steps=MAX_STEPS,
                        disable_internal_warnings=True, linear_solver="csparse")  # sparse LU
            rate = ca.Function(f"rate_{kind}", [s, x, u], [ode])
        else:
            opts["step_size"] = 1.0 / self.sub
        return _Chunk(ca.integrator(f"sim_{kind}_{K}", plugin,
                                    {"t": s, "x": x, "u": u, "ode": ode}, 0.0,
                                    [float(k) for k in range(1, K + 1)], opts), rate, K)

    def _compiled_ode(self, kind, s, x, u, ode):
        """The right-hand side as compiled C (cached per model for prescribed torques)."""
        cache = self.model.cache("simulation")
        key = f"compiled {kind} {self.limits is None}"   # not a tuple: outside the FIFO bound
        fn = cache.get(key) if kind == "input" else None
        if fn is None:
            fn = compile_function(ca.Function(f"sim_ode_{kind}", [s, x, u], [ode]))
            if kind == "input":
                cache[key] = fn
        return fn(s, x, u)

    def _run(self, F, x0, U, kind, callback):
        why = None if F.rate is None else self._diverging(F.rate, x0, U)
        if why is None:
            try:
                X = np.array(F.integrator(x0=x0, u=U)["xf"]).T
            except RuntimeError as exc:
                self._count(F)   # the steps of the failed call were taken too
                why = failure_reason(str(exc))
        if why is not None:   # the user's callable first: its exception, or its NaN
            if callback is not None and callback.error is not None:
                raise callback.error
            if callback is not None and callback.bad_t is not None:
                return None, f"{callback.label} returned NaN or Inf at t = {callback.bad_t:.6g} s"
            return None, why
        st = self._count(F)
        if "tcur" in st and not st["tcur"] >= F.K * (1 - 1e-9):   # SUNDIALS did not advance
            return None, "the integrator could not advance (the rates are beyond its range)"
        return X, None

    def _count(self, F):
        """Add the steps of the last call to :attr:`steps`; its stats."""
        try:
            st = F.integrator.stats()
        except RuntimeError:
            return {}
        self.steps += int(st.get("nsteps", st.get("n_steps", st.get("n_call_step", 0))))
        return st

    def _diverging(self, rate, x0, U):
        """Why SUNDIALS cannot start the chunk: rates whose weighted norm overflows."""
        with np.errstate(over="ignore", invalid="ignore"):
            r = np.abs(np.array(rate(0.0, x0, U[:, 0])).ravel())
            w = r / (self.atol + self.rtol * np.abs(x0))
        if not np.all(np.isfinite(r)):
            return "the dynamics gave NaN or Inf"
        if np.max(w, initial=0.0) > RATE_LIMIT:
            return (f"the state diverges at once: its rates of change reach "
                    f"{np.max(r) / max(U[0, 0], 1e-300):.3g} per second, beyond what the "
                    "integrator can represent")
        return None


class RadauMarch(March):
    """The fixed-step Radau IIA march of :mod:`flexarm_ocp.simulation.radau`.

    A single interval whose Newton iteration does not converge is retried with 2, 4, … 64 times
    more steps (and factorizations).  Parameters are those of :class:`March`.
    """

    check_allowed = staticmethod(radau.check_allowed)
    #: most steps per output interval: they are unrolled into one graph
    max_substeps = 1000
    #: most steps per call: CasADi notices Ctrl-C only between calls of the march graph
    #: (measured 0.3 ms a step at 8 elements, exact stiffening, not compiled)
    steps_per_call = 1000

    def __init__(self, model, method, rtol, atol, sub, limits=None, compiled=False):
        super().__init__(model, method, rtol, atol, sub, limits, compiled)
        self._pieces = {}  # step and factorization functions of this run (kinds but 'input')

    def chunk(self, n):
        """Intervals per call: a sixteenth of the run, at most :attr:`steps_per_call` steps.

        Parameters
        ----------
        n : int
            Intervals of the run.

        Returns
        -------
        int
        """
        return max(1, min(super().chunk(n), self.steps_per_call // self.sub))

    @staticmethod
    def fixed_step(method):
        """Always True: Radau IIA takes fixed steps.

        Parameters
        ----------
        method : str
            'radau'.

        Returns
        -------
        bool
        """
        return True

    def _build(self, kind, K, callback, groups=1):
        """The march (its pieces cached per model for prescribed torques, per run else)."""
        if isinstance(callback, PyFunction):
            raise ModelInputError(one_line(
                f"method = 'radau' cannot evaluate {callback.label} (Python): it does not "
                "trace into CasADi (see the warning); give joint motion as samples, a "
                "casadi.Function or a function of numpy/casadi operations; or use an "
                "adaptive method"))
        cache = self.model.cache("simulation") if kind == "input" else self._pieces
        return radau.simulate_march(self.model, kind, K, self.sub, self.limits, callback,
                                    self.compiled, cache, groups)

    def _run(self, F, x0, U, kind, callback):
        for k in range(7 if U.shape[1] == 1 else 1):
            if k:
                F = self._build(kind, 1, callback, 2 ** k)
            out = F(x0=x0, u=U)
            worst = float(np.max(np.nan_to_num(np.array(out["newton"]), nan=np.inf)))
            X = np.array(out["xf"]).T
            if not np.all(np.isfinite(X)):   # the increments' test passes NaN stage velocities
                worst = np.inf
            self.steps += self.sub * 2 ** k * int(np.count_nonzero(U[0] > 0))
            if worst <= radau.NEWTON_LIMIT:  # read here: tests may lower it
                return X, None
        return None, ("the Newton iteration diverged (NaN or Inf), also with 64 times smaller "
                      "steps" if not np.isfinite(worst) else
                      f"the Newton iteration did not converge (relative increment {worst:.1e} "
                      f"> {radau.NEWTON_LIMIT:g}, also with 64 times smaller steps)")


def integrator_class(method):
    """The integrator of a method name.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.

    Returns
    -------
    type
        :class:`RadauMarch` for 'radau', :class:`~flexarm_ocp.simulation.radau5.AdaptiveRadauMarch`
        for 'radau5', :class:`CasadiMarch` for the others.

    Raises
    ------
    ModelInputError
        For an unknown method.
    """
    one_of(method, "method", METHODS)
    return {"radau": RadauMarch, "radau5": AdaptiveRadauMarch}.get(method, CasadiMarch)

