"""Figure of a plan: angles, torques and tip deflection against the rigid plan's replay."""
from __future__ import annotations

import numpy as np

from ..io.figures import new_figure, save_figure


def plot_plan(plan, path=None):
    """Draw a plan (and its verification replays when available).

    Parameters
    ----------
    plan : PlanResult
        The plan.
    path : str, optional
        Save the figure there (atomically) when given.

    Returns
    -------
    matplotlib.figure.Figure
    """
    t, x, tau = plan.fine_grid()
    j = plan.model.joint_indices
    # an Agg-backed Figure: no pyplot state, so a notebook's inline backend is left alone
    fig = new_figure(figsize=(8, 8))
    ax = fig.subplots(3, 1, sharex=True)
    for i, col in enumerate(j):
        ax[0].plot(t, np.degrees(x[:, col]), label=f"θ{i + 1} plan")
        ax[1].plot(t, tau[:, i], label=f"τ{i + 1} plan")
    rb = plan.rigid_plan
    if rb is not None:
        for i in range(len(j)):
            ax[1].plot(rb["t_knots"], rb["tau_knots"][:, i], "--", label=f"τ{i + 1} rigid plan")
    for rep, name, style in ((plan.replay, "flexible plan", "-"),
                             (plan.rigid_replay, "rigid plan", "--")):
        if rep is not None:
            sim = rep.simulation
            line, = ax[2].plot(sim.t, 1e3 * sim.tip_deflection, style,
                               label=f"{name} replayed ({rep.hold_mode} after T)")
            if rep.hold_trace is not None:
                th, tip = rep.hold_trace
                static = sim.tip_deflection[-1] - tip[0]
                ax[2].plot(plan.duration + th, 1e3 * (tip + static), style,
                           color=line.get_color())
    ax[2].axvline(plan.duration, color="k", lw=0.8)
    ax[0].set_ylabel("joint angle (deg)")
    ax[1].set_ylabel("torque (N m)")
    ax[2].set_ylabel("tip deflection (mm)")
    ax[2].set_xlabel("time (s)")
    title = f"{plan.model.arm.name}: {plan.duration:.3g} s move"
    if plan.vibration_ratio:
        title += (f" — residual vibration {1e3 * plan.residual_vibration:.3g} mm vs "
                  f"{1e3 * plan.rigid_residual_vibration:.3g} mm rigid "
                  f"({plan.vibration_ratio:.0f}x less)")
    ax[0].set_title(title, fontsize=10)
    for a in ax:
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
