"""Where the paper's unstiffened model holds, and the warning when a run leaves that range."""
import warnings

import numpy as np
import pytest

import flexarm_ocp as fa
from flexarm_ocp.cli import main
from flexarm_ocp.core.errors import FlexarmWarning
from flexarm_ocp.model import validity

RHO, EI, L = 5.0, 100.0, 1.0   # the seed arm


def test_linear_sag_is_the_cantilever_deflection():
    """Clamped-free beam under its own weight: w(L) = q L⁴ / (8 EI) (Euler-Bernoulli)."""
    m = fa.FlexibleArmModel("paper", elements=8, geometric_stiffening=False)
    ratio = validity.sag_ratio(m)
    exact = RHO * 9.81 * L**4 / (8 * EI) / L
    assert ratio[0] == pytest.approx(exact, rel=1e-9)   # Hermite elements are exact here
    flat = fa.FlexibleArmModel("lab-rig", elements=4, geometric_stiffening=False)
    assert validity.sag_ratio(flat)[0] == 0.0            # horizontal plane: no sag


def test_first_clamped_frequency_is_beam_theory():
    m = fa.FlexibleArmModel("paper", elements=16, geometric_stiffening=False)
    beam = 1.8751040687**2 * np.sqrt(EI / (RHO * L**4))
    assert validity.first_clamped_frequency(m) == pytest.approx(beam, rel=1e-6)


def _warnings_of(fn):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        fn()
    return [str(w.message) for w in rec if issubclass(w.category, FlexarmWarning)]


def test_unstiffened_run_outside_its_validity_warns_once_with_the_numbers():
    paper = fa.FlexibleArmModel("paper", elements=2, geometric_stiffening=False)
    msgs = _warnings_of(lambda: fa.simulate(paper, 0.05))
    assert len(msgs) == 1 and "6.1 % of its length" in msgs[0]
    # a horizontal arm turned slowly is inside the range: no word
    rig = fa.FlexibleArmModel("lab-rig", elements=2, geometric_stiffening=False)
    w1 = validity.first_clamped_frequency(rig)
    assert _warnings_of(lambda: fa.simulate(rig, 0.2, x0=rig.state(dq=rig.compose(
        [0.05 * w1], np.zeros(rig.nq - 1))))) == []
    # ... but turned fast it is not
    msgs = _warnings_of(lambda: fa.simulate(rig, 0.2, x0=rig.state(dq=rig.compose(
        [0.3 * w1], np.zeros(rig.nq - 1)))))
    assert len(msgs) == 1 and "first clamped frequency" in msgs[0] and "30 %" in msgs[0]
    # the stiffened default never warns about this
    assert _warnings_of(lambda: fa.simulate(fa.FlexibleArmModel("lab-rig", elements=2), 0.05,
                                            x0=rig.state(dq=rig.compose([0.3 * w1], 0.0)))) == []


def test_cli_runs_the_paper_model_only_for_the_paper_run(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "--elements", "1", "--t-final", "0.05", "--json"]) == 0
    cap = capsys.readouterr()
    import json
    assert json.loads(cap.out)["stiffening"] == "off"
    lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("flexarm simulate: warning: ")
    assert main(["simulate", "paper", "--elements", "1", "--t-final", "0.05", "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["stiffening"] in ("second-order", "exact")
    assert main(["modes", "lab-rig", "--no-stiffening", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stiffening"] == "off"
    with pytest.raises(SystemExit) as exc:
        main(["modes", "--no-stiffening", "--stiffening"])
    assert exc.value.code == 2 and "not allowed with" in capsys.readouterr().err


def test_bending_ratio_is_the_cantilever_deflection():
    """The largest nodal deflection of the linear sag is the cantilever's tip, q L⁴ / (8 EI)."""
    m = fa.FlexibleArmModel("paper", elements=8, geometric_stiffening=False)
    q = validity.linear_sag(m)
    exact = RHO * 9.81 * L**4 / (8 * EI) / L                  # 6.1 %: below the limit
    assert validity.bending_ratios(m, q[None, :])[0] == pytest.approx(exact, rel=1e-9)
    assert validity.large_bending_message(m, q[None, :]) is None
    bent = validity.large_bending_message(m, 2 * q[None, :])   # 12.3 %
    assert bent.startswith("link 1 bends to 12 % of its length (> 10 %)")
    assert f"({(2 * exact) ** 3 * L:.1e} m here)" in bent


def test_a_run_that_bends_a_link_beyond_a_tenth_of_its_length_warns_once():
    """The two-link arm (EI 1 N m²) swinging under gravity bends link 1 to 57 % of its length,
    where the tip is 0.15 m from a geometrically exact beam model (docs/validation.md §V39)."""
    arm = fa.load_arm("two-link", elements=2).replace(gravity=9.81)
    m = fa.FlexibleArmModel(arm)
    msgs = _warnings_of(lambda: fa.simulate(m, 0.6, x0=np.zeros(m.nq)))
    assert len(msgs) == 1 and msgs[0].startswith("two-link: link 1 bends to")
    stiff = fa.FlexibleArmModel(arm.with_link(0, EI=30.0).with_link(1, EI=30.0))
    assert _warnings_of(lambda: fa.simulate(stiff, 0.6, x0=np.zeros(stiff.nq))) == []
