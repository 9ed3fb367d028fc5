"""Generated C of linear MPC (docs/validation.md §V36): the compiled closed loop (the
generated dual active-set solver) equals the Python loop of the same controller (DAQP) and
the qpOASES controller's loop, with the torque limit and a deflection bound active; no
dynamic memory; nmpc refused; the CLI kind ``mpc``."""
import json
import re
import shutil
import warnings

import numpy as np
import pytest
from battery import judge

import flexarm_ocp as fa
from flexarm_ocp.deploy.check import build

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                              reason="no C compiler")
LIMIT = 0.01       # N m: active from the test's 0.1 rad offset (unconstrained peak 0.022 N m)


@pytest.fixture(scope="module")
def lab():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fa.FlexibleArmModel("lab-rig", modes=2)


@needs_cc
@pytest.mark.slow
def test_c_mpc_loop_equals_python_with_active_torque_limit(lab, tmp_path):
    ctrl = fa.mpc(lab, torque_limit=LIMIT, horizon=50)
    res = fa.export_c(ctrl, tmp_path / "mpc", check=True, model=lab)
    c = res.check
    assert res.kind == "mpc" and res.steps == 1000           # 2 s at the MPC's 2 ms
    assert c.max_difference < 1e-10, c.max_difference
    assert c.python_failures == 0
    u = c.c_loop[:, -1]
    assert np.abs(u).max() <= LIMIT * (1 + 1e-12)
    assert np.sum(np.abs(u) >= LIMIT * (1 - 1e-12)) >= 10  # the limit is active
    assert np.ptp(c.c_loop[:, 1]) > 0.09                   # the arm moved back from 0.1 rad
    # independent solver: the default controller (qpOASES) gives the same loop
    assert c.reference_difference < 1e-9, c.reference_difference
    assert c.simulate_difference is not None and c.simulate_difference < 1e-4
    assert c.compile_seconds < 60
    summary = res.summary()
    assert summary["reference_difference"] == c.reference_difference


@needs_cc
@pytest.mark.slow
def test_c_mpc_with_torque_and_deflection_limits_active_passes_its_check(lab, tmp_path):
    ctrl = fa.mpc(lab, limits=fa.Limits(torque=LIMIT, deflection=1e-3), horizon=30)
    res = fa.export_c(ctrl, tmp_path / "d", check=True, model=lab, duration=1.0)
    c = res.check
    assert c.max_difference < 1e-8 and c.reference_difference < 1e-8
    assert c.python_failures == 0
    u = c.c_loop[:, -1]
    assert np.abs(u).max() <= LIMIT * (1 + 1e-12)
    assert np.sum(np.abs(u) >= LIMIT * (1 - 1e-12)) >= 5


_SCATTER = """#include <stdio.h>
#include "r.h"
int main(void)
{
  int n, i, k;
  double x[r_NX], u[r_NU];
  r_state s;
  r_init(&s);
  if (scanf("%d", &n) != 1) return 1;
  for (k = 0; k < n; ++k) {
    for (i = 0; i < r_NX; ++i)
      if (scanf("%lf", &x[i]) != 1) return 1;
    r_step(&s, 0.002 * k, x, u);
    for (i = 0; i < r_NU; ++i) printf("%.17g\\n", u[i]);
  }
  printf("%ld\\n", s.failures);
  return 0;
}
"""


@needs_cc
@pytest.mark.slow
def test_generated_solver_equals_daqp_on_scattered_states(lab, tmp_path):
    # states far apart, one after another: the hot start meets a different active set at
    # every sample (torque limit and deflection bound both in play), so the working-set
    # updates (rows added and dropped, coordinates fixed and freed) are exercised far beyond
    # a closed loop's; the QP is strictly convex, so C and DAQP must agree to rounding
    import dataclasses
    import subprocess

    from flexarm_ocp.control.mpc import MPCController
    ctrl = fa.mpc(lab, limits=fa.Limits(torque=LIMIT, deflection=1e-3), horizon=30)
    res = fa.export_c(ctrl, tmp_path / "r", name="r", model=lab)
    twin = MPCController(dataclasses.replace(ctrl.problem, solver="daqp", warm_start=True,
                                             deadline=float("inf")))
    rng = np.random.default_rng(7)
    n = 300
    x_eq = np.asarray(ctrl.linear_qp()["x_eq"])
    scale = np.exp(rng.uniform(np.log(0.01), np.log(3.0), size=(n, 1)))   # small to large
    X = x_eq + scale * rng.normal(size=(n, lab.nx)) * np.where(np.arange(lab.nx) < lab.nq,
                                                               2e-4, 5e-3)
    X[:, lab.joint_indices] += scale * rng.uniform(-0.01, 0.01, size=(n, 1))
    (res.directory / "scatter.c").write_text(_SCATTER)
    exe = tmp_path / "scatter"
    cc = shutil.which("gcc") or shutil.which("cc")
    subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Werror", "-o", str(exe), "scatter.c",
                    "r.c", "r_model.c", "r_casadi.c", "-lm"], cwd=res.directory, check=True)
    text = "%d\n" % n + "\n".join(" ".join(repr(float(v)) for v in x) for x in X)
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True,
                         check=True).stdout.split()
    tau_c, failures = np.array(out[:-1], dtype=float), int(out[-1])
    tau_py = np.array([np.asarray(twin(0.002 * k, x)).ravel()[0] for k, x in enumerate(X)])
    assert failures == 0 and twin.timing()["fallbacks"] == 0
    assert np.abs(tau_c - tau_py).max() < 1e-8, np.abs(tau_c - tau_py).max()
    limited = np.abs(tau_py) >= LIMIT * (1 - 1e-9)
    assert 0.1 * n < limited.sum() < 0.9 * n, limited.sum()     # both limited and free


