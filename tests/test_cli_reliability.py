"""The `flexarm` command line under stress: bad values of every option (the battery), --json
objects on every kind of failure, Ctrl-C (exit 130, one line, files untouched, also while the
modules load), output names the file system cannot hold, and a start-up that does not load the
numerical libraries."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from battery import SENTINELS, judge

import flexarm_ocp as fa
from flexarm_ocp.cli import common, main, modes_cmd
from flexarm_ocp.core.interrupt import interruptible

HEAVY = ("casadi", "scipy", "matplotlib", "control")


# ------------------------------------------------------------------ the bad-input battery
# (argv, fragments the stderr line must contain); cases already in test_cli.py and
# test_lqr_cli.py are not repeated.  Every case fails before a model is built, or builds a
# one-element model.
BATTERY = [
    # shared model options, every model-building command
    (["modes", "--elements", "-1"], ["--elements", "integer >= 1"]),
    (["modes", "--elements", "1.5"], ["--elements", "integer >= 1"]),
    (["modes", "--modes", "0"], ["--modes", "integer >= 1"]),
    (["modes", "--modes", "many"], ["--modes", "integer >= 1"]),
    (["modes", "--stiffening", "bogus"], ["--stiffening", "'exact' or 'second-order'"]),
    (["modes", "--stiffening", "--no-stiffening"], ["--no-stiffening", "not allowed with"]),
    (["simulate", "--elements", "0"], ["--elements", "integer >= 1"]),
    (["plan", "--goal", "1", "--elements", "x"], ["--elements", "integer >= 1"]),
    (["lqr", "--modes", "-2"], ["--modes", "integer >= 1"]),
    # modes
    (["modes", "--count", "0"], ["--count", "integer >= 1"]),
    (["modes", "--count", "x"], ["--count", "integer >= 1"]),
    (["modes", "--at", "nan"], ["angle 'nan'", "finite"]),
    (["modes", "--at", "inf"], ["angle 'inf'", "finite"]),
    (["modes", "--at", "1,,2"], ["angles '1,,2'", "one angle per joint"]),
    (["modes", "--bogus"], ["unrecognized arguments: --bogus"]),
    # simulate: numbers
    (["simulate", "--t-final", "x"], ["--t-final = 'x'", "number > 0"]),
    (["simulate", "--t-final", "nan"], ["--t-final = 'nan'", "finite number > 0"]),
    (["simulate", "--t-final", "inf"], ["--t-final = 'inf'", "finite number > 0"]),
    (["simulate", "--t-final", "-1"], ["--t-final = '-1'", "> 0"]),
    (["simulate", "--t-final", "0"], ["--t-final = '0'", "> 0"]),
    (["simulate", "--torque", "nan"], ["--torque = 'nan'", "finite numbers in N m"]),
    (["simulate", "--torque", "inf"], ["--torque = 'inf'", "finite numbers"]),
    (["simulate", "--torque", "1,,2"], ["--torque = '1,,2'", "comma-separated"]),
    (["simulate", "--output-dt", "0"], ["--output-dt = '0'", "> 0"]),
    (["simulate", "--output-dt", "nan"], ["--output-dt = 'nan'", "finite"]),
    (["simulate", "--rtol", "0"], ["--rtol = '0'", "> 0"]),
    (["simulate", "--rtol=-1e-6"], ["--rtol = '-1e-6'", "> 0"]),
    (["simulate", "--step-size", "0"], ["--step-size = '0'", "> 0"]),
    (["simulate", "--step-size", "inf"], ["--step-size = 'inf'", "finite"]),
    (["simulate", "--method", "euler"], ["--method", "invalid choice: 'euler'", "cvodes"]),
    (["simulate", "--theta0", "nan"], ["angle 'nan'", "finite"]),
    # simulate: wrong counts and conflicts (one-element models)
    (["simulate", "--elements", "1", "--torque", "1,2"], ["torque", "one finite value per joint"]),
    (["simulate", "--elements", "1", "--theta0", "1,2"], ["angles has 2 values", "needs 1"]),
    (["simulate", "two-link", "--elements", "1", "--torque", "1,2,3"], ["torque", "per joint"]),
    (["simulate", "--torque", "1", "--torque-csv", "t.csv"], ["--torque-csv", "not allowed with"]),
    (["simulate", "nosuch"], ["arm 'nosuch'", "neither a preset", "paper"]),
    # simulate: input files
    (["simulate", "--torque-csv", "missing.csv"], ["--torque-csv 'missing.csv'", "cannot read"]),
    (["simulate", "--joint-motion-csv", "missing.csv"],
     ["--joint-motion-csv 'missing.csv'", "cannot read"]),
    # plan
    (["plan"], ["required: --goal"]),
    (["plan", "--goal", "x"], ["angle 'x'", "deg"]),
    (["plan", "--goal", "nan"], ["angle 'nan'", "finite"]),
    (["plan", "--goal", "1", "--start", "inf"], ["angle 'inf'", "finite"]),
    (["plan", "--goal", "1", "--duration", "0"], ["--duration = '0'", "> 0"]),
    (["plan", "--goal", "1", "--duration", "nan"], ["--duration = 'nan'", "finite"]),
    (["plan", "--goal", "1", "--duration", "1", "--free-time"], ["--free-time", "not allowed"]),
    (["plan", "--goal", "1", "--torque-limit", "0"], ["--torque-limit = '0'", "> 0 in N m"]),
    (["plan", "--goal", "1", "--torque-limit", "-5"], ["--torque-limit = '-5'", "> 0"]),
    (["plan", "--goal", "1", "--torque-limit", "nan"], ["--torque-limit = 'nan'", "> 0"]),
    (["plan", "--goal", "1", "--torque-limit", "much"], ["--torque-limit = 'much'", "numbers"]),
    (["plan", "--goal", "1", "--intervals", "0"], ["--intervals = '0'", "integer >= 1"]),
    (["plan", "--goal", "1", "--degree", "0"], ["--degree = '0'", "integer >= 1"]),
    (["plan", "--goal", "1", "--degree", "12", "--elements", "1"], ["degree = 12", "[1, 9]"]),
    (["plan", "--goal", "1,2", "--elements", "1"], ["goal has 2 values", "1 joints"]),
    (["plan", "--goal", "1", "--start", "1,2", "--elements", "1"], ["start has 2 values"]),
    (["plan", "--goal", "1", "--torque-limit", "1,2", "--elements", "1"],
     ["torque limit has 2 values"]),
    (["plan", "--goal", "1", "--out", "plan.txt"], ["--out 'plan.txt'", "must end with .csv"]),
    (["plan", "nosuch", "--goal", "1"], ["arm 'nosuch'", "neither a preset"]),
    # lqr
    (["lqr", "--tip-tolerance", "0"], ["--tip-tolerance = '0'", "> 0"]),
    (["lqr", "--tip-tolerance", "nan"], ["--tip-tolerance = 'nan'", "finite"]),
    (["lqr", "--elements", "1", "--angle-tolerance", "0deg"], ["--angle-tolerance 0deg", "> 0"]),
    (["lqr", "--angle-tolerance", "x"], ["angle 'x'", "deg"]),
    (["lqr", "--q-weights", "theta1=-1"], ["--q-weights 'theta1=-1'", "weights >= 0"]),
    (["lqr", "--q-weights", "theta1=nan"], ["--q-weights 'theta1=nan'", "STATE=WEIGHT"]),
    (["lqr", "--q-weights", "=1"], ["--q-weights '=1'", "STATE=WEIGHT"]),
    (["lqr", "--r", "nan"], ["--r = 'nan'", "finite numbers > 0"]),
    (["lqr", "--r", "x"], ["--r = 'x'", "finite numbers"]),
    (["lqr", "--r", "0"], ["--r = '0'", "> 0"]),
    (["lqr", "--control-period", "x"], ["--control-period = 'x'", "number > 0"]),
    (["lqr", "--control-period", "inf"], ["--control-period = 'inf'", "finite"]),
    (["lqr", "--simulate", "0"], ["--simulate = '0'", "> 0"]),
    (["lqr", "--simulate", "nan"], ["--simulate = 'nan'", "finite"]),
    (["lqr", "--offset", "nan"], ["angle 'nan'", "finite"]),
    (["lqr", "--elements", "1", "--at", "1,2"], ["angles has 2 values", "needs 1"]),
    (["lqr", "two-link", "--elements", "1", "--r", "1,2,3"], ["--r has 3 values", "per joint"]),
    # presets and the command itself
    (["presets", "--bogus"], ["unrecognized arguments: --bogus"]),
    ([], ["required: COMMAND"]),
]


def _id(argv):
    return " ".join(argv) or "(nothing)"


@pytest.mark.parametrize("argv,says", BATTERY, ids=[_id(a) for a, _ in BATTERY])
def test_bad_value_exits_2_with_one_line(argv, says, tmp_path, capsys):
    judge(argv, tmp_path, capsys, code=2, says=says)


# output files: checked before any work, pre-existing files untouched
OUTPUTS = [
    (["simulate", "--out", "run"], ["--out 'run'", "must end with .csv"]),
    (["simulate", "--plot", "fig.csv"], ["--plot 'fig.csv'", ".png"]),
    (["simulate", "--animate", "a.png"], ["--animate 'a.png'", ".gif, .mp4"]),
    (["simulate", "--out", "folder.csv"], ["--out 'folder.csv' is a folder"]),
    (["plan", "--goal", "1", "--out", "folder.csv"], ["--out 'folder.csv' is a folder"]),
    (["simulate", "--plot", "nowhere/fig.png"], ["--plot 'nowhere/fig.png'", "does not exist"]),
    (["simulate", "--animate", "nowhere/a.gif"], ["--animate", "does not exist"]),
    (["plan", "--goal", "1", "--plot", "nowhere/p.png"], ["--plot", "does not exist"]),
    (["simulate", "--out", "x" * 300 + ".csv"], ["--out 'xxx", "304 bytes", "at most 241"]),
    (["simulate", "--plot", "y" * 250 + ".png"], ["--plot 'yyy", "254 bytes", "limit is 255"]),
    (["simulate", "--animate", "z" * 260 + ".gif"], ["--animate", "264 bytes"]),
    (["plan", "--goal", "1", "--out", "p" * 256 + ".csv"], ["--out", "260 bytes"]),
]


@pytest.mark.parametrize("argv,says", OUTPUTS, ids=[_id(a)[:60] for a, _ in OUTPUTS])
def test_bad_output_is_refused_before_any_work(argv, says, tmp_path, capsys):
    (tmp_path / "folder.csv").mkdir()
    if os.pathconf(tmp_path, "PC_NAME_MAX") != 255:
        pytest.skip("the expected figures assume NAME_MAX = 255")
    judge(argv, tmp_path, capsys, code=2, says=says)


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into any folder")
def test_unwritable_output_folder_is_refused(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        judge(["simulate", "--out", "locked/x.csv"], tmp_path, capsys, says=["not writable"])
    finally:
        locked.chmod(0o700)


def test_input_files_with_bad_content(tmp_path, capsys):
    (tmp_path / "one_row.csv").write_text("t,tau1\n0,1\n")
    judge(["simulate", "--elements", "1", "--torque-csv", "one_row.csv"], tmp_path, capsys,
          says=["--torque-csv 'one_row.csv'", "at least 2"])
    (tmp_path / "motion.csv").write_text("t,theta1\n" + "".join(f"{k},0\n" for k in range(5)))
    judge(["simulate", "--elements", "1", "--joint-motion-csv", "motion.csv", "--theta0", "1"],
          tmp_path, capsys, says=["--theta0 does not apply with --joint-motion-csv"])


def test_longest_allowed_name_is_written(tmp_path):
    """The limit is exact: the longest name accepted is also one atomic_path can write (its
    temporary file is longer than the name), and one byte more is refused."""
    from flexarm_ocp.io.files import atomic_path
    limit = os.pathconf(tmp_path, "PC_NAME_MAX")
    room = limit - (2 + 8 + 4)
    ok = tmp_path / ("a" * (room - 4) + ".csv")
    common.check_output_path(str(ok), "--out")
    with atomic_path(ok) as tmp:
        with open(tmp, "w") as fh:
            fh.write("t\n")
    assert ok.read_text() == "t\n"
    with pytest.raises(common.UsageError, match=f"at most {room}"):
        common.check_output_path(str(tmp_path / ("a" * (room - 3) + ".csv")), "--out")


# ------------------------------------------------------------------ --json on every failure
JSON_FAILURES = [
    (["simulate", "--t-final", "x", "--json"], ["--t-final = 'x'"]),          # argparse
    (["frobnicate", "--json"], ["invalid choice: 'frobnicate'"]),             # argparse, top
    (["--json"], ["required: COMMAND"]),
    (["lqr", "--js", "--r", "-1"], ["--r = '-1'"]),                           # abbreviation
    (["modes", "nosuch", "--json"], ["arm 'nosuch'"]),                        # FlexarmError
    (["simulate", "--out", "folder.csv", "--json"], ["is a folder"]),         # UsageError
    (["plan", "--goal", "1,2", "--elements", "1", "--json"], ["goal has 2 values"]),
    (["presets", "--json", "--bogus"], ["unrecognized arguments"]),
]


@pytest.mark.parametrize("argv,says", JSON_FAILURES, ids=[_id(a) for a, _ in JSON_FAILURES])
def test_json_failure_is_one_object_and_one_line(argv, says, tmp_path, capsys):
    (tmp_path / "folder.csv").mkdir()
    if "--json" in argv:
        out, err = judge(argv, tmp_path, capsys, code=2, says=says)
    else:   # an abbreviation argparse accepts; judge looks for the literal --json only
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
        out, err = capsys.readouterr()
        assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    obj = json.loads(out)   # judge also accepts an empty stdout: here the object must be there
    assert obj["status"] == "error"
    assert says[0].lower() in obj["message"].lower()
    assert obj["message"] in err    # the same message as the stderr line


def _fake_run(monkeypatch, fn):
    """Make ``flexarm modes`` run ``fn(args)`` instead of its computation."""
    monkeypatch.setattr(modes_cmd, "run", fn)


def test_failed_report_gains_status_and_message(monkeypatch, capsys):
    """A command's own report of a failed computation stays the one object, with status
    'failed'; its message also goes to stderr, in one line."""
    def failing(args):
        common.print_json({"success": False, "message": "blew up at t = 0.1 s", "x": 1})
        return 1
    _fake_run(monkeypatch, failing)
    code = main(["modes", "--json"])
    out, err = capsys.readouterr()
    assert code == 1
    assert json.loads(out) == {"success": False, "message": "blew up at t = 0.1 s", "x": 1,
                               "status": "failed"}
    assert err.strip() == "flexarm modes: blew up at t = 0.1 s"


def test_failed_report_with_its_own_status_is_kept(monkeypatch, capsys):
    """A plan-style report with IPOPT's status is printed once, unchanged."""
    report = {"status": "Infeasible_Problem_Detected", "success": False, "message": "no plan"}

    def failing(args):
        common.print_json(report)
        return 1
    _fake_run(monkeypatch, failing)
    assert main(["modes", "--json"]) == 1
    out, err = capsys.readouterr()
    assert json.loads(out) == report and err.strip() == "flexarm modes: no plan"


