"""Compiled right-hand sides (simulate(..., compiled=True)): same numbers as CasADi's virtual
machine, a disk cache, and a clear error without a C compiler."""
import numpy as np
import pytest

import flexarm_ocp.numerics.compiling as compiled
from flexarm_ocp.cli import main
from flexarm_ocp.model.lagrangian import FlexibleArmModel
from flexarm_ocp.simulation.driver import simulate

_has_cc = pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler on PATH")


def needs_cc(test):
    """A test that compiles C: skipped without a compiler, and slow (compiling takes seconds)."""
    return pytest.mark.slow(_has_cc(test))


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXARM_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@needs_cc
def test_compiled_runs_equal_the_virtual_machine(cache):
    model = FlexibleArmModel("paper", elements=3)
    times = np.linspace(0.0, 0.3, 7)
    torque = (times, 20.0 * np.sin(10 * times)[:, None])
    ref = simulate(model, 0.3, torque=torque, hold="linear", method="cvodes")
    out = simulate(model, 0.3, torque=torque, hold="linear", method="cvodes", compiled=True)
    assert out.success and out.stats["compiled"] and not ref.stats["compiled"]
    assert np.allclose(out.x, ref.x, rtol=1e-9, atol=1e-12)
    again = simulate(model, 0.3, torque=torque, hold="linear", method="cvodes",
                     compiled=True)  # the cached build
    assert again.stats["compiled"] and np.array_equal(again.x, out.x)
    t = np.linspace(0.0, 0.3, 12)
    motion = (t, (0.4 * t**2)[:, None])
    ref = simulate(model, 0.3, joint_motion=motion, method="cvodes")
    out = simulate(model, 0.3, joint_motion=motion, method="cvodes",
                   compiled=True)
    assert np.allclose(out.x, ref.x, rtol=1e-9, atol=1e-12)
    assert np.allclose(out.tau, ref.tau, rtol=1e-9, atol=1e-9)
    assert len(list(cache.glob("*.so"))) == 2   # one library per right-hand side


def _record_commands(monkeypatch):
    """The command lines the compiler module runs from now on (a list filled as it goes)."""
    calls = []
    run = compiled.subprocess.run

    def spy(cmd, *args, **kwargs):
        calls.append(cmd)
        return run(cmd, *args, **kwargs)
    monkeypatch.setattr(compiled.subprocess, "run", spy)
    return calls


@needs_cc
def test_large_sources_compile_at_O0_with_the_same_numbers(cache, monkeypatch):
    """The size rule: above LARGE_SOURCE characters the source is built with FLAGS_LARGE; the
    radau5 run is the virtual machine's to round-off either way."""
    model = FlexibleArmModel("lab-rig", elements=3)
    ref = simulate(model, 0.05, torque=0.05, method="radau5")
    calls = _record_commands(monkeypatch)
    monkeypatch.setattr(compiled, "LARGE_SOURCE", 0)   # every source counts as large
    out = simulate(model, 0.05, torque=0.05, method="radau5", compiled=True)
    builds = [c for c in calls if "-shared" in c]
    assert builds and all("-O0" in c and "-O2" not in c for c in builds)
    assert out.stats["compiled"] and np.allclose(out.x, ref.x, rtol=1e-9, atol=1e-12)
    assert compiled.flags_for("x" * 10) == compiled.FLAGS_LARGE
    monkeypatch.setattr(compiled, "LARGE_SOURCE", 1_000_000)
    assert compiled.flags_for("x" * 10) == compiled.FLAGS


@needs_cc
def test_python_driven_runs_are_not_compiled_and_say_so(cache):
    model = FlexibleArmModel("lab-rig", elements=1)
    res = simulate(model, 0.05, torque=lambda t, x: [0.01], method="cvodes", compiled=True)
    assert res.success and not res.stats["compiled"]   # a callback inside CVODES's graph
    assert not list(cache.glob("*.so"))
    # radau5 (the default) calls the torque between its compiled equations
    res = simulate(model, 0.05, torque=lambda t, x: [0.01], compiled=True)
    assert res.success and res.stats["compiled"] and res.stats["method"] == "radau5"


@needs_cc
def test_a_second_model_of_the_same_arm_loads_the_cached_library(cache, monkeypatch):
    simulate(FlexibleArmModel("lab-rig", elements=2), 0.05, method="cvodes", compiled=True)
    assert len(list(cache.glob("*.so"))) == 1

    def no_compiler(*args, **kwargs):
        raise AssertionError("the cached library should have been used")
    monkeypatch.setattr(compiled.subprocess, "run", no_compiler)
    res = simulate(FlexibleArmModel("lab-rig", elements=2), 0.05, method="cvodes", compiled=True)
    assert res.success


@needs_cc
def test_the_default_compiles_only_the_stage_residuals_at_O1(cache, monkeypatch):
    """method 'auto' on a stiffened arm is radau5 with its stage residuals compiled at -O1;
    the run equals the virtual machine's to round-off."""
    model = FlexibleArmModel("lab-rig", elements=3)
    kw = dict(x0=np.zeros(model.nq), torque=0.05)
    ref = simulate(model, 0.2, compiled=False, **kw)
    calls = _record_commands(monkeypatch)
    out = simulate(FlexibleArmModel("lab-rig", elements=3), 0.2, **kw)
    assert out.stats["method"] == ref.stats["method"] == "radau5"
    assert out.stats["compiled"] and not ref.stats["compiled"]
    builds = [c for c in calls if "-shared" in c]
    assert len(builds) == 1 and "-O1" in builds[0]
    names = [p.name for p in cache.glob("*.so")]
    assert len(names) == 1 and "radau5_r" in names[0] and "jac" not in names[0]
    assert out.steps == ref.steps
    np.testing.assert_allclose(out.x, ref.x, rtol=1e-9, atol=1e-12)
    calls.clear()
    again = simulate(FlexibleArmModel("lab-rig", elements=3), 0.2, **kw)   # a second model
    assert again.stats["compiled"] and np.array_equal(again.x, out.x)
    assert not [c for c in calls if "-shared" in c]                   # the cached library


def test_missing_compiler_is_one_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(compiled, "compiler", lambda: None)
    with pytest.raises(compiled.CompilerError, match="C compiler"):
        simulate(FlexibleArmModel("lab-rig", elements=1), 0.05, compiled=True)
    out = tmp_path / "sim.csv"
    code = main(["simulate", "lab-rig", "--t-final", "0.05", "--compiled", "--out", str(out),
                 "--plot", "none"])
    assert code == 2 and "C compiler" in capsys.readouterr().err
    assert not out.exists()
