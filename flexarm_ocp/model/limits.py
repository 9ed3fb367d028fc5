"""Size limits of an arm and of its nonlinear model, with the measurements that set them.

A model's symbolic (CasADi SX) equations are built once per model; their size, and so the
build time and memory, grows with the number of coordinates nq.  The mass matrix M(q) is dense
(every link's frame hangs on all the links before it), so it has nq² entries; with the exact
foreshortening in nodal coordinates each link also gets a dense block whose entries are sums
over its elements.  Measured on one core of the development machine (peak resident memory in
brackets):

=====================================  =====================  ============================
model                                  size                   build time (peak memory)
=====================================  =====================  ============================
1 link, second-order stiffening        200 / 1000 / 2000 el.  0.8 s / 15 s / 73 s (1.8 GB)
1 link, exact foreshortening           100 / 200 / 400 el.    6 s / 24 s / 107 s (1.2 GB)
1 link, exact, 6 modes                 400 / 1000 el.         1 s / 7 s (365 MB)
1 link, second-order, 6 modes          2000 el.               32 s (1.3 GB)
4 elements per link, exact             10 / 20 links          3 s / 20 s (220 MB)
4 elements per link, second-order      20 / 40 links          9 s / 74 s (620 MB)
=====================================  =====================  ============================

Beyond the limits below a model would take minutes and gigabytes to build (10000 elements:
hours and more memory than the machine has), so they are refused at once, with the reason.
The modal analysis (``flexarm modes``) uses the same nonlinear model (its static equilibrium
under gravity is nonlinear), so the same limits apply to it.
"""
from __future__ import annotations

from ..core.errors import ModelInputError

#: The most links of an arm (build time grows like links³: ~20 s for 20 links of 4 elements).
MAX_LINKS = 20
#: The most finite elements of one link (its matrices are dense, 2n × 2n; the cheapest nonlinear
#: model of one link of 2000 elements takes ~75 s and 1.8 GB to build).
MAX_ELEMENTS = 2000
#: The most coordinates of a nonlinear model: one link of :data:`MAX_ELEMENTS` elements.
MAX_COORDINATES = 1 + 2 * MAX_ELEMENTS
#: The most coordinates of a model with the exact foreshortening (``geometric_stiffening=
#: 'exact'``, or the default's switch to it): one link of 400 elements, ~110 s and 1.2 GB.
#: A modally reduced model (``modes=k``) stays far below it at any element count.
MAX_EXACT_COORDINATES = 801


def check_model_size(nq, exact, name="arm", switched=False):
    """Refuse a nonlinear model beyond :data:`MAX_COORDINATES` (:data:`MAX_EXACT_COORDINATES`
    with the exact foreshortening) before it is built.

    Parameters
    ----------
    nq : int
        Number of coordinates of the model.
    exact : bool
        Whether the exact foreshortening terms are built.
    name : str, optional
        The arm's name, for the message.
    switched : bool, optional
        Whether the default stiffened model switched to the exact kinematics by itself (the
        message then says why).

    Raises
    ------
    ModelInputError
        If the model has too many coordinates.
    """
    limit = MAX_EXACT_COORDINATES if exact else MAX_COORDINATES
    if nq <= limit:
        return
    if exact:
        why = ("the exact inextensible kinematics, which this arm needs (the second-order "
               "model's mass matrix is indefinite under its static sag)"
               if switched else "geometric_stiffening='exact'")
        raise ModelInputError(
            f"{name}: a model of {nq} coordinates with {why} is not allowed: at most "
            f"{MAX_EXACT_COORDINATES} (one link of 400 elements, ~2 min to build; the build "
            "grows like coordinates^2): use fewer elements, or modes=k (CLI --modes K)")
    raise ModelInputError(
        f"{name}: a model of {nq} coordinates is not allowed: at most {MAX_COORDINATES} (one "
        f"link of {MAX_ELEMENTS} elements, ~75 s and 1.8 GB to build; the build grows like "
        "coordinates^2): use fewer elements or links, or modes=k (CLI --modes K)")