def test_internal_error_is_one_line_and_a_json_object(monkeypatch, capsys):
    def broken(args):
        raise ZeroDivisionError("float division by zero")
    _fake_run(monkeypatch, broken)
    monkeypatch.delenv("FLEXARM_DEBUG", raising=False)
    assert main(["modes", "--json"]) == 1
    out, err = capsys.readouterr()
    obj = json.loads(out)
    assert obj["status"] == "failed" and "ZeroDivisionError" in obj["message"]
    assert len(err.strip().splitlines()) == 1 and "internal error" in err


# ------------------------------------------------------------------ Ctrl-C, in-process
@pytest.mark.parametrize("json_mode", [False, True])
def test_interrupt_in_a_command_is_130_and_one_line(json_mode, monkeypatch, capsys):
    def interrupted(args):
        print("rhs failed: KeyboardInterrupt", file=sys.stderr)   # what CasADi writes
        raise KeyboardInterrupt
    _fake_run(monkeypatch, interrupted)
    assert main(["modes"] + (["--json"] if json_mode else [])) == 130
    out, err = capsys.readouterr()
    assert err == "flexarm modes: interrupted\n"
    if json_mode:
        assert json.loads(out) == {"status": "interrupted", "message": "interrupted"}
    else:
        assert out == ""


