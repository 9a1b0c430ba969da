"""``ncma-swoa``: a global CMA-ES phase, then a local smoothing phase (candidate default, issue 14).

Recommendation in phase 2: SWOA's ``model-min`` rule (the convex local model's minimiser in the
window, within the range of its evaluated points); while no convex model fits, the CMA
recommendation at the switch.

Phase 1 (``switch`` x budget evaluations): :class:`pamtune.optim.ncma.NoisyCMA` (CMA-ES with a
noise-averaging population, no step-size inflation).  CMA-ES finds the basin and the scale of the
problem quickly, but under additive noise its step size stalls and its mean keeps wandering.

Phase 2 (the rest): :class:`pamtune.optim.swoa.SWOA` (scale-invariant chooser, local quadratic
smoothing of *all* evaluations, budget-aware shrinking) started in a window centred at the CMA
mean, ``width_sigmas`` CMA standard deviations wide per coordinate, shrinking to
``final_window`` x that width at the budget; every phase-1 evaluation is in its archive, so its
local model averages the noise over all of them.  Recommendation (noisy): phase 1 the CMA mean,
phase 2 SWOA's ``model-min``.  Without a budget it stays in phase 1.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .base import Optimizer, OptionSpec, one_of, positive, unit_open
from .ncma import NoisyCMA
from .swoa import SWOA

__all__ = ["CMAThenSWOA"]


class CMAThenSWOA(Optimizer):
    """CMA-ES (global) then SWOA (local smoothing) on one shared archive; see the module doc.

    Options: ``switch`` (budget fraction of phase 1, default 0.5), ``width_sigmas`` (phase-2
    window in CMA standard deviations, default 4), ``final_window`` (phase-2 window at the budget
    relative to its first window, default 0.25), ``popsize_factor``, ``sigma0`` (phase 1),
    ``recommend`` (phase 1 rule, ``mean`` | ``model``).
    """

    name = "ncma-swoa"
    OPTIONS = {
        "switch": OptionSpec(0.5, unit_open, "a number in (0, 1)", "budget fraction of the CMA phase"),
        "width_sigmas": OptionSpec(4.0, positive, "a number > 0", "phase-2 window / CMA sd"),
        "final_window": OptionSpec(0.25, unit_open, "a number in (0, 1)",
                                   "phase-2 window at the budget / its first window"),
        "popsize_factor": OptionSpec(None, lambda v: v is None or (positive(v) and v <= 50),
                                     "None or a number in (0, 50]", "phase-1 population factor"),
        "sigma0": OptionSpec(0.25, positive, "a number > 0", "phase-1 initial step size"),
        "recommend": OptionSpec("mean", one_of("mean", "model"), "mean | model", "phase-1 rule"),
    }

    def _setup(self) -> None:
        o = self.options
        unit = [(0.0, 1.0)] * self.dim
        self._cma = NoisyCMA(np.asarray(unit), seed=self.seed, noisy=self.noisy, budget=None,
                             sigma0=float(o["sigma0"]), popsize_factor=o["popsize_factor"],
                             noise_handler=False, recommend=o["recommend"], avg_generations=3,
                             max_reevals=10, popsize=None)
        self._swoa: SWOA | None = None
        self.phase = 1
        self._switch_at = (int(round(float(o["switch"]) * self.budget))
                           if self.budget is not None else None)
        self.recommendation_rule = self._cma.recommendation_rule

    def _start_phase2(self) -> None:
        es = self._cma._es
        centre = np.clip(np.asarray(es.mean, dtype=float)[: self.dim], 0.0, 1.0)
        self._cma_mean = np.clip(np.asarray(self._cma.recommend(), dtype=float), 0.0, 1.0)
        sd = float(es.sigma) * np.sqrt(np.maximum(np.diag(es.C), 1e-300))[: self.dim]
        eps0 = np.clip(float(self.options["width_sigmas"]) * sd, 1e-3, 1.0)
        n = max(8, 4 * self.dim)
        remaining = max(1, int(self.budget) - self.n_told)
        K = max(1.0, remaining / n)
        xi = float(self.options["final_window"]) ** (1.0 / K)
        seed = None if self.seed is None else self.seed + 7919
        sw = SWOA(np.asarray([(0.0, 1.0)] * self.dim), seed=seed, noisy=self.noisy,
                  budget=remaining, n_samples=n, xi=xi)
        U, y = self.archive
        if U.shape[0]:
            sw.tell(U, np.where(np.isfinite(y), y, np.nan))  # foreign: archive only
        sw.centre, sw.eps = centre, eps0.copy()
        sw._open_window()
        self._swoa = sw
        self.phase = 2
        self.recommendation_rule = sw.recommendation_rule

    @property
    def natural_batch(self) -> int:
        """One CMA generation (SWOA's windows take any batch)."""
        return int(self._cma._es.popsize)

    def _active(self) -> Optimizer:
        return self._swoa if self.phase == 2 else self._cma

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        if self.phase == 1 and self._switch_at is not None and self.n_told >= self._switch_at:
            self._start_phase2()
        opt = self._active()
        U = opt.ask(n)
        return U, [self.phase] * n

    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        yv = np.where(np.isfinite(y), y, np.nan)
        own = [i for i, t in enumerate(tags) if t == self.phase]
        other = [i for i, t in enumerate(tags) if t != self.phase]
        opt = self._active()
        if own:
            opt.tell(U[own], yv[own])
        if other:  # foreign, or asked in phase 1 and told in phase 2: the archive only
            opt.tell(U[other], yv[other])

    def _recommend_unit(self) -> np.ndarray:
        if not self.noisy:
            return self._argmin_observed()
        if self.phase == 2:
            m = self._swoa.model_minimiser(self.archive[0])   # SWOA's model-min rule on this archive
            if m is not None:
                return m
            # no convex local model yet: SWOA's centre may be a raw noisy draw; keep CMA's mean
            return self._cma_mean
        return np.clip(self._active().recommend(), 0.0, 1.0)
