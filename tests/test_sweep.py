"""Sweeps and Monte-Carlo studies (docs/studies.md, docs/validation.md §V26-§V28): the same rows
on a local Dask cluster and serially, the figures of each row equal to the command line's
``--json`` for the same case, resuming after a killed run, and the bad-input battery."""
import csv
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from battery import judge

import flexarm_ocp as fa
from flexarm_ocp.cli import main
from flexarm_ocp.model.parameters import set_parameter
from flexarm_ocp.studies.store import roundtrip
from flexarm_ocp.studies.tasks import TIMINGS, flatten

#: 12 cases of a cheap task; payload.mass = -0.01 fails the arm's validation (3 cases)
SMALL = {"arm": "lab-rig", "task": "modes", "options": {"elements": 2, "count": 4},
         "vary": {"payload.mass": [0.0, 0.01, -0.01, 0.02], "links[0].EI": "-10%:+10%:3"}}


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in rows]


@pytest.fixture(scope="module")
def serial():
    return fa.sweep(SMALL, workers=1)


@pytest.mark.slow
def test_cluster_rows_equal_serial_rows(serial, tmp_path):
    res = fa.sweep(SMALL, workers=2, out=str(tmp_path / "r.csv"))
    assert res.engine == "local cluster of 2 processes"
    assert len(serial.rows) == 12 and [r["case"] for r in res.rows] == list(range(12))
    assert _strip(res.rows) == _strip(serial.rows)
    assert [r["case_status"] for r in serial.rows].count("error") == 3
    bad = [r for r in serial.rows if r["case_status"] == "error"]
    assert all(r["payload.mass"] == -0.01 and "mass" in r["case_error"] for r in bad)
    with open(tmp_path / "r.csv", newline="") as f:   # the file holds the same rows
        assert len(list(csv.DictReader(f))) == 12


def test_rows_equal_the_command_line_json(serial, tmp_path, capsys):
    """Independent reference: 'flexarm modes ARM.toml --json' on the case's arm file."""
    row = serial.rows[5]   # payload.mass 0.01, EI +10 %
    arm = set_parameter(set_parameter(fa.load_arm("lab-rig"), "payload.mass", 0.01),
                        "links[0].EI", row["links[0].EI"])
    (tmp_path / "arm.toml").write_text(arm.to_toml())
    assert main(["modes", str(tmp_path / "arm.toml"), "--elements", "2", "--count", "4",
                 "--json"]) == 0
    ref = roundtrip(flatten(json.loads(capsys.readouterr().out)))   # CSV cells: "" is None
    ref.pop("arm")
    assert ref and {k: row[k] for k in ref} == ref
    assert row["links[0].EI"] == pytest.approx(1.1 * fa.load_arm("lab-rig").links[0].EI)


def test_simulate_rows_equal_the_command_line_json(tmp_path, capsys):
    res = fa.sweep({"arm": "lab-rig", "task": "simulate",
                    "options": {"t_final": 0.05, "elements": 1},
                    "vary": {"torque": [0.0, 0.2]}}, workers=1)
    assert main(["simulate", "lab-rig", "--elements", "1", "--t-final", "0.05", "--torque",
                 "0.2", "--out", str(tmp_path / "s.csv"), "--plot", "none", "--json"]) == 0
    ref = roundtrip(flatten(json.loads(capsys.readouterr().out)))
    row = res.rows[1]
    for key in ("max_tip_deflection_m", "t_reached", "steps", "stiffening", "success"):
        assert row[key] == ref[key], key
    assert row["max_tip_deflection_m"] > 0 and res.rows[0]["case_status"] == "ok"


@pytest.mark.slow
def test_robust_plan_rows_equal_the_command_line_json(tmp_path, capsys):
    """A study of robust plans (the CLI's --robust as a study option) gives the CLI's figures."""
    res = fa.sweep({"arm": "lab-rig", "task": "plan",
                    "options": {"goal": "90deg", "intervals": 40, "no_verify": True,
                                "robust": "payload.mass=0:0.02", "samples": 3},
                    "vary": {"duration": [1.0]}}, workers=1)
    assert main(["plan", "lab-rig", "--goal", "90deg", "--duration", "1", "--intervals", "40",
                 "--no-verify", "--robust", "payload.mass=0:0.02", "--samples", "3",
                 "--out", str(tmp_path / "p.csv"), "--json"]) == 0
    ref = roundtrip(flatten(json.loads(capsys.readouterr().out)))
    row = res.rows[0]
    assert row["kind"] == "robust plan" and row["case_status"] == "ok"
    for i in range(3):
        key = f"robust.predicted_residual_m[{i}]"
        assert row[key] == pytest.approx(ref[key], rel=1e-6, abs=1e-12), key
    assert row["robust.worst_predicted_m"] > 0