def test_interrupt_swallowed_by_compiled_code_is_not_an_error(monkeypatch, capsys):
    """CasADi may turn Ctrl-C into its own failure (a RuntimeError); inside interruptible()
    the request was recorded, so main still reports an interrupt, not an internal error."""
    def swallowed(args):
        with interruptible():
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt:
                pass            # the compiled code catches it and fails instead
            raise RuntimeError("Error in Function::call for 'F': rhs failed")
    _fake_run(monkeypatch, swallowed)
    assert main(["modes"]) == 130
    assert capsys.readouterr().err == "flexarm modes: interrupted\n"


def test_one_ctrl_c_stops_even_if_a_library_swallows_it(monkeypatch, capsys):
    """A bare ``except:`` (CasADi's Python wrapper has several) may eat the KeyboardInterrupt;
    the command is stopped anyway, about a second later."""
    def stubborn(args):
        try:
            signal.raise_signal(signal.SIGINT)
        except BaseException:
            pass                      # swallowed
        t0 = time.monotonic()
        while time.monotonic() - t0 < 20:
            time.sleep(0.01)
        return 0
    _fake_run(monkeypatch, stubborn)
    t0 = time.monotonic()
    assert main(["modes"]) == 130
    assert time.monotonic() - t0 < 5
    assert capsys.readouterr().err == "flexarm modes: interrupted\n"


