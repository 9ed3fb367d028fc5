"""Compile a CasADi function (and its Jacobian) to machine code with the system C compiler.

CasADi evaluates SX/MX graphs in a virtual machine; generated C compiled with ``-O2`` runs the
same operations several times faster (measured: the seed arm's right-hand side and Jacobian
inside CVODES, 8 elements: 2.3× less time per step).  The shared libraries are cached on disk
by the hash of their source, the flags, the compiler's version and the platform, so a model
compiled once loads instantly in later runs.  Data that is part of the graph is part of the
source: every new set of joint-motion samples compiles its own library.  Nothing is pruned;
deleting the directory clears the cache.

A library is written under a temporary name and renamed into place (so no run ever sees a
partial file), and then a sidecar ``<library>.sha256`` with its size and SHA-256 digest, also
atomically.  Before a cached library is loaded its size and digest are checked against the
sidecar: a library that is truncated or altered (loading a truncated shared object can kill
the process with SIGBUS) or has no sidecar is compiled again instead of loaded.

Cache directory: ``$FLEXARM_CACHE``, else ``$XDG_CACHE_HOME/flexarm_ocp``, else
``~/.cache/flexarm_ocp`` (created private to the user; point it only at a directory nobody
else can write, since its libraries are loaded into the process).  Compiler: ``$CC``, else
``gcc``, else ``cc``.
"""
from __future__ import annotations

import functools
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

from ..core.errors import FlexarmError

FLAGS = ["-O2", "-fPIC", "-shared"]
#: sources longer than this (characters) are compiled with :data:`FLAGS_LARGE`: gcc's optimizer
#: time grows faster than the length of one straight-line function (measured, a 5 MB Jacobian of
#: the two-link arm at 2 x 16 elements: 56 s at -O2, 40 s at -O1, 14 s at -O0), and such large
#: functions are the Jacobians the integrators evaluate rarely (simplified Newton reuses them)
LARGE_SOURCE = 1_000_000
FLAGS_LARGE = ["-O0", "-fPIC", "-shared"]
#: flags of the one small function an integrator calls at every Newton iteration
FLAGS_HOT = ["-O1", "-fPIC", "-shared"]


def flags_for(source):
    """The compiler flags of a generated source (by its length).

    Parameters
    ----------
    source : str
        The C source.

    Returns
    -------
    list of str
    """
    return FLAGS_LARGE if len(source) > LARGE_SOURCE else FLAGS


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


@functools.lru_cache(maxsize=8)
def _compiler_identity(cc):
    """What the cache key must know about the compiler and the platform."""
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
        version = out.stdout.splitlines()[0] if out.stdout else ""
    except (OSError, subprocess.SubprocessError):
        version = ""
    return f"{cc}|{version}|{sys.platform}|{platform.machine()}"


def _digest(path):
    """(size, SHA-256 hex digest) of a file."""
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
            size += len(block)
    return size, h.hexdigest()


def _sidecar(lib):
    return lib.with_name(lib.name + ".sha256")


def _atomic_write(path, data):
    """Write ``data`` (bytes) to ``path`` under a temporary name, then rename it into place."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as out:
            out.write(data)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def verified(lib):
    """Whether a cached library is whole: its size and SHA-256 digest match its sidecar.

    Parameters
    ----------
    lib : pathlib.Path
        The shared library.

    Returns
    -------
    bool
        False if the library or its sidecar is missing, unreadable or does not match.
    """
    try:
        size, digest = _sidecar(lib).read_text().split()
        return _digest(lib) == (int(size), digest)
    except (OSError, ValueError):
        return False


def _build(cc, source, lib, flags):
    """Compile ``source`` into the shared library ``lib`` (atomically), then its sidecar."""
    folder = lib.parent
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "code.c"
        src.write_text(source)
        part = Path(tmp) / "code.so"
        done = subprocess.run([cc, *flags, str(src), "-o", str(part)],
                              capture_output=True,
                              text=True, timeout=600)
        if done.returncode != 0:
            raise CompilerError(f"{cc} failed on the generated code: "
                                f"{done.stderr.strip()[:300]}")
        data = part.read_bytes()
        _atomic_write(lib, data)   # atomic: concurrent runs never see a partial file
        size, digest = len(data), hashlib.sha256(data).hexdigest()
        _atomic_write(_sidecar(lib), f"{size} {digest}\n".encode())


def compile_function(fn, jacobian=True, flags=None):
    """The same function, evaluated by compiled C code (with its Jacobian, for integrators).

    Parameters
    ----------
    fn : casadi.Function
        A function that CasADi can generate C code for (SX, or MX of such functions).
    jacobian : bool, optional
        Also compile its Jacobian (needed inside integrators; default True).
    flags : list of str, optional
        Compiler flags; default :func:`flags_for` the source.  :data:`FLAGS_HOT` (``-O1``)
        compiles a small function in half the time of ``-O2`` and runs it as fast (measured:
        the stage residuals of the seed arm with exact kinematics, 8 elements, 168 kB of C:
        0.95 s and 11.0 µs a call at -O1, 1.8 s and 11.8 µs at -O2, 0.43 s and 19.8 µs at -O0).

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
    try:
        cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
        cg.add(fn)
        if jacobian:
            cg.add(fn.jacobian())   # named jac_<name>: found by the external function
        source = cg.dump()
    except RuntimeError as exc:
        raise CompilerError(f"{fn.name()} cannot be generated as C (does it call Python?): "
                            f"{' '.join(str(exc).split())[:200]}") from None
    flags = list(flags) if flags is not None else flags_for(source)
    key = hashlib.sha256("|".join([source, " ".join(flags), _compiler_identity(cc)])
                         .encode()).hexdigest()[:20]
    lib = cache_dir() / f"{fn.name()}_{key}.so"
    try:
        for attempt in range(2):
            if not verified(lib):   # missing, truncated or altered: never load it
                _build(cc, source, lib, flags)
            try:
                return ca.external(fn.name(), str(lib))
            except RuntimeError:
                if attempt:
                    raise
                lib.unlink(missing_ok=True)   # a damaged cached library: build it again
                _sidecar(lib).unlink(missing_ok=True)
    except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
        raise CompilerError(f"compiling {fn.name()} with {cc} into {lib.parent} failed: "
                            f"{' '.join(str(exc).split())[:300]}") from None
