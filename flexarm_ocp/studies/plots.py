"""The standard pictures of a study: a line over one varied quantity, a heat map over two, a
histogram of a Monte-Carlo figure (matplotlib, Agg, through :mod:`flexarm_ocp.io.figures`)."""
from __future__ import annotations

import numpy as np

from ..core.errors import ModelInputError
from ..io.figures import new_figure, save_figure

#: the figure a task's picture shows by default
DEFAULT_FIGURE = {"modes": "frequencies_hz[0]", "simulate": "max_tip_deflection_m",
                  "plan": "residual_vibration_m", "sensitivity": "residual_vibration_m"}


def _numbers(rows, name):
    out = []
    for r in rows:
        v = r.get(name)
        out.append(float(v) if isinstance(v, (int, float)) and not isinstance(v, bool)
                   else np.nan)
    return np.array(out)


def pick_figure(rows, task, figure=None):
    """The column to draw: ``figure``, or the task's default, or the first numeric figure.

    Parameters
    ----------
    rows : list of dict
        The study's rows.
    task : str
        The study's task.
    figure : str, optional
        Column asked for.

    Returns
    -------
    str
    """
    cols = list(rows[0]) if rows else []
    if figure is not None:
        if figure not in cols:
            raise ModelInputError(f"--figure {figure!r} is not a column of the results: give "
                                  "one of " + ", ".join(c for c in cols if not c.startswith(
                                      "case"))[:400])
        return figure
    if DEFAULT_FIGURE.get(task) in cols and np.isfinite(_numbers(rows, DEFAULT_FIGURE[task])).any():
        return DEFAULT_FIGURE[task]
    for c in cols:
        if not c.startswith("case") and np.isfinite(_numbers(rows, c)).any():
            return c
    raise ModelInputError("the results have no numeric figure to plot")


def plot_study(rows, varied, path, task, sampled=(), figure=None):
    """Draw a study's picture and write it.

    Parameters
    ----------
    rows : list of dict
        The rows (sorted by case).
    varied : list of str
        The grid/zip quantities (in order); the first one or two with several values are the
        axes.
    path : str
        Image file (written atomically).
    task : str
        The task (its default figure).
    sampled : sequence of str, optional
        The Monte-Carlo quantities: a histogram of the figure is drawn.
    figure : str, optional
        The column to draw.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ok = [r for r in rows if r.get("case_status") == "ok"]
    name = pick_figure(ok or rows, task, figure)
    y = _numbers(ok, name)
    axes = [v for v in varied if len({r.get(v) for r in ok}) > 1
            and np.isfinite(_numbers(ok, v)).all()]
    fig = new_figure(figsize=(7, 4.8))
    ax = fig.add_subplot(1, 1, 1)
    if sampled or not axes:
        fin = y[np.isfinite(y)]
        ax.hist(fin, bins=max(5, min(40, int(np.sqrt(max(fin.size, 1))) * 2)), color="C0",
                alpha=0.8)
        for q, ls in ((50, "-"), (95, "--")):
            if fin.size:
                ax.axvline(np.percentile(fin, q), color="C3", ls=ls, lw=1,
                           label=f"{q}th percentile {np.percentile(fin, q):.4g}")
        ax.set_xlabel(name)
        ax.set_ylabel("cases")
        ax.set_title(f"{fin.size} cases ok of {len(rows)}")
        ax.legend()
    elif len(axes) == 1:
        x = _numbers(ok, axes[0])
        order = np.argsort(x)
        ax.plot(x[order], y[order], marker="o", ms=3)
        ax.set_xlabel(axes[0])
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    else:
        xa, ya = _numbers(ok, axes[0]), _numbers(ok, axes[1])
        xs, ys = np.unique(xa), np.unique(ya)
        total, n = np.zeros((ys.size, xs.size)), np.zeros((ys.size, xs.size))
        for xi, yi, v in zip(xa, ya, y):   # the mean over any further varied quantity
            if np.isfinite(v):
                i, j = np.searchsorted(ys, yi), np.searchsorted(xs, xi)
                total[i, j] += v
                n[i, j] += 1
        grid = np.where(n > 0, total / np.maximum(n, 1), np.nan)
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis",
                       extent=(-0.5, xs.size - 0.5, -0.5, ys.size - 0.5))
        ax.set_xticks(range(xs.size), [f"{v:.3g}" for v in xs])
        ax.set_yticks(range(ys.size), [f"{v:.3g}" for v in ys])
        ax.set_xlabel(axes[0])
        ax.set_ylabel(axes[1])
        fig.colorbar(im, ax=ax, label=name + (" (blank: not ok)" if np.isnan(grid).any()
                                               else ""))
    fig.tight_layout()
    save_figure(fig, path)
    return fig