def test_report_kept_before_an_interrupt_is_not_printed(monkeypatch, capsys):
    def late(args):
        common.print_json({"success": True})
        raise KeyboardInterrupt
    _fake_run(monkeypatch, late)
    assert main(["modes", "--json"]) == 130
    assert json.loads(capsys.readouterr().out)["status"] == "interrupted"


# ------------------------------------------------------------------ real processes
def _flexarm(argv, cwd, **kw):
    return subprocess.Popen([sys.executable, "-m", "flexarm_ocp"] + argv, cwd=cwd, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def interrupt_after(argv, cwd, delay, limit=3.0):
    """Run ``flexarm argv`` in ``cwd``, send one SIGINT after ``delay`` s, and return
    (exit status, stdout, stderr, seconds from the signal to the exit).  Fails if the command
    had already finished, or if it does not stop within ``limit`` s."""
    proc = _flexarm(argv, cwd)
    time.sleep(delay)
    assert proc.poll() is None, f"finished before the signal: {proc.communicate()}"
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=limit)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"still running {limit} s after SIGINT; stderr: {err!r}")
    return proc.returncode, out, err, time.perf_counter() - t0


def _sentinels(folder):
    data = {}
    for name in SENTINELS:
        (folder / name).write_bytes(b"pre-existing " + name.encode())
        data[name] = (folder / name).read_bytes()
    return data


