"""Model predictive control (flexarm_ocp.control.mpc, docs/formulation.md §F12,
docs/validation.md §V32)."""
import json
import warnings

import numpy as np
import pytest
import scipy.linalg
from battery import judge

import flexarm_ocp as fa
from flexarm_ocp.control.mpc import mpc
from flexarm_ocp.control.weights import default_torque_rate_tolerance, link_tip_rows

T = 2e-3


@pytest.fixture(scope="module")
def lab2():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fa.FlexibleArmModel("lab-rig", modes=2)


def _riccati_gain(model, eq, T):
    """Independent reference: the augmented sampled LQR gain [K, K_τ] from SciPy's DARE on
    the ZOH discretization (expm) of the exact linearization, Bryson weights of fa.lqr."""
    sys = fa.linearize(model, eq)
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    nx, nu = B.shape
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((nu, nx + nu))]]) * T)
    Ad, Bd = E[:nx, :nx], E[:nx, nx:]
    des = fa.lqr(model, eq, control_period=T)      # only for the weights Q, R
    rate = default_torque_rate_tolerance(model, eq.x)
    Phi = np.block([[Ad, Bd], [np.zeros((nu, nx)), np.eye(nu)]])
    Gam = np.vstack([Bd, np.eye(nu)])
    Qa = scipy.linalg.block_diag(des.Q * T, des.R * T)
    Rd = np.diag(1 / rate**2) / T
    P = scipy.linalg.solve_discrete_are(Phi, Gam, Qa, Rd)
    return np.linalg.solve(Rd + Gam.T @ P @ Gam, Gam.T @ P @ Phi), Ad, Bd


@pytest.mark.parametrize("arm", ["lab-rig", "two-link"])
def test_unconstrained_mpc_is_the_lqr_gain(arm):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = fa.FlexibleArmModel(arm, modes=2)
    eq = model.static_equilibrium(np.full(model.n_joints, 0.2))
    Ka, _, _ = _riccati_gain(model, eq, T)
    ctrl = mpc(model, eq, horizon=80, torque_limit=np.inf)
    rng = np.random.default_rng(3)
    scale = np.concatenate([np.full(model.nq, 1e-2), np.full(model.nq, 1e-1)])
    for _ in range(4):
        ctrl.reset()
        dx = rng.standard_normal(model.nx) * scale
        u = ctrl(0.0, eq.x + dx)
        ref = eq.tau - Ka[:, :model.nx] @ dx       # δτ_{-1} = 0 after reset
        assert np.allclose(u, ref, rtol=1e-6, atol=1e-6 * np.abs(ref - eq.tau).max())
        # second sample: the held torque enters through K_τ
        dx2 = rng.standard_normal(model.nx) * scale
        u2 = ctrl(T, eq.x + dx2)
        prev = u - eq.tau
        ref2 = eq.tau + prev - Ka @ np.concatenate([dx2, prev])
        assert np.allclose(u2, ref2, rtol=1e-6, atol=1e-6 * np.abs(ref2 - eq.tau).max())
    assert ctrl.failures == 0


def _linear_loop(ctrl, model, eq, x0, steps):
    """The closed loop on the exact ZOH discretization of the prediction model: the states
    at the samples, where MPC's constraints are posed."""
    sys = fa.linearize(model, eq)
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    nx, nu = B.shape
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((nu, nx + nu))]]) * T)
    ctrl.reset()
    dx, X, U = x0 - eq.x, [], []
    for k in range(steps):
        u = ctrl(k * T, eq.x + dx)
        X.append(dx.copy())
        U.append(u)
        dx = E[:nx, :nx] @ dx + E[:nx, nx:] @ (u - eq.tau)
    return np.array(X), np.array(U)


def test_torque_rate_and_deflection_constraints_hold(lab2):
    eq = lab2.static_equilibrium([0.0])
    x0 = lab2.static_equilibrium([np.radians(30)]).x
    free = mpc(lab2, eq, torque_limit=np.inf)
    Xf, Uf = _linear_loop(free, lab2, eq, x0, 400)
    c = link_tip_rows(lab2)[0]
    peak_free = np.abs(Xf @ c).max()
    lim, rate, bound = 0.03, 2.0, 0.5 * peak_free
    assert np.abs(Uf).max() > 1.5 * lim          # the constraints will be active
    # a budget no loaded machine overruns: this test is about the constraints (a step past its
    # deadline applies the fallback, which need not keep the rate limit: test_mpc_realtime.py)
    ctrl = mpc(lab2, eq, torque_limit=lim, torque_rate_limit=rate, deflection_limit=bound,
               solver=fa.MPCSolver(deadline=1.0))
    X, U = _linear_loop(ctrl, lab2, eq, x0, 400)
    assert ctrl.failures == 0 and ctrl.timing()["fallbacks"] == 0
    assert np.abs(U).max() <= lim * (1 + 1e-9)
    assert np.abs(U).max() >= lim * (1 - 1e-9)   # active
    du = np.abs(np.diff(np.vstack([eq.tau, U]), axis=0)) / T
    assert du.max() <= rate * (1 + 1e-6)
    assert du.max() >= rate * (1 - 1e-6)         # active
    d = np.abs(X @ c)
    assert d.max() <= bound * (1 + 1e-6)
    assert d.max() >= bound * (1 - 1e-3)          # active
    assert max(ctrl.log_slack) < 1e-6
    assert np.abs(X[-1, 0]) < 0.05 * np.radians(30)   # and it still gets there


