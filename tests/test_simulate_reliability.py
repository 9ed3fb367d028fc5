"""Reliability of simulate and `flexarm simulate`: honest failures, input tables read by name,
results kept, limits, progress, Ctrl-C in every integrator, steps (traced Python callables:
test_traced_callables.py)."""
import json
import os
import re
import signal
import threading
import time
import warnings

import numpy as np
import pytest
from battery import judge

from flexarm_ocp.cli import main, simulate_cmd
from flexarm_ocp.core.errors import FlexarmWarning, ModelInputError
from flexarm_ocp.io.trajectory_csv import write_trajectory_csv
from flexarm_ocp.model.lagrangian import FlexibleArmModel
from flexarm_ocp.simulation import request
from flexarm_ocp.simulation.driver import simulate

RIG = ["lab-rig", "--elements", "2", "--t-final", "0.1"]


@pytest.fixture(scope="module")
def rig(lab_rig_2):
    return lab_rig_2


@pytest.fixture(scope="module")
def rig1():
    return FlexibleArmModel("lab-rig", elements=1)


def _csv(path, text):
    path.write_text(text)
    return str(path)


# ----------------------------------------------------------- 1. overflow is a failure
@pytest.mark.parametrize("torque", ["1e300", "1e100", "1e30"])
def test_overflowing_torque_fails_with_when_and_what(torque, tmp_path, capsys):
    """A finite torque is valid input; one that makes the state diverge ends the run with exit
    1 and one line saying when and why — never 'reached t = 0.1 s', never CasADi's text."""
    out, err = judge(["simulate", *RIG, "--torque", torque], tmp_path, capsys, code=1,
                     says=("between t = 0 s and t = 0.001 s", "wrote nothing"))
    assert "reached t = 0.1" not in err
    for leak in ("CsparseInterface::", "psetup failed", "CVode returned", "Consult"):
        assert leak not in err


def test_blow_up_reports_the_deflection_reached_not_the_kept_maximum(tmp_path, capsys):
    """The unstiffened paper arm under 1e10 N m: the message gives the 172 m reached (the
    samples kept are the undeformed start, whose maximum 0 mm must not be reported)."""
    out, err = judge(["simulate", "--t-final", "0.1", "--torque", "1e10", "--json"], tmp_path,
                     capsys, code=1, says=("state blew up at t = 0.001 s", "exceeds 1 m",
                                           "tip deflection"), lines=2)
    assert "max tip deflection 0.000" not in err
    data = json.loads(out)
    reached = float(data["message"].split("tip deflection ")[1].split(" m")[0])
    assert reached > 100 and data["t_reached"] == 0.0 and data["t_final"] == 0.1


def test_api_overflow_fails_and_casadi_prints_nothing(rig, capsys):
    res = simulate(rig, 0.1, torque=1e300, method="cvodes")
    assert not res.success and "diverges at once" in res.message and "t = 0 s" in res.message
    res = simulate(rig, 0.1, torque=1e300)   # the default, radau5
    assert not res.success and "NaN or Inf" in res.message and "t = 0 s" in res.message
    res = simulate(rig, 0.1, torque=1e30, method="idas")   # IDAS used to loop or print
    assert not res.success and "t = 0" in res.message
    out, err = capsys.readouterr()
    assert out == "" and err == ""
    assert res.summary()["t_reached"] == 0.0 and res.summary()["t_final"] == 0.1


def test_every_method_fails_on_an_overflowing_torque(rig):
    for method, kw in (("cvodes", {}), ("idas", {}), ("adams", {}), ("radau5", {}),
                       ("radau", {}), ("rosenbrock", {"step_size": 1e-4}),
                       ("rk4", {"step_size": 1e-5})):
        res = simulate(rig, 0.01, torque=1e300, method=method, **kw)
        assert not res.success and "t = 0" in res.message, (method, res.message)
        assert np.all(np.isfinite(res.x)) and res.t[-1] < 0.01


def test_non_finite_outputs_end_the_run(rig, monkeypatch):
    """A state that stays finite but whose energy overflows is not a success either."""
    from flexarm_ocp.simulation import results
    real = results.SimulationResult.from_model.__func__

    def inf_energy_from_the_third_sample(cls, model, t, x, tau, **meta):
        res = real(cls, model, t, x, tau, **meta)
        res.energies[2:] = np.inf
        return res
    monkeypatch.setattr(results.SimulationResult, "from_model",
                        classmethod(inf_energy_from_the_third_sample))
    res = simulate(rig, 0.01, torque=0.01)
    assert not res.success and res.message == "the energy became non-finite at t = 0.002 s"
    assert res.t.size == 2 and np.all(np.isfinite(res.energies))