# a run of minutes (16 exact elements, about 2 min here): the signal lands while the model is
# built (1.5 s) or while CVODES integrates (4 s)
LONG_SIMULATION = ["simulate", "--elements", "16", "--t-final", "1", "--stiffening", "exact",
                   "--method", "cvodes"]


@pytest.mark.parametrize("delay", [1.5, 4.0])
@pytest.mark.slow
def test_sigint_stops_a_simulation_with_130_and_keeps_files(delay, tmp_path):
    before = _sentinels(tmp_path)
    code, out, err, took = interrupt_after(LONG_SIMULATION, tmp_path, delay)
    assert code == 130, err
    lines = err.splitlines()     # progress lines (after 2 s of integration), then the verdict
    assert lines[-1] == "flexarm simulate: interrupted" and out == ""
    assert all(ln.startswith("flexarm simulate: t = ") for ln in lines[:-1]), err
    assert took < 3.0
    for name, data in before.items():
        assert (tmp_path / name).read_bytes() == data, name
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(SENTINELS)   # no temp files


STOP_AT_IMPORT = textwrap.dedent("""
    import sys

    class Stop:   # a Ctrl-C that arrives while {module} is being imported
        def find_spec(self, name, path=None, target=None):
            if name == "{module}":
                raise KeyboardInterrupt
            return None

    sys.meta_path.insert(0, Stop())
    from flexarm_ocp.cli import main
    sys.exit(main({argv!r}))
""")