@pytest.mark.slow
def test_lqr_rows_equal_the_command_line_json(tmp_path, capsys):
    """An LQR study over payloads gives 'flexarm lqr ARM.toml --json' of each case's arm."""
    res = fa.sweep({"arm": "lab-rig", "task": "lqr",
                    "options": {"elements": 2, "control_period": 0.002, "simulate": 1.5,
                                "q_weights": {"theta1": 1e4}},
                    "vary": {"payload.mass": [0.0, 0.02]}}, workers=1)
    arm = set_parameter(fa.load_arm("lab-rig"), "payload.mass", 0.02)
    (tmp_path / "arm.toml").write_text(arm.to_toml())
    assert main(["lqr", str(tmp_path / "arm.toml"), "--elements", "2", "--control-period",
                 "0.002", "--simulate", "1.5", "--q-weights", "theta1=1e4", "--json"]) == 0
    ref = roundtrip(flatten(json.loads(capsys.readouterr().out)))
    ref.pop("arm")
    row = res.rows[1]
    assert row["case_status"] == "ok" and {k: row[k] for k in ref} == ref
    assert row["settling_time_s"] > 0 and row["gain"] != res.rows[0]["gain"]
    # a continuous design, as --control-period continuous
    cont = fa.sweep({"arm": "lab-rig", "task": "lqr",
                     "options": {"elements": 2, "control_period": "continuous"},
                     "vary": {"angle_tolerance": ["2deg", "4deg"]}}, workers=1)
    assert main(["lqr", "lab-rig", "--elements", "2", "--control-period", "continuous",
                 "--angle-tolerance", "4deg", "--json"]) == 0
    ref = roundtrip(flatten(json.loads(capsys.readouterr().out)))
    assert cont.rows[1]["control_period_s"] is None
    assert cont.rows[1]["closed_loop_poles"] == ref["closed_loop_poles"]
    assert cont.rows[0]["closed_loop_poles"] != ref["closed_loop_poles"]


def _chirp_csv(path, T=0.6, dt=2e-3):
    """A chirp torque on the lab rig (4 elements), joint angle and root strain: 'measured'."""
    model = fa.FlexibleArmModel(fa.load_arm("lab-rig").with_elements(4))
    chirp = lambda t, x=None: 0.05 * np.sin(2 * np.pi * (0.3 * t + 2.85 * t**2 / T))
    sim = fa.simulate(model, T, x0=np.zeros(model.nx), torque=chirp, output_dt=dt)
    from flexarm_ocp.identification.signals import curvature_row
    kappa = sim.q[:, model.elastic_slices[0]] @ curvature_row(model.links[0], 0.05)
    rows = np.column_stack([sim.t, chirp(sim.t), sim.q[:, 0], kappa])
    np.savetxt(path, rows, delimiter=",", header="t,tau1,theta1,strain1@0.05", comments="",
               fmt="%.12g")
    return str(path)


def test_identify_rows_from_two_starts_equal_the_command_line_json(tmp_path, capsys):
    """Fits of EI from 0.8x and 1.25x the catalogue value reach the CLI's optimum; the data
    file is found relative to the study file and keys the cases by its content."""
    _chirp_csv(tmp_path / "run.csv")
    (tmp_path / "study.toml").write_text(
        'arm = "lab-rig"\ntask = "identify"\n[options]\ndata = "run.csv"\n'
        'fit = "links[0].EI"\nelements = 4\n[vary]\n"links[0].EI" = ["x0.8", "x1.25"]\n')
    res = fa.sweep(str(tmp_path / "study.toml"), workers=1)
    assert main(["identify", "lab-rig", str(tmp_path / "run.csv"), "--fit", "links[0].EI",
                 "--elements", "4", "--json"]) == 0
    ref = json.loads(capsys.readouterr().out)
    est = ref["parameters"][0]["estimate"]
    assert est == pytest.approx(fa.load_arm("lab-rig").links[0].EI, rel=1e-3)   # the truth
    for row in res.rows:
        assert row["case_status"] == "ok", row["case_error"]
        assert row["estimate.links[0].EI"] == pytest.approx(est, rel=1e-7)
    assert res.rows[0]["links[0].EI"] == pytest.approx(0.8 * fa.load_arm("lab-rig").links[0].EI)
    with pytest.raises(fa.FlexarmError, match="its data is fixed"):
        fa.load_study({"arm": "lab-rig", "task": "identify",
                       "options": {"data": str(tmp_path / "run.csv"), "fit": "links[0].EI"},
                       "vary": {"signals": ["theta1"]}})
    with pytest.raises(fa.FlexarmError, match="does not exist"):
        fa.load_study({"arm": "lab-rig", "task": "identify",
                       "options": {"data": "missing.csv", "fit": "links[0].EI"},
                       "vary": {"elements": [2, 3]}}, base=str(tmp_path))


