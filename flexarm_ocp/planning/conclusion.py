"""The planner's last stage: replay a solved move, judge it, and build the final result once.

A :class:`~flexarm_ocp.planning.result.PlanResult` leaves the solve unverified
(:meth:`~flexarm_ocp.planning.result.PlanResult.from_solve`, ``from_profile``); this stage
replays it on the verification models (docs/validation.md §V25, §V42: by default the
geometrically exact model, its element count checked for convergence, and the floating-frame
model on twice the elements as a secondary figure), adds the rigid baseline, a robust plan's
instance replays and the continuation's duration, and returns the one immutable result the user
gets.
"""
from __future__ import annotations

import dataclasses
import time

from .rigid import rigid_baseline
from .verify import (
    EXACT_OUTPUT_DT,
    assess,
    check_reference,
    exact_model,
    fine_model,
    reference_converged,
    replay,
)

__all__ = ["replay_fields", "conclude"]


def replay_fields(draft, baseline, say, reference="exact"):
    """The verification figures of a solved move (its replays and the rigid baseline's).

    Parameters
    ----------
    draft : PlanResult
        The solved move.
    baseline : bool
        Also plan and replay the rigid arm's move of the same duration.
    say : callable
        Stage report, ``say(message)``.
    reference : {"exact", "floating-frame"}, optional
        The model the verdict is taken on (:class:`~flexarm_ocp.core.options.Verification`).

    Returns
    -------
    dict
        PlanResult fields: ``verification_reference``, ``verification_model``,
        ``verification_note``, ``replay``, ``residual_vibration``, ``tracking_error``,
        ``final_tip_error``, ``floating_frame_model``, ``floating_frame_replay``,
        ``floating_frame_residual_vibration``, ``reference_convergence``, ``rigid_plan``,
        ``rigid_replay``, ``rigid_residual_vibration``, ``verified``,
        ``verification_message``, ``verification_tolerances``.
    """
    req = draft.request
    check_reference(reference)
    fine, note = fine_model(draft.model, req.start)
    move = (draft.t_knots, draft.tau_knots, req.start, req.goal, draft.angles_at)
    hold = draft.replay_hold
    say(f"replaying the plan on the floating-frame model, {_elements(fine)} elements "
        f"({draft.duration + hold:.3g} s)")
    ff = replay(fine, *move, hold=hold)
    fields = dict(verification_reference=reference, verification_note=note,
                  floating_frame_model=fine, floating_frame_replay=ff,
                  floating_frame_residual_vibration=ff.residual_vibration)
    model, rep, coarse, dt = fine, ff, None, None
    if reference == "exact":
        coarse_model = exact_model(draft.model)
        model = exact_model(draft.model, [2 * n for n in coarse_model.arm.n_elements])
        say(f"replaying the plan on the exact model, {_elements(coarse_model)} and "
            f"{_elements(model)} elements")
        dt = EXACT_OUTPUT_DT
        coarse = (coarse_model, replay(coarse_model, *move, hold=hold, output_dt=dt))
        rep = replay(model, *move, hold=hold, output_dt=dt)
    rigid_rep = None
    if baseline:
        say("rigid-arm plan of the same move (the baseline)")
        rb = rigid_baseline(draft.planning_model, req, draft.duration, draft.weights)
        fields["rigid_plan"] = rb
        if rb is not None:
            # with the exact reference on its coarser mesh: the rigid plan's residual is
            # two to three orders of magnitude larger and converged there to about 1 %
            say(f"replaying the rigid-arm plan on the {reference} model")
            rigid_rep = replay(model if coarse is None else coarse[0], rb["t_knots"],
                               rb["tau_knots"], req.start, req.goal, rb["angles_at"],
                               hold=hold, output_dt=dt)
    verdict = assess(draft.model, rep, rigid_rep, req.start, req.goal)
    if coarse is not None:
        ok = reference_converged(coarse[1].residual_vibration, rep.residual_vibration,
                                 verdict.tolerances["vibration_m"])
        if not ok:   # once more on twice the elements
            coarse = (model, rep)
            model = exact_model(draft.model, [2 * n for n in model.arm.n_elements])
            say(f"the exact replay is not converged: replaying on {_elements(model)} elements")
            rep = replay(model, *move, hold=hold, output_dt=dt)
            ok = reference_converged(coarse[1].residual_vibration, rep.residual_vibration,
                                     verdict.tolerances["vibration_m"])
        fields["reference_convergence"] = {
            "elements": [list(coarse[0].arm.n_elements), list(model.arm.n_elements)],
            "residual_vibration_m": [coarse[1].residual_vibration, rep.residual_vibration],
            "converged": ok}
        verdict = assess(draft.model, rep, rigid_rep, req.start, req.goal, converged=ok)
    fields.update(verification_model=model, replay=rep,
                  residual_vibration=rep.residual_vibration, tracking_error=rep.tracking_error,
                  final_tip_error=rep.final_tip_error, verified=verdict.verified,
                  verification_message=verdict.message,
                  verification_tolerances=verdict.tolerances)
    if rigid_rep is not None:
        fields.update(rigid_replay=rigid_rep,
                      rigid_residual_vibration=rigid_rep.residual_vibration)
    return fields


def _elements(model):
    """"8" or "4+4": the elements per link of a model."""
    return "+".join(str(n) for n in model.arm.n_elements)


def conclude(draft, verification, say, what, *, total_start, extra=None, robust=None):
    """The final result: the draft, replayed when asked for and converged, judged, built once.

    Parameters
    ----------
    draft : PlanResult
        The solved (or profile) move, unverified.
    verification : Verification
        Whether to replay, with the baseline, and the hold.
    say : callable
        Stage report, ``say(message)``.
    what : str
        How a refuted move is named in the message ("the plan converged in 12 iterations on
        the planning model", "the zvd-shaped move").
    total_start : float
        ``time.perf_counter()`` at the start of the call (for ``total_time``).
    extra : dict, optional
        Further fields decided before the replay (``kind``, ``robust``, ``shortest_found``,
        …); ``message_suffix`` is appended to the draft's message.
    robust : callable, optional
        ``robust(draft, nominal_residual) -> dict``: a robust plan's instance replays (the
        fields to set, e.g. its report with the replayed residuals).

    Returns
    -------
    PlanResult
        ``success`` True only when converged and, with the replay, verified.
    """
    fields = dict(extra or {})
    message = draft.message + fields.pop("message_suffix", "")
    if verification.replay and draft.converged:
        fields.update(replay_fields(draft, verification.baseline, say,
                                    reference=verification.reference))
        ok = bool(fields["verified"])
        fields.update(success=ok, outcome="success" if ok else "verification_failed")
        message = (message + "; verified by the replay" if ok
                   else f"{what}, but {fields['verification_message']}")
        if robust is not None:   # the instances are replayed on the floating-frame model
            fields.update(robust(draft, fields["floating_frame_residual_vibration"]))
    return dataclasses.replace(draft, **fields, message=message,
                               total_time=time.perf_counter() - total_start)