@pytest.mark.parametrize("module,argv", [
    ("flexarm_ocp.cli.simulate_cmd", ["simulate", "--help"]),    # while the parser loads
    ("casadi", ["simulate", "--elements", "1", "--json"]),       # while the library loads
])
def test_sigint_while_importing_is_130_and_one_line(module, argv, tmp_path):
    before = _sentinels(tmp_path)
    script = STOP_AT_IMPORT.format(module=module, argv=argv)
    res = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 130, res.stderr
    assert res.stderr == "flexarm simulate: interrupted\n"
    if "--json" in argv:
        assert json.loads(res.stdout) == {"status": "interrupted", "message": "interrupted"}
    else:
        assert res.stdout == ""
    assert all((tmp_path / n).read_bytes() == d for n, d in before.items())


def test_json_stdout_holds_only_the_report_even_if_c_code_prints(tmp_path):
    """Whatever a command prints while it runs in --json mode (Python's print, or C code such
    as IPOPT writing to descriptor 1) goes to stderr; stdout is the one JSON object."""
    script = textwrap.dedent("""
        import os, sys
        from flexarm_ocp.cli import main, presets_cmd
        real = presets_cmd.run

        def noisy(args):
            os.write(1, b"IPOPT banner from C\\n")
            print("a stray print")
            return real(args)
        presets_cmd.run = noisy
        sys.exit(main(["presets", "--json"]))
    """)
    res = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert set(json.loads(res.stdout)) == set(fa.preset_names())
    assert "IPOPT banner from C" in res.stderr and "a stray print" in res.stderr


# ------------------------------------------------------------------ start-up
def test_cli_parser_and_package_import_load_no_numerical_library():
    script = textwrap.dedent(f"""
        import sys
        import flexarm_ocp
        after_package = [m for m in {HEAVY!r} if m in sys.modules]
        from flexarm_ocp.cli import build_parser
        build_parser()
        after_parser = [m for m in {HEAVY!r} if m in sys.modules]
        print(after_package, after_parser)
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[] []"


@pytest.mark.slow
def test_lazy_package_keeps_every_public_name():
    script = textwrap.dedent("""
        import flexarm_ocp as fa
        names = set(dir(fa))
        ns = {}
        exec("from flexarm_ocp import *", ns)
        print(sorted(set(fa.__all__) - names), sorted(set(fa.__all__) - set(ns)),
              callable(fa.simulate), hasattr(fa.profiles, "spin_up"),
              fa.planning.systems.__name__)
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["[]", "[]", "True", "True", "flexarm_ocp.planning.systems"]
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        _ = fa.nonexistent


def test_method_names_of_the_parser_are_the_integrators():
    from flexarm_ocp.simulation.integrators import METHODS
    assert common.METHOD_NAMES == tuple(sorted(METHODS))


def test_an_earlier_interrupt_does_not_stop_a_later_computation():
    """A Ctrl-C recorded inside one block (and so still reported by ``requested()`` for the
    command line) is not raised again by ``check()`` outside any block, nor inside the next."""
    from flexarm_ocp.core import interrupt
    with pytest.raises(KeyboardInterrupt):
        with interruptible():
            signal.raise_signal(signal.SIGINT)
    assert interrupt.requested()
    try:
        interrupt.check()                     # outside a block: nothing stale raised
        with interruptible():
            interrupt.check()                 # a new block starts without the old record
    except KeyboardInterrupt:                 # (pytest would take it for the user's Ctrl-C)
        pytest.fail("a Ctrl-C recorded by an earlier block was raised again")
    assert not interrupt.requested()
