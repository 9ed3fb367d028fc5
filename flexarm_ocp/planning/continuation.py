"""Fast moves by continuation in the duration: from a move that converges down to the one asked.

A fixed-duration plan close to the rigid-arm minimum time starts IPOPT far from any feasible
point (the rigid plan's torques, near bang-bang, bend the links beyond the deflection bound and
excite every mode), and the solve can wander for its whole iteration budget.  The same move at
twice the rigid bound converges in a few iterations; each shorter duration is then solved from
the last converged plan on the same grid (its variables stretched in time and its
multipliers), in steps that double while they converge, then by bisection between the
shortest converged and the longest failed duration
(docs/formulation.md §F8, Fast moves).  Either the asked duration is reached — the plan is that
solve's — or the shortest converged duration is named: a move the planner can deliver.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["Continuation", "continue_down", "unreached_message", "CONTINUATION_SOLVES",
           "CONTINUATION_ITERATIONS", "SAFE_FACTOR"]

#: the continuation's first duration, in rigid-arm minimum times
SAFE_FACTOR = 2.0
#: when the first duration does not converge either: up to UP_TRIES durations, each UP_FACTOR
#: times the last
UP_TRIES = 3
UP_FACTOR = 1.5
#: most solves of the continuation (the ones going up included)
CONTINUATION_SOLVES = 12
#: the bisection stops when the converged and the failed durations are this close (relative)
BISECTION_TOLERANCE = 0.02
#: IPOPT's limit per continuation step (a warm-started step converges in tens)
CONTINUATION_ITERATIONS = 60


@dataclass(frozen=True)
class Continuation:
    """The outcome of a continuation in the duration.

    Attributes
    ----------
    plan : PlanResult or None
        The converged plan at the asked duration (None when not reached).
    shortest : float or None
        The shortest duration that converged (s), None when even the first failed.
    durations : tuple of float
        Every duration tried, in order.
    converged : tuple of bool
        Whether each converged.
    iterations : tuple of int
        IPOPT iterations of each (0 when the solve raised).
    seconds : float
        Wall time of the continuation.
    """

    plan: object
    shortest: float | None
    durations: tuple
    converged: tuple
    iterations: tuple
    seconds: float

    def fields(self, draft, req, suffix):
        """The plan's message and fields after this continuation.

        Parameters
        ----------
        draft : PlanResult
            The plan as solved (the asked move reached, or the failed direct solve).
        req : Request
            The request.
        suffix : str
            The message suffix so far.

        Returns
        -------
        draft : PlanResult
            With the failure's message rewritten when the move was not reached.
        fields : dict
            ``message_suffix`` (with :meth:`line`) and, when not reached, ``shortest_found``.
        """
        fields = {"message_suffix": suffix + "; " + self.line()}
        if self.plan is None:
            draft = replace(draft, message=unreached_message(draft, req))
            if self.shortest is not None:
                fields["shortest_found"] = self.shortest
        return draft, fields

    def line(self):
        """One line for a plan's message."""
        tried = ", ".join(f"{T:.4g}{'' if ok else '✗'} ({n})" for T, ok, n in
                          zip(self.durations, self.converged, self.iterations))
        if self.plan is not None:
            return (f"reached by continuation in the duration (s (iterations): {tried}; "
                    f"{self.seconds:.1f} s)")
        if self.shortest is None:
            return ("the continuation in the duration found no converging move "
                    f"(s (iterations): {tried})")
        return (f"the shortest duration that converged, by continuation from "
                f"{self.durations[0]:.4g} s, is {self.shortest:.4g} s (s (iterations): {tried}; "
                f"{self.seconds:.1f} s): ask for that, or relax the limits")


def continue_down(attempt, target, T_min, say=None):
    """Solve from SAFE_FACTOR × T_min (longer, ×1.5 up to twice, if that does not converge)
    down to ``target``, warm-starting every step.

    Parameters
    ----------
    attempt : callable
        ``attempt(duration, warm_start, max_iter) -> PlanResult or None``: an unverified plan
        of the same move on the same grid (None when it raised).
    target : float
        The asked duration (s), below SAFE_FACTOR × T_min.
    T_min : float
        The rigid-arm minimum time (s).
    say : callable, optional
        Stage report.

    Returns
    -------
    Continuation
    """
    say = say or (lambda message: None)
    t0 = time.perf_counter()
    T_ok = max(SAFE_FACTOR * T_min, 1.05 * target)
    durations, ok, its = [], [], []
    say(f"continuation in the duration: first {T_ok:.4g} s, then down to {target:.4g} s")
    for _ in range(UP_TRIES):   # a move that converges: longer until one does
        durations.append(T_ok)
        best = attempt(T_ok, None, None)
        ok.append(best is not None and best.converged)
        its.append(0 if best is None else int(best.iterations))
        if ok[-1]:
            break
        T_ok *= UP_FACTOR
        say(f"continuation: no convergence; trying {T_ok:.4g} s")
    if not ok[-1]:
        return Continuation(None, None, tuple(durations), tuple(ok), tuple(its),
                            time.perf_counter() - t0)
    step = 0.5 * (T_ok - target)   # the first step goes halfway
    T_bad = None                   # the longest duration below T_ok that failed
    while len(durations) < CONTINUATION_SOLVES:
        # before a failure: steps that double while they work; after one: bisection
        T = max(target, T_ok - step) if T_bad is None else 0.5 * (T_ok + T_bad)
        durations.append(T)
        say(f"continuation: {T:.4g} s from the plan of {T_ok:.4g} s")
        p = attempt(T, best, CONTINUATION_ITERATIONS)
        ok.append(p is not None and p.converged)
        its.append(0 if p is None else int(p.iterations))
        if ok[-1]:
            best, T_ok = p, T
            if T <= target:
                return Continuation(best, T, tuple(durations), tuple(ok), tuple(its),
                                    time.perf_counter() - t0)
            step = min(2 * step, T_ok - target)
        else:
            T_bad = T
        if T_bad is not None and T_ok - T_bad < BISECTION_TOLERANCE * T_ok:
            break
    return Continuation(None, T_ok, tuple(durations), tuple(ok), tuple(its),
                        time.perf_counter() - t0)


def unreached_message(draft, req):
    """The message of a fixed-duration plan that neither the direct solve nor the
    continuation reached (the continuation's own line follows it).

    Parameters
    ----------
    draft : PlanResult
        The failed direct solve.
    req : Request
        The request (its duration and deflection bound).

    Returns
    -------
    str
    """
    text = (f"planning failed: the move of {req.duration:.4g} s did not converge "
            f"(IPOPT: {draft.status} after {draft.iterations} iterations), nor by continuation "
            "from a longer move: it is probably infeasible for the limits")
    if draft.rigid_min_time:
        text += (f" (the rigid-arm minimum time is {draft.rigid_min_time:.4g} s; free time, "
                 "--free-time, finds the flexible arm's minimum)")
    lim = req.deflection_limit
    if lim is not None and np.any(np.isfinite(lim)):
        text += (" (the links' tip deflection is bounded, by default at 10 % of each link's "
                 "length where the model's small-slope kinematics holds, and the bound rather "
                 "than the torque can set the shortest move: limits=Limits(deflection=...); "
                 "CLI --deflection-limit)")
    return text

