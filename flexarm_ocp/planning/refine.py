"""``Grid(intervals="auto")``: solve, estimate each interval's error, split, solve again.

The estimate is :mod:`.mesh`'s (docs/formulation.md §F8, Mesh refinement).  Each round splits
the intervals whose error exceeds their share of the tolerance and solves the same problem
on the new mesh, started from the last solution's collocation polynomials; the planning
model, the terminally constrained modes, the scales and the bounds stay those of the first
mesh, so the rounds solve one problem, discretised ever more finely.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from .collocation import Transcription
from .grid import mesh_times
from .mesh import MeshError, acceleration_function, amplitude_weights, interval_errors, refined_fractions
from .request import AUTO_ROUNDS, MAX_NLP_VARIABLES, nlp_variables
from .sampling import collocation_state
from .solve import solve

__all__ = ["MeshReport", "refine_mesh", "mesh_error"]


@dataclasses.dataclass(frozen=True)
class MeshReport:
    """How the mesh of a plan was chosen.

    Attributes
    ----------
    intervals : tuple of int
        The interval count of each round's mesh (the first: equal intervals).
    errors : tuple of float
        The largest estimated local error of each round's solution (m at the tip).
    tolerance : float
        What was asked of it (m).
    met : bool
        Whether the last round's error is within the tolerance.
    smallest, largest : float
        The final mesh's shortest and longest interval (s).
    iterations : tuple of int
        IPOPT iterations of each round.
    note : str
        Why the refinement stopped short, when it did ("" otherwise).
    """

    intervals: tuple
    errors: tuple
    tolerance: float
    met: bool
    smallest: float
    largest: float
    iterations: tuple
    note: str = ""

    def line(self):
        """One line for the plan's message."""
        rounds = " → ".join(str(n) for n in self.intervals)
        state = "met" if self.met else f"not met ({self.note})" if self.note else "not met"
        return (f"mesh {rounds} intervals, largest estimated local error "
                f"{self.errors[-1]:.2g} m (tolerance {self.tolerance:.2g} m, {state})")


def mesh_error(out, pm, tolerance):
    """The discretisation error of a solved plan, per interval.

    Parameters
    ----------
    out : Outcome
        The solve (torque as a state).
    pm : FlexibleArmModel
        Its planning model.
    tolerance : float
        The target (m), recorded in the result.

    Returns
    -------
    MeshError
    """
    tr = out.transcription
    omega = max((float(np.sqrt(np.max(np.diag(lm.K)))) for lm in pm.links if lm.K.size),
                default=0.0)
    e = interval_errors(tr, out.sol, acceleration_function(tr.system), amplitude_weights(pm),
                        omega)
    return MeshError(per_interval=e, largest=float(np.max(e)), tolerance=float(tolerance))


def refine_mesh(out, pm, req, bounds, *, max_iter, progress=None, say=None):
    """Refine the mesh of a converged plan until its estimated error meets the tolerance.

    Parameters
    ----------
    out : Outcome
        The converged solve on the first mesh.
    pm : FlexibleArmModel
        The planning model.
    req : Request
        The request solved (``mesh_tolerance`` set).
    bounds : Bounds
        Its bounds (kept).
    max_iter : int
        IPOPT's limit per round.
    progress, say : callable, optional
        IPOPT iteration and stage callbacks.

    Returns
    -------
    out : Outcome
        The last converged solve (its iterations and times include every round's).
    req : Request
        The request with that solve's mesh (``intervals``, ``mesh``).
    report : MeshReport
    """
    say = say or (lambda message: None)
    tol = req.mesh_tolerance
    err = mesh_error(out, pm, tol)
    counts, errors, iters = [req.intervals], [err.largest], [out.iterations]
    total_iter, build, solve_time = out.iterations, out.build_time, out.solve_time
    note = ""
    for _ in range(AUTO_ROUNDS):
        if err.met:
            break
        tr = out.transcription
        fr = refined_fractions(tr.fractions, err.per_interval, tol, tr.settings.degree)
        n_var = nlp_variables(fr.size, tr.settings.degree, pm.nq, pm.n_joints)
        if n_var > MAX_NLP_VARIABLES:
            note = f"the next mesh ({fr.size} intervals) exceeds the NLP size limit"
            break
        say(f"mesh refinement: estimated error {err.largest:.2g} m > {tol:.2g} m; "
            f"{tr.settings.intervals} → {fr.size} intervals")
        t_b = time.perf_counter()
        new = Transcription(tr.system, tr.scales,
                            dataclasses.replace(tr.settings, intervals=fr.size, fractions=fr),
                            tr.terminal)
        build += time.perf_counter() - t_b
        nxt = solve(new, bounds, _resampled(out, new), progress=progress, max_iter=max_iter,
                    near=True)
        total_iter += nxt.iterations
        build += nxt.build_time
        solve_time += nxt.solve_time
        if not nxt.success:
            note = f"the solve on {fr.size} intervals failed ({nxt.status})"
            break
        out = nxt
        err = mesh_error(out, pm, tol)
        counts.append(fr.size)
        errors.append(err.largest)
        iters.append(nxt.iterations)
    else:
        if not err.met:
            note = f"{AUTO_ROUNDS} rounds"
    h = np.diff(mesh_times(out.sol["T"], out.transcription.fractions, out.transcription.c)[0])
    report = MeshReport(intervals=tuple(counts), errors=tuple(errors), tolerance=float(tol),
                        met=err.met, smallest=float(h.min()), largest=float(h.max()),
                        iterations=tuple(iters), note=note)
    out = dataclasses.replace(out, iterations=total_iter, build_time=build,
                              solve_time=solve_time)
    req = dataclasses.replace(req, intervals=out.transcription.settings.intervals,
                              mesh=out.transcription.fractions.copy())
    return out, req, report


def _resampled(out, tr):
    """The physical guess on ``tr``'s mesh: ``out``'s collocation polynomials sampled there
    (same duration; the torque rate from the sampled boundary torques)."""
    old = out.transcription
    T = out.sol["T"]
    tb_old, _ = mesh_times(T, old.fractions, old.c)
    tb, tc = mesh_times(T, tr.fractions, tr.c)
    N, d, nq = tr.settings.intervals, tr.settings.degree, tr.system.nq
    Xb, _ = collocation_state(out.sol, tb_old, old.c, tb)
    Xc, Ac = collocation_state(out.sol, tb_old, old.c, tc.ravel())
    U = np.diff(Xb[:, 2 * nq:], axis=0) / np.diff(tb)[:, None]
    return dict(T=T, X=Xb, Xc=Xc.reshape(N, d, -1), A=Ac.reshape(N, d, nq), U=U,
                S=out.sol.get("S"))
