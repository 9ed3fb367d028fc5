"""C99 sources of CasADi functions, without dynamic memory (docs/architecture.md §A8).

CasADi's code generator writes every function as straight-line C that works in caller-supplied
arrays: ``f(arg, res, iw, w, mem)``.  :func:`generate` writes one ``.c`` and its ``.h`` with the
options below (plain C99, ``double``, no MEX or main, no memory objects) and returns the size
of the work arrays each function needs, so the wrappers of :mod:`.templates` can declare them
as static storage sized at generation time: no ``malloc`` anywhere.  CasADi's functions keep
parameters they do not use (``iw``, ``w``, ``mem``); :func:`mark_unused` casts them to void so
that the sources compile with ``-Wall -Wextra -Werror``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from ..core.errors import FlexarmError

#: CasADi code-generator options: C99, double precision, a header, no memory objects, no MEX
OPTIONS = {"with_header": True, "casadi_real": "double", "casadi_int": "long long int",
           "with_mem": False, "mex": False, "main": False, "cpp": False, "verbose": False,
           "with_export": False, "include_math": True}


@dataclass(frozen=True)
class WorkSize:
    """Sizes of the work arrays of one generated function.

    Attributes
    ----------
    name : str
        The C function's name.
    arg, res, iw, w : int
        Entries of its argument and result pointer arrays, integer and real work arrays.
    """

    name: str
    arg: int
    res: int
    iw: int
    w: int


def work_size(fn):
    """The work-array sizes of a CasADi function, as its generated code needs them.

    Parameters
    ----------
    fn : casadi.Function
        The function.

    Returns
    -------
    WorkSize
    """
    return WorkSize(fn.name(), int(fn.sz_arg()), int(fn.sz_res()), int(fn.sz_iw()),
                    int(fn.sz_w()))


def generate(functions, directory, basename):
    """Write ``basename.c`` and ``basename.h`` holding the C code of ``functions``.

    Parameters
    ----------
    functions : sequence of casadi.Function
        Functions to generate (SX, or MX of SX functions: anything CasADi generates as C).
    directory : path-like
        Where to write the two files.
    basename : str
        File stem (a C identifier).

    Returns
    -------
    list of WorkSize
        One per function, in order.

    Raises
    ------
    FlexarmError
        If CasADi cannot generate a function (e.g. it calls Python).
    """
    directory = Path(directory)
    try:
        cg = ca.CodeGenerator(f"{basename}.c", dict(OPTIONS))
        for fn in functions:
            cg.add(fn)
        cg.generate(str(directory) + "/")
    except RuntimeError as exc:
        raise FlexarmError(f"CasADi cannot generate C for {basename}: "
                           f"{' '.join(str(exc).split())[:200]}") from None
    source = directory / f"{basename}.c"
    source.write_text(mark_unused(source.read_text()))
    return [work_size(fn) for fn in functions]


_DEFINITION = re.compile(r"^((?:static )?(?:const )?[A-Za-z_][\w ]*[\w\*] ?\**(\w+)\(([^()]*)\)) \{$",
                         re.M)


def mark_unused(text):
    """C text with ``(void)name;`` at the start of every function body, for each parameter.

    Parameters
    ----------
    text : str
        C source whose function definitions open with ``) {`` on the signature's line.

    Returns
    -------
    str
    """
    def add(match):
        params = [p.strip() for p in match.group(3).split(",")]
        names = [re.findall(r"\w+", p)[-1] for p in params if p and p != "void"]
        casts = "".join(f" (void){n};" for n in names)
        return f"{match.group(1)} {{{casts}"
    return _DEFINITION.sub(add, text)
