"""The bad-input battery's checker: one CLI call judged the way a user sees it.

``judge(argv, tmp_path, capsys, code=2, says=...)`` runs ``flexarm`` in-process in
``tmp_path`` with pre-existing output files, and asserts

* the exit status;
* for a failure: exactly one line on stderr starting ``flexarm`` that contains every
  fragment of ``says`` (the option or file named, what is allowed);
* stdout empty, or a single JSON object when ``--json`` was given (with ``status`` and
  ``message`` on failure);
* no traceback anywhere;
* the bytes of every pre-existing output file unchanged on failure.
"""
import json
import os

from flexarm_ocp.cli import main

#: output files that exist before each battery call (the defaults of every command)
SENTINELS = ("simulation.csv", "simulation.png", "plan.csv", "plan.png", "out.csv",
             "out.png", "lqr.png")


def judge(argv, tmp_path, capsys, code=2, says=(), lines=1):
    """Run ``flexarm argv`` in ``tmp_path`` and check what a user would see.

    Parameters
    ----------
    argv : list of str
        Arguments (without the program name).
    tmp_path : pathlib.Path
        Working folder (pytest's ``tmp_path``).
    capsys : pytest.CaptureFixture
        pytest's capture fixture.
    code : int
        Expected exit status.
    says : str or tuple of str
        Fragments the stderr line must contain (case-insensitive).
    lines : int
        Expected number of stderr lines on failure.

    Returns
    -------
    (str, str)
        stdout and stderr.
    """
    says = (says,) if isinstance(says, str) else tuple(says)
    before = {}
    for name in SENTINELS:
        p = tmp_path / name
        p.write_bytes(b"pre-existing " + name.encode())
        before[name] = p.read_bytes()
    old = os.getcwd()
    os.chdir(tmp_path)
    try:
        try:
            got = main(list(argv))
        except SystemExit as exc:   # argparse
            got = exc.code
    finally:
        os.chdir(old)
    out, err = capsys.readouterr()
    assert got == code, f"exit {got}, expected {code}; stderr: {err!r}"
    assert "Traceback" not in out + err
    if "--json" in argv and out.strip():
        obj = json.loads(out)
        assert isinstance(obj, dict)
        if code != 0:
            assert obj.get("status") not in (None, "success") and obj.get("message")
    elif code != 0:
        assert out == "", f"stdout not empty on failure: {out!r}"
    if code != 0:
        err_lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(err_lines) == lines, f"stderr has {len(err_lines)} lines: {err!r}"
        assert err_lines[0].startswith("flexarm"), err
        for frag in says:
            assert frag.lower() in err.lower(), f"{frag!r} not in {err!r}"
        for name, data in before.items():
            assert (tmp_path / name).read_bytes() == data, f"{name} changed on failure"
    return out, err
