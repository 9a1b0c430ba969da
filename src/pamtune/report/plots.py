"""Plots of simulated and measured responses."""
from __future__ import annotations

from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_response(results: Sequence, labels: Sequence[str] | None = None, path: str | None = None,
                  title: str | None = None, signals: bool = True):
    """Step responses of one or more :class:`~pamtune.sim.SimulationResult`.

    Top: output and set-point; middle: muscle gauge pressure; bottom: controller output (PWM duty,
    positive = fill valve, negative = exhaust valve).

    Returns
    -------
    matplotlib.figure.Figure
    """
    nrows = 3 if signals else 1
    fig, axes = plt.subplots(nrows, 1, figsize=(8, 2.6 * nrows + 0.6), sharex=True, squeeze=False)
    axes = axes[:, 0]
    unit = results[0].params.measurement_unit if results else ""
    for k, r in enumerate(results):
        lab = labels[k] if labels else repr(r).split("(", 1)[1].rsplit(",", 2)[0]
        axes[0].plot(r.t, r.y, lw=1.2, label=lab)
        if signals:
            axes[1].plot(r.t, r.signals["pressure_gauge_pa"] / 1e5, lw=0.9)
            axes[2].plot(r.t, r.signals["u"], lw=0.6)
    if results:
        axes[0].plot(results[0].t, results[0].signals["setpoint"], "k--", lw=0.8, label="set-point")
    axes[0].set_ylabel(f"output [{unit}]")
    axes[0].legend(fontsize=7, loc="best")
    if signals:
        axes[1].set_ylabel("gauge pressure [bar]")
        axes[2].set_ylabel("u (duty)")
    axes[-1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig


def plot_convergence(costs: np.ndarray, label: str, ax=None):
    """Best-so-far cost against evaluations on ``ax``."""
    ax = ax or plt.gca()
    c = np.asarray(costs, dtype=float)
    c = np.where(np.isfinite(c), c, np.nan)
    best = np.fmin.accumulate(np.nan_to_num(c, nan=np.inf))
    ax.plot(np.arange(1, len(c) + 1), best, label=label)
    return ax