# ------------------------------------------------------------ 2. tables read by name
@pytest.mark.parametrize("text, says", [
    ("t,tau2\n0,1\n1,2\n", ("no column tau1", "the header has t, tau2", "t, tau1")),
    ("time,torque\n0,1\n1,2\n", ("no column t, tau1", "time, torque")),
    ("0,1\n1,2\n2,3\n", ("no header row", "t, tau1")),
    ("t,tau1\n0,1\n1,nan\n", ("line 3, column tau1", "finite number")),
    ("t,tau1\n0,1\n0,2\n", ("line 3", "increase strictly")),
    ("t,tau1\n0,1\n1,2,3\n", ("line 3 has 3 fields", "2 columns")),
    ("", ("empty", "t, tau1")),
    ("t,tau1\n0,1\n", ("1 data row", "at least 2")),
])
def test_torque_csv_needs_named_columns(text, says, tmp_path, capsys):
    f = _csv(tmp_path / "tq.csv", text)
    judge(["simulate", "lab-rig", "--elements", "1", "--torque-csv", f], tmp_path, capsys,
          code=2, says=("--torque-csv", "tq.csv", *says))


def test_torque_csv_columns_in_any_order(tmp_path, capsys):
    """tau1,t is read by name: the same run as t,tau1 (it used to swap time and torque)."""
    rows = [(0.0, 0.0), (0.05, 0.2), (0.1, -0.1)]
    a = _csv(tmp_path / "a.csv", "t,tau1\n" + "".join(f"{t},{u}\n" for t, u in rows))
    b = _csv(tmp_path / "b.csv", "tau1,extra,t\n" + "".join(f"{u},9,{t}\n" for t, u in rows))
    got = []
    for f in (a, b):
        out = str(tmp_path / f"sim_{os.path.basename(f)}")
        assert main(["simulate", *RIG, "--torque-csv", f, "--out", out, "--plot", "none"]) == 0
        got.append(np.genfromtxt(out, delimiter=",", names=True))
    capsys.readouterr()
    np.testing.assert_array_equal(got[0]["theta1"], got[1]["theta1"])
    # the torque column is the linear interpolation of the samples
    np.testing.assert_allclose(got[1]["tau1"], np.interp(got[1]["t"], *zip(*rows)), atol=1e-12)


def test_plan_csv_feeds_torque_csv(tmp_path, capsys, monkeypatch):
    """`flexarm plan` writes t, theta1, …, tau1, tip…: its torques replayed open loop drive the
    simulation through the plan (tau1 is the 8th column of the file)."""
    monkeypatch.chdir(tmp_path)
    assert main(["plan", "lab-rig", "--elements", "1", "--fixed-elements", "--goal", "0.3",
                 "--duration", "1", "--intervals", "10", "--no-verify", "--quiet"]) == 0
    plan = np.genfromtxt("plan.csv", delimiter=",", names=True)
    assert plan.dtype.names.index("tau1") == 7
    assert main(["simulate", "lab-rig", "--elements", "1", "--torque-csv", "plan.csv",
                 "--t-final", "1", "--output-dt", "0.001", "--plot", "none", "--json"]) == 0
    sim = np.genfromtxt("simulation.csv", delimiter=",", names=True)
    capsys.readouterr()
    np.testing.assert_allclose(sim["tau1"], np.interp(sim["t"], plan["t"], plan["tau1"]),
                               atol=1e-12)
    assert abs(sim["theta1"][-1] - 0.3) < 1e-2 and abs(plan["theta1"][-1] - 0.3) < 1e-6
    assert np.max(np.abs(sim["theta1"] - np.interp(sim["t"], plan["t"], plan["theta1"]))) < 1e-2


@pytest.mark.parametrize("text, says", [
    ("t,theta1\n0,0\n0.1,nan\n0.2,0\n0.3,0\n", ("line 3, column theta1", "finite")),
    ("t,theta1\n0,0\n0.1,0\n0.1,0\n0.3,0\n", ("line 4", "increase strictly")),
    ("t,theta1\n0,0\n0.1,0,5\n0.2,0\n0.3,0\n", ("line 3 has 3 fields",)),
    ("0,0\n0.1,0\n0.2,0\n0.3,0\n", ("no header row", "theta1")),
    ("t,theta1\n0,0\n0.1,0\n", ("2 data row", "at least 4")),
])
def test_joint_motion_csv_bad_rows(text, says, tmp_path, capsys):
    f = _csv(tmp_path / "jm.csv", text)
    judge(["simulate", "lab-rig", "--elements", "1", "--joint-motion-csv", f], tmp_path,
          capsys, code=2, says=("--joint-motion-csv", "jm.csv", *says))


