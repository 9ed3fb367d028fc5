"""`flexarm lqr`: gain and poles, the --simulate comparison with the PD baseline, bad input."""
import json

import numpy as np
import pytest

from flexarm_ocp.cli import main


def errors_in(err):
    """stderr lines other than model-choice warnings ("<cmd>: warning: ...")."""
    return [ln for ln in err.splitlines() if ln.strip() and ": warning: " not in ln]


def run(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse rejects bad option values itself
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def test_lqr_json_has_gain_rows_and_stable_poles(capsys):
    code, out, err = run(["lqr", "two-link", "--elements", "2", "--json"], capsys)
    assert code == 0 and not errors_in(err)
    data = json.loads(out)  # stdout is exactly one JSON object
    assert data["inputs"] == ["tau1", "tau2"]
    nx = len(data["states"])
    assert nx == 2 * (2 * (1 + 2 * 2))
    assert len(data["gain"]) == 2 and all(len(row) == nx for row in data["gain"])
    # the sampled design carries the held torques as states (torque-rate weight)
    assert len(data["torque_gain"]) == 2 and all(len(row) == 2 for row in data["torque_gain"])
    poles = np.array(data["closed_loop_poles"])
    assert poles.shape == (nx + 2, 2)
    assert np.all(poles[:, 0] < 0)
    assert data["control_period_s"] == 0.001
    assert len(data["damping_ratio"]) == nx + 2 and min(data["damping_ratio"]) > 0
    assert "settling_time_s" not in data


def test_lqr_text_output_lists_gain_and_pole_table(capsys):
    code, out, err = run(["lqr", "paper", "--elements", "2", "--at", "30deg",
                          "--control-period", "continuous"], capsys)
    assert code == 0 and not errors_in(err)
    assert "continuous" in out and "30deg" in out
    assert "theta1" in out and "dwp1_3" in out
    assert "zeta" in out and "wn rad/s" in out


def test_lqr_weights_options_change_the_gain(capsys):
    base = json.loads(run(["lqr", "lab-rig", "--elements", "2", "--json"], capsys)[1])
    heavy = json.loads(run(["lqr", "lab-rig", "--elements", "2", "--json",
                            "--q-weights", "theta1=1e6", "--r", "0.5"], capsys)[1])
    loose = json.loads(run(["lqr", "lab-rig", "--elements", "2", "--json",
                            "--angle-tolerance", "10deg", "--tip-tolerance", "0.01"],
                           capsys)[1])
    k = [d["gain"][0][0] for d in (base, heavy, loose)]
    assert k[1] != pytest.approx(k[0], rel=1e-3) and k[2] != pytest.approx(k[0], rel=1e-3)


def test_lqr_simulate_reports_lqr_and_pd_figures(capsys):
    code, out, err = run(["lqr", "paper", "--elements", "2", "--at", "30deg",
                          "--simulate", "2", "--control-period", "0.002", "--json"], capsys)
    assert code == 0 and not errors_in(err)
    data = json.loads(out)
    assert data["offset_rad"] == pytest.approx(np.deg2rad(10))
    for d in (data, data["pd"]):
        assert d["success"] is True
        assert d["settling_time_s"] > 0 and d["peak_tip_deflection_m"] > 0
    assert data["settling_time_s"] < data["pd"]["settling_time_s"]
    assert data["peak_tip_deflection_m"] < data["pd"]["peak_tip_deflection_m"]


@pytest.mark.parametrize("argv, words", [
    (["--q-weights", "foo=1"], ["unknown state", "foo"]),
    (["--q-weights", "theta1"], ["--q-weights", "STATE=WEIGHT"]),
    (["--r", "1,2"], ["--r", "one per joint"]),
    (["--r", "-1"], ["--r", "> 0"]),
    (["--control-period", "-0.1"], ["--control-period"]),
    (["--control-period", "0"], ["--control-period", "> 0"]),
    (["--at", "1,2"], ["angles", "2 values"]),
    (["--offset", "ten"], ["angle", "deg"]),
])
def test_lqr_bad_input_is_one_line_exit_2(argv, words, capsys):
    code, out, err = run(["lqr", "lab-rig", "--elements", "1"] + argv, capsys)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    for w in words:
        assert w in err