def test_start_beyond_the_deflection_bound_is_handled_softly(lab2):
    eq = lab2.static_equilibrium([0.0])
    c = link_tip_rows(lab2)[0]
    bound = 1e-3
    x0 = eq.x.copy()
    e = lab2.elastic_indices[0]
    x0[e] = 3 * bound / c[e]                      # tip already deflected by 3x the bound
    assert abs(c @ (x0 - eq.x)) == pytest.approx(3 * bound)
    ctrl = mpc(lab2, eq, torque_limit=0.05, deflection_limit=bound)
    X, U = _linear_loop(ctrl, lab2, eq, x0, 300)
    assert ctrl.failures == 0
    assert ctrl.log_slack[0] > 0.5                # the bound was relaxed, not the QP failed
    assert np.abs(U).max() <= 0.05 * (1 + 1e-9)
    d = np.abs(X @ c)
    late = np.nonzero(d > bound * (1 + 1e-6))[0]
    assert late.size and late.max() < 100         # back within the bound, and it stays
    assert max(ctrl.log_slack[150:]) < 1e-6


def test_mpc_bad_input(lab2):
    with pytest.raises(fa.ModelInputError, match="horizon"):
        mpc(lab2, horizon=0)
    with pytest.raises(fa.ModelInputError, match="kind"):
        mpc(lab2, kind="mpc")
    with pytest.raises(fa.ModelInputError, match="solver"):
        mpc(lab2, solver="cplex-nope")
    with pytest.raises(fa.ModelInputError, match="deflection_limit"):
        mpc(lab2, deflection_limit=-1.0)
    with pytest.raises(fa.ModelInputError, match="angle_limits"):
        mpc(lab2, [0.5], angle_limits=(-0.2, 0.2))
    with pytest.raises(fa.ModelInputError, match="torque_limit"):
        mpc(lab2, torque_limit=0.0)


def _closed_loops(arm, tl, bound, angle_tol, t_final):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = fa.FlexibleArmModel(arm)            # full, stiffened: not the prediction model
    eq = model.static_equilibrium([0.0])
    x0 = model.static_equilibrium([np.radians(30)]).x
    ref = fa.lqr(model, eq, control_period=T)
    ref.controller.limits = np.array([tl])        # clipped LQR with the same limit
    r_lqr = fa.simulate(model, t_final, x0=x0, controller=ref.controller, control_period=T)
    ctrl = fa.mpc(model, eq, torque_limit=tl, deflection_limit=bound,
                  angle_tolerance=np.radians(angle_tol))
    r_mpc = fa.simulate(model, t_final, x0=x0, controller=ctrl, control_period=T)
    return (ctrl, fa.step_metrics(r_mpc, model, eq), r_mpc,
            fa.step_metrics(r_lqr, model, eq), r_lqr)


@pytest.mark.slow
@pytest.mark.parametrize("arm, tl, bound, angle_tol", [("lab-rig", 0.05, 6e-3, 1.0),
                                                      ("paper", 30.0, 17e-3, 0.7)])
def test_mpc_beats_clipped_lqr_from_30deg(arm, tl, bound, angle_tol):
    ctrl, m, r, m_lqr, r_lqr = _closed_loops(arm, tl, bound, angle_tol, 3.0)
    assert r.success and r_lqr.success and ctrl.failures == 0
    assert np.abs(np.asarray(ctrl.log_u)).max() <= tl * (1 + 1e-9)
    assert np.abs(np.asarray(ctrl.log_u)).max() >= tl * (1 - 1e-6)   # the limit is active
    assert m_lqr["peak_tip_deflection_m"] > 1.1 * bound       # clipped LQR violates it
    # the full stiffened plant is not the 2-mode linear prediction: 1 % allowance
    assert m["peak_tip_deflection_m"] <= 1.01 * bound
    assert m["settling_time_s"] <= m_lqr["settling_time_s"]
    assert ctrl.spillover_radius <= 1 + 1e-7


def test_cli_mpc_json(tmp_path, capsys):
    out, _ = judge(["mpc", "lab-rig", "--modes", "2", "--goal", "0", "--simulate", "0.3",
                    "--offset", "10deg", "--torque-limit", "0.03", "--json"],
                   tmp_path, capsys, code=0)
    rep = json.loads(out)
    assert rep["closed_loop"]["peak_torque_Nm"] <= 0.03 * (1 + 1e-9)
    assert rep["closed_loop"]["torque_limit_excess_Nm"] == 0.0
    assert rep["solve_time"]["samples"] == 150
    assert rep["qp_failures"] == 0


