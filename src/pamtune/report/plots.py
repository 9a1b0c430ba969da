"""Plots of simulated and measured responses: defined in :mod:`pamtune.sim.plots` (the room of the
results they draw), importable from here as before."""
from __future__ import annotations

from ..sim.plots import plot_convergence, plot_response, response_window

__all__ = ["plot_response", "plot_convergence", "response_window"]