# ---------------------------------------------------------- 3. results are not lost
def test_failed_run_writes_nothing_and_keep_partial_says_where(tmp_path, capsys):
    argv = ["simulate", "--no-stiffening", "paper", "--elements", "2", "--t-final", "0.1",
            "--torque", "1e3"]
    judge(argv, tmp_path, capsys, code=1, lines=2,
          says=("state blew up", "wrote nothing", "--keep-partial", "simulation.partial.csv"))
    out, err = judge(argv + ["--keep-partial", "--json"], tmp_path, capsys, code=1, lines=2,
                     says=("simulation.partial.csv", "simulation.partial.png", "kept the"))
    data = json.loads(out)
    assert data["status"] == "failed" and data["t_final"] == 0.1
    assert 0 < data["t_reached"] < 0.1
    assert data["wrote"] == ["simulation.partial.csv", "simulation.partial.png"]
    part = np.genfromtxt(tmp_path / "simulation.partial.csv", delimiter=",", names=True)
    assert part["t"][-1] == pytest.approx(data["t_reached"])
    assert (tmp_path / "simulation.partial.png").stat().st_size > 1000
    assert f"{part['t'].size} samples to t = {data['t_reached']:g} s" in err


def test_successful_run_still_writes_its_files(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", *RIG, "--torque", "0.01", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["status"] == "success" and data["t_reached"] == data["t_final"] == 0.1
    assert data["wrote"] == ["simulation.csv", "simulation.png"]
    assert not list(tmp_path.glob("*.partial.*"))


# ------------------------------------------------------------------------- 4. limits
@pytest.mark.parametrize("argv, says", [
    (["--output-dt", "1e-9", "--t-final", "1"], ("1e+09 output rows", "1,000,000",
                                                  "MAX_OUTPUT_ROWS", "output_dt >= 1e-06")),
    (["--t-final", "1e9", "--output-dt", "1e-3"], ("1e+12 output rows", "MAX_OUTPUT_ROWS")),
    (["--output-dt", "1e-300"], ("output rows", "MAX_OUTPUT_ROWS")),
    (["--t-final", "1e9", "--method", "radau"], ("1e+12 steps", "MAX_FIXED_STEPS")),
    (["--method", "rk4", "--step-size", "1e-300"], ("steps", "10,000,000")),
    (["--method", "radau", "--output-dt", "1", "--step-size", "1e-4"],
     ("10000 steps per output interval", "at most 1000", "output_dt <= 0.1")),
])
def test_absurd_grids_and_step_counts_are_refused_at_once(argv, says, tmp_path, capsys):
    t0 = time.perf_counter()
    judge(["simulate", "lab-rig", "--elements", "1", *argv], tmp_path, capsys, code=2,
          says=says)
    assert time.perf_counter() - t0 < 10


def test_limits_in_the_api(rig1):
    assert request.MAX_OUTPUT_ROWS == 1_000_000 and request.MAX_FIXED_STEPS == 10_000_000
    with pytest.raises(ModelInputError, match=r"asks for 1e\+08 output rows; at most 1,000,000"):
        simulate(rig1, 1.0, output_dt=1e-8)
    assert simulate(rig1, 1.0, output_dt=1e-3).t.size == 1001
    with pytest.raises(ModelInputError, match=r"takes 2e\+07 steps; at most 10,000,000"):
        simulate(rig1, 2.0, method="rk4", step_size=1e-7)


# ----------------------------------------------------------------------- 5. progress
def test_progress_callback_reports_the_time_reached(rig):
    seen = []
    res = simulate(rig, 0.2, torque=0.01, progress=lambda t, T: seen.append((t, T)))
    assert res.success and len(seen) == 16     # one per chunk (a sixteenth of the run)
    t = np.array([s[0] for s in seen])
    assert np.all(np.diff(t) > 0) and t[-1] == pytest.approx(0.2)
    assert all(s[1] == 0.2 for s in seen)
    with pytest.raises(ModelInputError, match="progress"):
        simulate(rig, 0.01, progress=3)


class _Tty:
    def __init__(self):
        self.text = ""

    def isatty(self):
        return True

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_line_on_a_terminal_and_in_a_log():
    clock = [100.0]
    tty = _Tty()
    with simulate_cmd._Progress(tty, 2.0, clock=lambda: clock[0]) as p:
        p._stop.set()                       # no ticker: drive the clock by hand
        p(0.5, 2.0)                         # before DELAY: nothing
        clock[0] += 3.0
        p(0.5, 2.0)
        clock[0] += 0.1
        p(0.6, 2.0)                         # within TTY_EVERY: not redrawn
    assert tty.text.startswith("\rflexarm simulate: t = 0.5 of 2 s (25 %), 3 s elapsed, "
                               "about 9 s left")
    assert tty.text.count("\r") == 3 and tty.text.endswith("\r")   # cleared at the end
    log = _Tty()
    log.isatty = lambda: False
    p = simulate_cmd._Progress(log, 2.0, clock=lambda: clock[0])
    for t in (0.5, 1.0, 1.5):
        clock[0] += 3.0
        p(t, 2.0)
    assert log.text.count("\n") == 2        # at most every LOG_EVERY = 5 s
    assert "\r" not in log.text and "(75 %)" in log.text


def test_cli_progress_goes_to_stderr_and_json_stays_clean(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(simulate_cmd._Progress, "DELAY", 0.0)
    monkeypatch.setattr(simulate_cmd._Progress, "LOG_EVERY", 0.0)
    assert main(["simulate", *RIG, "--torque", "0.01", "--json", "--plot", "none"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["status"] == "success"
    lines = [ln for ln in err.splitlines() if "flexarm simulate: t = " in ln]
    assert len(lines) == 15 and "of 0.1 s (100 %)" in lines[-1]   # 100 intervals, 7 a chunk


# --------------------------------------------------------------------- 6. Ctrl-C
def _interrupt_after(delay, run):
    """Run ``run()`` with a SIGINT sent after ``delay`` s; the seconds from the signal to the
    KeyboardInterrupt."""
    sent = []

    def fire():
        sent.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGINT)
    timer = threading.Timer(delay, fire)
    timer.start()
    try:
        run()
    except KeyboardInterrupt:
        return time.perf_counter() - sent[0]
    finally:
        timer.cancel()
    raise AssertionError("the run ended before the signal")


class _Held:
    def __init__(self):
        self.k = 0

    def reset(self):
        self.k = 0

    def __call__(self, t, x):       # a stateful controller: called from Python
        self.k += 1
        return [-0.5 * x[0]]


SLOW = {
    "cvodes": dict(torque=0.5, method="cvodes"),
    "radau5": dict(torque=0.5, method="radau5", rtol=1e-7),
    "radau": dict(torque=0.5, method="radau", step_size=1e-5),
    "digital controller": dict(controller=lambda t, x: [-0.5 * x[0]], control_period=1e-4),
    "python callback": dict(controller=_Held()),
    "python joint motion": dict(joint_motion=lambda t: ([0.1 * t * t] if t >= 0 else [0.0],
                                                        [0.2 * t], [0.2]), method="cvodes"),
}


@pytest.fixture(scope="module")
def paper8():
    return FlexibleArmModel("paper", elements=8, geometric_stiffening="exact")


@pytest.mark.parametrize("path", list(SLOW))
@pytest.mark.slow
def test_ctrl_c_stops_every_integrator_within_a_fraction_of_a_second(path, paper8):
    """Measured: 0.3-4 ms in cvodes, radau5, the digital and Python-callback loops, up to 0.3 s
    in the fixed-step radau march (its graph is checked between nodes).  Every run starts
    from the static sag with the joint released (inconsistent for a link without hub inertia:
    it excites every element mode, so the adaptive methods take tens of thousands of steps)."""
    kw = dict(SLOW[path], output_dt=1e-3, x0=paper8.static_equilibrium().x)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FlexarmWarning)
        simulate(paper8, 2e-3, **kw)     # build first: the signal lands in the march
        latency = _interrupt_after(1.0, lambda: simulate(paper8, 5.0, **kw))
    assert latency < 1.5


# ---------------------------------------------------------------- 8. too-large steps
def test_a_step_that_does_not_resolve_the_first_mode_is_a_failure_not_started(rig, tmp_path,
                                                                              capsys):
    """ω₁·step > 0.5: the L-stable methods would damp the vibration away (an answer that
    looks fine) or their Newton iteration diverges; the run is not started and says why."""
    w1 = rig.natural_frequencies()[0]
    for method in ("rosenbrock", "radau", "rk4"):
        res = simulate(rig, 1.0, method=method, step_size=0.1, output_dt=0.1)
        assert not res.success and res.t.size == 0
        assert re.search(rf"not started: method '{method}' with step_size = 0.1 s does not "
                         rf"resolve the lowest elastic mode of the arm \({w1:.4g} rad/s.*"
                         r"omega_1 \* step <= 0.5, i.e. step_size <= 0.0162 s", res.message)
        assert res.summary()["t_reached"] == 0.0
    ok = 0.45 / w1
    assert simulate(rig, 0.05, method="rosenbrock", step_size=ok, output_dt=ok).success
    judge(["simulate", "lab-rig", "--elements", "2", "--method", "rosenbrock", "--step-size",
           "0.1", "--output-dt", "0.1"], tmp_path, capsys, code=1,
          says=("not started", "lowest elastic mode", "step_size <= 0.0162 s", "wrote nothing"))


def test_unstable_rk4_fails_with_the_stability_reason(tmp_path, capsys):
    """The paper arm at 4 elements has a highest mode at 4.3e3 rad/s: rk4 at 1 ms is far
    beyond its stability bound 2.78/ω_max = 0.65 ms."""
    m = FlexibleArmModel("paper", elements=4)
    w_max = m.natural_frequencies()[-1]
    res = simulate(m, 0.01, method="rk4", step_size=1e-3)
    assert not res.success and "rk4 is unstable at step 0.001 s" in res.message
    assert f"step_size < {2.78 / w_max:.3g} s" in res.message
    res = simulate(m, 0.003, method="rk4", step_size=0.9 * 2.78 / w_max)
    assert res.success, res.message
    judge(["simulate", "paper", "--elements", "4", "--t-final", "0.01", "--method", "rk4"],
          tmp_path, capsys, code=1, says=("rk4 is unstable", "step_size <"))


def test_radau_with_a_diverging_newton_iteration_says_so(rig, monkeypatch):
    """NaN stage velocities used to pass the Newton increment test (fmax drops NaN)."""
    res = simulate(rig, 0.01, torque=1e30, method="radau")
    assert not res.success and "Newton iteration diverged" in res.message
    assert np.all(np.isfinite(res.x))


# --------------------------------------------------- 9. odd but parseable input
@pytest.mark.parametrize("argv, code, says", [
    (["--theta0", "1e300"], 2, ("--theta0", "1e+06 rad")),
    (["--t-final", "1e-12"], 0, ()),
    (["--t-final", "0.01", "--output-dt", "5"], 0, ()),
    (["--elements", "1", "--t-final", "0.01"], 0, ()),
    (["--t-final", "0.01", "--method", "radau5"], 0, ()),
])
def test_odd_input_is_run_or_refused_never_an_internal_error(argv, code, says, tmp_path,
                                                            capsys):
    out, err = judge(["simulate", "lab-rig", *argv, "--json"], tmp_path, capsys, code=code,
                     says=says)
    if code == 0:
        data = json.loads(out)
        assert data["status"] == "success" and "internal error" not in err


def test_output_dt_beyond_t_final_gives_the_two_ends(rig1):
    res = simulate(rig1, 0.01, output_dt=5.0)
    assert res.success and np.array_equal(res.t, [0.0, 0.01])


def test_huge_joint_angle_refused_in_the_api(rig1):
    with pytest.raises(ModelInputError, match=r"x0: joint angle = 1e\+300 is not allowed"):
        simulate(rig1, 0.01, x0=[1e300])


def test_torque_samples_file_from_write_trajectory_csv(tmp_path, capsys, rig1):
    """Any trajectory CSV has t and tau1: a simulation's own output replays as input."""
    t = np.linspace(0, 0.1, 11)
    x = np.zeros((t.size, rig1.nx))
    write_trajectory_csv(tmp_path / "traj.csv", t, x, 0.01 * np.ones((t.size, 1)), rig1)
    out, _ = judge(["simulate", "lab-rig", "--elements", "1", "--t-final", "0.1",
                    "--torque-csv", str(tmp_path / "traj.csv"), "--json"], tmp_path, capsys,
                   code=0)
    assert json.loads(out)["success"]


@pytest.mark.parametrize("fn, says", [(lambda t, x: "abc", "returned 'abc': must return numbers"),
                                      (lambda t, x: [1.0, 2.0], "returned 2 values")])
def test_a_torque_callable_returning_no_numbers_is_refused(rig1, fn, says):
    with pytest.raises(ModelInputError, match=says):
        simulate(rig1, 0.05, torque=fn)
