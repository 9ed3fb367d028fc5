"""Compile a CasADi function (and its Jacobian) to machine code with the system C compiler.

CasADi evaluates SX/MX graphs in a virtual machine; generated C compiled with ``-O2`` runs the
same operations several times faster (measured: the seed arm's right-hand side and Jacobian
inside CVODES, 8 elements: 2.3× less time per step).  The shared libraries are cached on disk
by the hash of their source, so a model compiled once loads instantly in later runs.

Cache directory: ``$FLEXARM_CACHE``, else ``$XDG_CACHE_HOME/flexarm_ocp``, else
``~/.cache/flexarm_ocp``.  Compiler: ``$CC``, else ``gcc``, else ``cc``.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from .errors import FlexarmError

FLAGS = ["-O2", "-fPIC", "-shared"]


class CompilerError(FlexarmError):
    """No usable C compiler, or compiling the generated code failed."""


def cache_dir():
    """The directory of the compiled libraries (created on first use).

    Returns
    -------
    pathlib.Path
    """
    root = os.environ.get("FLEXARM_CACHE")
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"),
                                                                ".cache")
        root = os.path.join(base, "flexarm_ocp")
    return Path(root)


def compiler():
    """Path of the C compiler to use, or None.

    Returns
    -------
    str or None
    """
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def compile_function(fn):
    """The same function, evaluated by compiled C code (with its Jacobian, for integrators).

    Parameters
    ----------
    fn : casadi.Function
        A function that CasADi can generate C code for (SX, or MX of such functions).

    Returns
    -------
    casadi.Function
        An external function with the same name, inputs and outputs.

    Raises
    ------
    CompilerError
        When no C compiler is found or compilation fails.
    """
    cc = compiler()
    if cc is None:
        raise CompilerError("compiling needs a C compiler: none of $CC, gcc, cc is on PATH; "
                            "install one or run without compiled=True")
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
        cg.add(fn)
        cg.add(fn.jacobian())   # named jac_<name>: found by the external function
        source = cg.dump()
        key = hashlib.sha256((source + " ".join(FLAGS) + cc).encode()).hexdigest()[:20]
        folder = cache_dir()
        lib = folder / f"{fn.name()}_{key}.so"
        if not lib.exists():
            folder.mkdir(parents=True, exist_ok=True)
            src = Path(tmp) / "code.c"
            src.write_text(source)
            part = Path(tmp) / "code.so"
            done = subprocess.run([cc, *FLAGS, str(src), "-o", str(part)],
                                  capture_output=True, text=True)
            if done.returncode != 0:
                raise CompilerError(f"{cc} failed on the generated code of {fn.name()}: "
                                    f"{done.stderr.strip()[:300]}")
            tmp_lib = folder / f".{lib.name}.{os.getpid()}"
            shutil.copyfile(part, tmp_lib)
            os.replace(tmp_lib, lib)   # atomic: concurrent runs never see a partial file
    return ca.external(fn.name(), str(lib))