@pytest.mark.slow
def test_sensitivity_rows_equal_the_command_line_json(tmp_path, capsys):
    """The study's replay of a plan.csv equals 'flexarm sensitivity plan.csv --json'."""
    plan_csv = str(tmp_path / "plan.csv")
    assert main(["plan", "lab-rig", "--goal", "90deg", "--duration", "1", "--elements", "1",
                 "--intervals", "40", "--no-verify", "--out", plan_csv, "--json"]) == 0
    capsys.readouterr()
    assert main(["sensitivity", plan_csv, "--arm", "lab-rig", "--elements", "1", "--vary",
                 "payload.mass=0.01,0.02", "--json"]) == 0
    ref = json.loads(capsys.readouterr().out)
    res = fa.sweep({"arm": "lab-rig", "task": "sensitivity",
                    "options": {"move": plan_csv, "elements": 1},
                    "vary": {"payload.mass": [0.01, 0.02]}}, workers=1)
    assert [r["residual_vibration_m"] for r in res.rows] == ref["residual_vibration_m"]
    assert [r["frequency_ratio"] for r in res.rows] == ref["frequency_ratio"]
    assert ref["residual_vibration_m"][1] > ref["residual_vibration_m"][0] > 1e-4


def test_monte_carlo_draws_are_reproducible():
    study = {"arm": "lab-rig", "task": "modes", "options": {"elements": 1},
             "sample": {"samples": 50, "seed": 3,
                        "payload.mass": {"distribution": "uniform", "low": 0, "high": 0.02},
                        "links[0].EI": {"distribution": "lognormal", "median": "x1",
                                        "sigma": 0.1}}}
    a = fa.load_study(study)
    from flexarm_ocp.studies.cases import expand
    ca, cb = expand(a), expand(fa.load_study(study))
    assert [c.inputs for c in ca] == [c.inputs for c in cb] and len(ca) == 50
    m = np.array([c.inputs["payload.mass"] for c in ca])
    ei = np.array([c.inputs["links[0].EI"] for c in ca])
    assert 0 <= m.min() and m.max() <= 0.02 and 0.003 < m.mean() < 0.017
    nominal = fa.load_arm("lab-rig").links[0].EI
    assert abs(np.median(np.log(ei / nominal))) < 0.05   # median of the lognormal: nominal


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_resume_after_kill(tmp_path):
    """A serial run killed (SIGKILL) after some rows keeps whole rows; the rerun runs only
    the missing cases and the file ends sorted and complete."""
    study = tmp_path / "s.toml"
    study.write_text('arm = "lab-rig"\ntask = "simulate"\n[options]\nt_final = 3.0\n'
                     'elements = 4\n[vary]\ntorque = "0:0.3:8"\n')
    out = tmp_path / "r.csv"
    cmd = [sys.executable, "-m", "flexarm_ocp", "sweep", str(study), "--out", str(out),
           "--workers", "1", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline and (not out.exists() or len(_rows(out)) < 3):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = _rows(out)
    assert 3 <= len(before) < 8
    done = subprocess.run(cmd + ["--json"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["resumed"] == len(before) and report["ran"] == 8 - len(before)
    after = _rows(out)
    assert [int(r["case"]) for r in after] == list(range(8))
    assert {r["case_key"] for r in before} <= {r["case_key"] for r in after}
    assert all(r["case_status"] == "ok" for r in after)
    again = json.loads(subprocess.run(cmd + ["--json"], capture_output=True, text=True,
                                      timeout=60).stdout)
    assert again["ran"] == 0 and again["resumed"] == 8


@pytest.mark.slow
def test_ctrl_c_on_the_cluster_keeps_rows(tmp_path):
    study = tmp_path / "s.toml"
    study.write_text('arm = "lab-rig"\ntask = "simulate"\n[options]\nt_final = 3.0\n'
                     'elements = 4\n[vary]\ntorque = "0:0.3:30"\n')
    out = tmp_path / "r.csv"
    cmd = [sys.executable, "-m", "flexarm_ocp", "sweep", str(study), "--out", str(out),
           "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 90
    while time.time() < deadline and (not out.exists() or len(_rows(out)) < 2):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    kept = _rows(out)
    assert 2 <= len(kept) < 30 and [int(r["case"]) for r in kept] == sorted(
        int(r["case"]) for r in kept)


def test_without_dask_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(fa.FlexarmError, match="pip install distributed"):
        fa.sweep(SMALL, workers=2)


@pytest.mark.skipif(not __import__("importlib").util.find_spec("pyarrow"),
                    reason="pyarrow not installed")
def test_parquet_output(tmp_path):
    import pyarrow.parquet as pq
    fa.sweep(SMALL, workers=1, out=str(tmp_path / "r.parquet"))
    assert pq.read_table(tmp_path / "r.parquet").num_rows == 12


BAD = [
    ("arm = \n", "not valid TOML"),
    ('task = "modes"\n[vary]\n"payload.mass" = [0.0]\n', "'arm' is missing"),
    ('arm = "lab-rig"\n[vary]\n"payload.mass" = [0.0]\n', "'task' is missing"),
    ('arm = "lab-rig"\ntask = "fly"\n[vary]\n"payload.mass" = [0.0]\n', "task = 'fly'"),
    ('arm = "lab-rig"\ntask = "modes"\n[vary]\n"payload.mas" = [0.0]\n', "payload.<mass|inertia>"),
    ('arm = "lab-rig"\ntask = "modes"\n[vary]\n"links[3].EI" = [1.0]\n', "links[i]"),
    ('arm = "lab-rig"\ntask = "plan"\n[options]\ngoal="1"\n[vary]\nduration = "0.6:1.2"\n',
     "start:stop:count"),
    ('arm = "lab-rig"\ntask = "modes"\n[vary]\n"payload.mass" = []\n', "empty list"),
    ('arm = "lab-rig"\ntask = "modes"\n[zip]\n"payload.mass" = [0.0, 0.1]\n'
     '"payload.inertia" = [0.0]\n', "unequal lengths"),
    ('arm = "lab-rig"\ntask = "modes"\n[sample]\nsamples = 5\n'
     '"payload.mass" = {distribution = "cauchy", low = 0, high = 1}\n', "uniform"),
    ('arm = "lab-rig"\ntask = "modes"\n[sample]\nsamples = -3\n'
     '"payload.mass" = {distribution = "uniform", low = 0, high = 1}\n', "samples = -3"),
    ('arm = "lab-rig"\ntask = "modes"\n[options]\nduration = 1.0\n[vary]\n'
     '"payload.mass" = [0.0]\n', "option 'duration' is not accepted by task modes"),
    ('arm = "lab-rig"\ntask = "plan"\n[options]\ngoal = "90deg"\nduration = -1\n[vary]\n'
     '"payload.mass" = [0.0]\n', "duration = -1"),
    ('arm = "nowhere-rig"\ntask = "modes"\n[vary]\n"payload.mass" = [0.0]\n', "nowhere-rig"),
]


@pytest.mark.parametrize("text, says", BAD)
def test_bad_study_battery(text, says, tmp_path, capsys):
    (tmp_path / "study.toml").write_text(text)
    judge(["sweep", "study.toml", "--out", "out.csv"], tmp_path, capsys, says=says)


def test_bad_command_line_battery(tmp_path, capsys):
    (tmp_path / "study.toml").write_text('arm = "lab-rig"\ntask = "modes"\n[vary]\n'
                                         '"payload.mass" = [0.0]\n')
    judge(["sweep", "study.toml", "--out", "out.txt"], tmp_path, capsys, says=(".csv",))
    judge(["sweep", "missing.toml", "--out", "out.csv"], tmp_path, capsys,
          says="does not exist")
    judge(["sweep", "study.toml", "--out", "out.csv", "--workers", "0"], tmp_path, capsys,
          says="--workers")
    # out.csv exists and is not a sweep's output: resuming it is refused, the file untouched
    judge(["sweep", "study.toml", "--out", "out.csv", "--workers", "1"], tmp_path, capsys,
          says="--fresh")


def test_cost_estimate_orders_the_planning_grid_like_its_measured_times():
    """Longest-first scheduling: the estimate ranks the 90 cases of the planning grid as their
    times in benchmarks/results/plan_grid.json do (Spearman rank correlation > 0.5), and puts
    the two-link 8-element cases first."""
    from pathlib import Path

    from scipy.stats import spearmanr

    from flexarm_ocp.studies.cases import expand
    from flexarm_ocp.studies.tasks import cost_estimate, payload
    root = Path(__file__).resolve().parents[1] / "benchmarks"
    study = fa.load_study(root / "studies" / "plan_grid.toml")
    params = {k for k in study.varied() if study.is_parameter(k)}
    cases = [payload(study, c, params) for c in expand(study)]
    measured = {(r["preset"], r["elements"], r["modes"] or 0, r["N"], r["T_over_Tmin"]):
                r["total_s"] for r in json.loads((root / "results" / "plan_grid.json")
                                                 .read_text())["rows"]}
    pairs = [(cost_estimate(p), measured[(p["inputs"]["arm"], p["inputs"]["elements"],
                                          p["inputs"]["modes"], p["inputs"]["intervals"],
                                          float(p["inputs"]["duration"][1:]))]) for p in cases]
    assert len(pairs) == 90
    assert spearmanr(*zip(*pairs)).statistic > 0.5
    top = max(cases, key=cost_estimate)["inputs"]
    assert top["arm"] == "two-link" and top["elements"] == 8 and top["modes"] == 0