def test_export_refuses_nmpc_and_tracking_mpc(lab, tmp_path):
    nmpc = fa.mpc(lab, kind="nmpc", horizon=10, torque_limit=LIMIT)
    with pytest.raises(fa.FlexarmError, match=r"kind='nmpc'.*relinearizes.*kind='linear'"):
        fa.export_c(nmpc, tmp_path / "n", model=lab)
    est = fa.lqg(lab, control_period=2e-3)
    with pytest.raises(fa.FlexarmError, match="without reference= and estimator="):
        fa.export_c(fa.mpc(lab, estimator=est, horizon=10), tmp_path / "e", model=lab)
    other = fa.FlexibleArmModel("lab-rig", modes=1)
    with pytest.raises(fa.FlexarmError, match="reads 6 states but the model has 4"):
        fa.export_c(fa.mpc(lab, horizon=10), tmp_path / "o", model=other)
    assert not any(tmp_path.iterdir())


@needs_cc
@pytest.mark.slow
def test_mpc_sources_have_no_dynamic_memory_and_compile_strictly(lab, tmp_path):
    res = fa.export_c(fa.mpc(lab, limits=fa.Limits(torque=LIMIT, deflection=6e-3),
                             horizon=20), tmp_path / "m", name="rig", model=lab)
    alloc = re.compile(r"\b(malloc|calloc|realloc|free)\s*\(")
    for p in res.directory.glob("*.[ch]"):
        assert not alloc.search(p.read_text()), p.name
    src = (res.directory / "rig.c").read_text()
    assert "static int rig_das(" in src and "rig_MAX_ITER" in src
    header = (res.directory / "rig.h").read_text()
    assert "linear MPC, horizon 20" in header and "failures" in header
    # 20 increments + 20 slacks; bounded rows: 20 slack bounds, 20 torque, 2 x 20 soft
    assert "#define rig_NV 40" in src and "#define rig_NR 80" in src
    test, bench, seconds = build(res.directory, "rig", ["rig.c", "rig_model.c",
                                                        "rig_casadi.c"], tmp_path)
    assert test.exists() and bench.exists() and seconds < 60


@needs_cc
@pytest.mark.slow
def test_cli_exports_and_checks_mpc(tmp_path, capsys):
    from flexarm_ocp.cli import main
    code = main(["export", "mpc", "lab-rig", "--modes", "2", "--period", "0.002",
                 "--horizon", "20", "--torque-limit", str(LIMIT), "--out",
                 str(tmp_path / "e"), "--check", "--json", "--duration", "0.5"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and rep["status"] == "ok" and rep["kind"] == "mpc"
    assert rep["steps"] == 250 and rep["max_difference"] < 1e-10
    assert rep["reference_difference"] < 1e-9 and rep["python_failures"] == 0
    assert (tmp_path / "e" / "mpc.c").exists() and (tmp_path / "e" / "mpc_casadi.c").exists()


def test_cli_mpc_bad_input(tmp_path, capsys):
    judge(["export", "mpc", "lab-rig", "--out", "o", "--horizon", "501"], tmp_path, capsys,
          says=("--horizon 501", "1 to 500"))
    judge(["export", "mpc", "lab-rig", "--out", "o", "--torque-limit", "0.1,0.2"], tmp_path,
          capsys, says=("--torque-limit", "one per joint"))
    assert not (tmp_path / "o").exists()
