"""Plots of identification results (matplotlib's object API: no pyplot, no backend choice)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .result import DynamicFit


def plot_dynamic_fit(fit: DynamicFit, path: str | Path | None = None):
    """Measured vs fitted position (and pressure) of every experiment of a dynamic fit, drawn on a
    :class:`matplotlib.figure.Figure` (saved to ``path`` when given).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    pr = fit._problem
    recs, _ = pr.simulate(pr.to_theta(fit._best_x)[None])
    preds = pr.predictions(recs[0])
    E = len(pr.experiments)
    rows = 2 if pr.use_pressure else 1
    fig = Figure(figsize=(4.2 * E + 0.5, 3.0 * rows + 0.6))
    axes = fig.subplots(rows, E, squeeze=False, sharex="col")
    unit = fit.params.measurement_unit
    for e, (ex, (y, pg)) in enumerate(zip(pr.experiments, preds)):
        ax = axes[0, e]
        ax.plot(ex.t, ex.position, ".", ms=1.5, color="0.55", label="measured")
        ax.plot(ex.t, y, "-", lw=1.2, color="C3", label="fitted model")
        ax.plot(ex.t, ex.setpoint, "k--", lw=0.7, label="set-point")
        ax.set_title(f"experiment {ex.name}: rms {fit.rms_pct.get(ex.name, math.nan):.2f} % of step", fontsize=9)
        ax.set_ylabel(f"position [{unit}]")
        ax.grid(alpha=0.3)
        if e == 0:
            ax.legend(fontsize=7)
        if pr.use_pressure:
            ax = axes[1, e]
            ax.plot(ex.t, ex.pressure / 1e5, ".", ms=1.5, color="0.55")
            ax.plot(ex.t, pg / 1e5, "-", lw=1.2, color="C3")
            ax.set_ylabel("gauge pressure [bar]")
            ax.grid(alpha=0.3)
        axes[-1, e].set_xlabel("time [s]")
    fig.suptitle(f"dynamic fit ({fit.law}): " + ", ".join(
        f"{k.split('.')[-1]}={v:.4g}" for k, v in fit.estimates.items()), fontsize=8)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
