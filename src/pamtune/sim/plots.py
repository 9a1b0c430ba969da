"""Plots of simulated and measured responses (``SimulationResult.plot``, reports).

In the ``sim`` room, beside the results it draws, so that ``result.plot()`` imports nothing from a
higher room; :mod:`pamtune.report.plots` re-exports it.

Drawn on :class:`matplotlib.figure.Figure` objects (matplotlib's object API): no pyplot state and no
``matplotlib.use()`` here, so importing pamtune never changes the caller's backend; a figure is
saved with ``fig.savefig`` and shown in a notebook by returning it.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from matplotlib.figure import Figure


def response_window(results: Sequence, factor: float = 4.0, min_fraction: float = 0.02,
                    coarse_band: float = 0.1) -> float:
    """End of the time window in which the step responses of ``results`` happen [s after t0].

    The larger of ``factor`` times the median 98 % time (first entry into the 2 % band) and 1.2
    times the median time after which the responses stay within ``coarse_band`` of the step
    (an overshoot's decay; a small limit cycle stays inside it), over the responses that reach
    the band: a single slow response does not stretch the window (the inset shows the whole
    record). At least ``min_fraction`` of the record; the whole record if none reaches the band.
    """
    t98, t_in = [], []
    span = 0.0
    for r in results:
        t = np.asarray(r.t, float)
        span = max(span, float(t[-1] - t[0]))
        sp = np.asarray(r.signals["setpoint"], float)
        y = np.asarray(r.y, float)
        y0 = float(r.metrics.get("y0", y[0])) if isinstance(getattr(r, "metrics", None), dict) else float(y[0])
        step = float(sp[-1] - y0)
        if step == 0 or not np.all(np.isfinite(y)):
            continue
        err = np.abs(y - sp[-1])
        inside = np.flatnonzero(err <= 0.02 * abs(step))
        if inside.size:
            t98.append(float(t[inside[0]] - t[0]))
        out = np.flatnonzero(err > coarse_band * abs(step))
        if out.size < t.size:
            t_in.append(float(t[min(out[-1] + 1, t.size - 1)] - t[0]) if out.size else 0.0)
    if not t98 or span <= 0:
        return span
    w = factor * float(np.median(t98))
    if t_in:
        w = max(w, 1.2 * float(np.median(t_in)))
    return float(min(span, max(w, min_fraction * span)))


def plot_response(results: Sequence, labels: Sequence[str] | None = None, path: str | None = None,
                  title: str | None = None, signals: bool = True, colors: Sequence[str] | None = None,
                  zoom: bool | float = True):
    """Step responses of one or more :class:`~pamtune.sim.SimulationResult`.

    Top: output and set-point (axis label and unit from the parameter set, e.g. ``position [m]``
    or ``angle [deg]``); middle: muscle gauge pressure [bar]; bottom: controller output (PWM duty,
    positive = fill valve, negative = exhaust valve).

    Parameters
    ----------
    results : sequence of SimulationResult
    labels : sequence of str, optional
        Legend entries.
    path : str, optional
        Save there (PNG).
    title : str, optional
    signals : bool
        Also the pressure and duty rows.
    colors : sequence of str, optional
        One matplotlib colour per result (keep an optimiser's colour across figures).
    zoom : bool or float
        True: the time axis shows the response window (:func:`response_window`) and an inset on
        the top row shows the whole record; a float: that window [s]; False: the whole record.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..params.labels import labels_for

    nrows = 3 if signals else 1
    fig = Figure(figsize=(8, 2.6 * nrows + 0.6))
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)
    axes = axes[:, 0]
    lab = labels_for(results[0].params) if results else None
    t0 = float(results[0].t[0]) if results else 0.0
    span = max((float(r.t[-1] - r.t[0]) for r in results), default=0.0)
    window = (response_window(results) if zoom is True else float(zoom)) if zoom and results else span
    zoomed = 0 < window < 0.8 * span
    for k, r in enumerate(results):
        name = labels[k] if labels else repr(r).split("(", 1)[1].rsplit(",", 2)[0]
        c = colors[k] if colors else f"C{k % 10}"
        axes[0].plot(r.t, r.y, lw=1.2, label=name, color=c)
        if signals:
            axes[1].plot(r.t, r.signals["pressure_gauge_pa"] / 1e5, lw=0.9, color=c)
            axes[2].plot(r.t, r.signals["u"], lw=0.6, color=c)
    if results:
        axes[0].plot(results[0].t, results[0].signals["setpoint"], "k--", lw=0.8, label="set-point")
    axes[0].set_ylabel(lab.output_label if lab else "output")
    axes[0].legend(fontsize=7, loc="lower right" if zoomed else "best")
    if signals:
        axes[1].set_ylabel("gauge pressure [bar]")
        axes[2].set_ylabel("PWM duty u [-]")
    axes[-1].set_xlabel("time [s]" + (f" (first {window:.3g} s of {span:.3g} s; inset: all)" if zoomed else ""))
    for ax in axes:
        ax.grid(alpha=0.3)
    if zoomed:
        axes[-1].set_xlim(t0, t0 + window)
        ins = axes[0].inset_axes([0.36, 0.1, 0.3, 0.42])
        for k, r in enumerate(results):
            ins.plot(r.t, r.y, lw=0.8, color=colors[k] if colors else f"C{k % 10}")
        ins.plot(results[0].t, results[0].signals["setpoint"], "k--", lw=0.6)
        ins.axvspan(t0, t0 + window, color="0.85", zorder=0)
        ins.set_title(f"whole record, {span:.3g} s", fontsize=7)
        ins.tick_params(labelsize=6)
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=110)
    return fig


def plot_convergence(costs: np.ndarray, label: str, ax=None, color: str | None = None):
    """Best-so-far cost against evaluations on ``ax`` (a new figure's axes when None)."""
    ax = ax if ax is not None else Figure().subplots()
    c = np.asarray(costs, dtype=float)
    c = np.where(np.isfinite(c), c, np.nan)
    best = np.fmin.accumulate(np.nan_to_num(c, nan=np.inf))
    ax.plot(np.arange(1, len(c) + 1), best, label=label, color=color)
    return ax