@pytest.mark.parametrize("argv, says", [
    (["--horizon", "0"], ("--horizon", ">= 1")),
    (["--goal", "10deg,20deg"], ("--goal", "1 joints")),
    (["--deflection-limit", "-1"], ("--deflection-limit", "> 0")),
    (["--disturbance", "0.1"], ("--disturbance", "NM@T")),
    (["--disturbance", "0.1@1"], ("--disturbance", "--simulate")),
    (["--plot", "x.png"], ("--plot", "--simulate")),
    (["--simulate", "1", "--plot", "x.txt"], ("--plot", ".png")),
    (["--torque-limit", "0"], ("--torque-limit", "> 0")),
    (["--kind", "quadratic"], ("--kind", "linear")),
])
def test_cli_mpc_bad_input(argv, says, tmp_path, capsys):
    judge(["mpc", "lab-rig", "--modes", "2"] + argv, tmp_path, capsys, code=2, says=says)


def test_nmpc_first_move_near_the_goal_is_the_lqr_move(lab2):
    eq = lab2.static_equilibrium([0.0])
    Ka, _, _ = _riccati_gain(lab2, eq, T)
    ctrl = mpc(lab2, eq, kind="nmpc", torque_limit=np.inf)
    rng = np.random.default_rng(5)
    for _ in range(3):
        ctrl.reset()
        dx = rng.standard_normal(lab2.nx) * 1e-5
        u = ctrl(0.0, eq.x + dx)
        ref = eq.tau - Ka[:, :lab2.nx] @ dx
        # RK4 (one step per period here) against the exact ZOH of the reference
        assert np.allclose(u - eq.tau, ref - eq.tau, rtol=2e-3, atol=0)
    assert ctrl.failures == 0


def test_nmpc_respects_the_limits_in_the_nonlinear_loop(lab2):
    eq = lab2.static_equilibrium([0.0])
    x0 = lab2.static_equilibrium([np.radians(30)]).x
    lim, bound = 0.05, 6e-3
    ctrl = mpc(lab2, eq, kind="nmpc", torque_limit=lim, deflection_limit=bound)
    r = fa.simulate(lab2, 0.8, x0=x0, controller=ctrl, control_period=T, output_dt=T)
    assert r.success and ctrl.failures == 0
    u = np.asarray(ctrl.log_u)
    assert np.abs(u).max() <= lim * (1 + 1e-9) and np.abs(u).max() >= lim * (1 - 1e-6)
    d = np.abs(np.asarray(r.tip_deflection))
    # the plant is the prediction model: the bound holds at the samples to the QP tolerance
    assert d.max() <= bound * (1 + 1e-4)
    assert d.max() >= bound * (1 - 1e-2)          # active


@pytest.mark.slow
def test_mpc_tracks_a_plan():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = fa.FlexibleArmModel("lab-rig", elements=2, geometric_stiffening=True)
    p = fa.plan(model, goal=np.pi / 2, duration=0.5, intervals=40, verify=False,
                limits=fa.Limits(deflection=np.inf))   # a fast move to track: bends > 10 %
    assert p.success, p.message
    runs = {}
    for name, kw in (("tracked", {"reference": p}), ("regulated", {"goal": np.pi / 2})):
        c = fa.mpc(model, torque_limit=np.inf, **kw)
        r = fa.simulate(model, 1.0, x0=[0.0], controller=c, control_period=T, output_dt=T)
        xp, _ = p.sample(np.minimum(r.t, p.duration))
        runs[name] = (np.abs(r.x[:, 0] - xp[:, 0]).max(), abs(r.x[-1, 0] - np.pi / 2))
        assert r.success and c.failures == 0
    assert runs["tracked"][0] < 2e-3 < 0.02 * runs["regulated"][0], runs
    assert runs["tracked"][1] < 1e-3, runs


def test_mpc_with_a_kalman_estimator(lab2):
    eq = lab2.static_equilibrium([0.0])
    x0 = lab2.static_equilibrium([np.radians(10)]).x
    g = fa.lqg(lab2, eq, control_period=T)
    out = {}
    for name, est in (("estimated", g), ("full state", None)):
        c = fa.mpc(lab2, eq, estimator=est, torque_limit=0.05)
        r = fa.simulate(lab2, 2.0, x0=x0, controller=c, control_period=T)
        out[name] = fa.step_metrics(r, lab2, eq)["settling_time_s"]
        assert c.failures == 0
    assert out["estimated"] == pytest.approx(out["full state"], rel=0.05), out
    with pytest.raises(fa.ModelInputError, match="estimator"):
        fa.mpc(lab2, eq, estimator=fa.lqg(lab2, eq, control_period=1e-3))
