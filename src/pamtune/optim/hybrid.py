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

__all__ = ["CMAThenSWOA", "NoisyAuto", "landscape_test"]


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


def landscape_test(U: np.ndarray, y: np.ndarray) -> dict[str, float] | None:
    """Is a noisy landscape separable with additive noise?  Statistics of ``ncma-auto``'s switch.

    Two global least-squares quadratics of the evaluations (unit coordinates, standardised):
    an additive one ``[1, u_i, u_i^2]`` (no cross terms) and the full one (with ``u_i u_j``).

    * ``sep_ratio``: leave-one-out mean squared error of the additive model over the full
      model's (closed form from the hat matrix).  About 1 or below when cross terms explain
      nothing (a separable landscape such as J1/J2), far above 1 on rotated, ill-conditioned or
      coupled ones.
    * ``het_rho``: Spearman correlation of the full model's absolute residuals with its fitted
      values.  Near 0 for additive noise; clearly positive for noise that grows with the value
      (the multiplicative noise of COCO's noisy testbed).

    Parameters
    ----------
    U : ndarray (n, d)
        Evaluated points.
    y : ndarray (n,)
        Their (noisy) values; non-finite values are dropped.

    Returns
    -------
    dict or None
        ``{"sep_ratio", "het_rho", "n"}``, or None with too few finite points for the full model.
    """
    from scipy.stats import spearmanr

    fin = np.isfinite(y)
    U, y = np.asarray(U, float)[fin], np.asarray(y, float)[fin]
    n, d = U.shape
    sd = U.std(axis=0)
    if n == 0 or np.any(sd <= 0):
        return None
    Z = (U - U.mean(axis=0)) / sd
    iu = np.triu_indices(d, 1)
    A = np.hstack([np.ones((n, 1)), Z, Z ** 2])
    F = np.hstack([A, (Z[:, :, None] * Z[:, None, :])[:, iu[0], iu[1]]])
    if n < F.shape[1] + 5:
        return None

    def loo(M: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        Q, _ = np.linalg.qr(M)
        fit = Q @ (Q.T @ y)
        h = np.minimum(np.einsum("ij,ij->i", Q, Q), 1.0 - 1e-9)
        r = y - fit
        return float(np.mean((r / (1.0 - h)) ** 2)), r, fit

    mse_a, _, _ = loo(A)
    mse_f, r, fit = loo(F)
    rho = float(spearmanr(np.abs(r), fit).statistic) if np.ptp(fit) > 0 else 0.0
    return {"sep_ratio": mse_a / mse_f if mse_f > 0 else np.inf,
            "het_rho": rho if np.isfinite(rho) else 0.0, "n": int(n)}


class NoisyAuto(CMAThenSWOA):
    """``ncma-auto``: ``ncma``, handing J1/J2-like landscapes to ``swoa`` after a probe.

    The first ``probe`` x budget evaluations are ``ncma``'s (CMA-ES with a noise-averaging
    population, recommending its mean).  Then :func:`landscape_test` looks at them: when the
    landscape looks **separable** (``sep_ratio <= sep_max``) **and its noise additive**
    (``het_rho <= het_max``), the rest of the budget goes to a fresh ``swoa`` (whole-box first
    window, its budget-aware shrinking planned for the evaluations left, every probe evaluation
    in its archive for its local models), recommending ``swoa``'s ``model-min``; otherwise
    ``ncma`` continues unchanged, so on every other landscape the run *is* an ``ncma`` run
    (same seed, same points).  Without a budget it stays ``ncma``.

    Why: under additive noise that is large against the differences near the optimum (J1/J2)
    CMA-ES's step size stalls and its mean wanders, while SWOA's local regression over all
    evaluations in a shrinking window averages the noise; under noise that shrinks with the
    value (COCO's testbed) and on coupled landscapes, CMA-ES is the better one (measured:
    docs/optimizers.md, "The default tuner").

    Options: ``probe`` (budget fraction, default 0.25), ``sep_max`` (1.05), ``het_max`` (0.3),
    ``force`` (``"auto"`` | ``"ncma"`` | ``"swoa"``: skip the test, for development).
    ``self.decision`` holds the statistics and the choice after the probe.
    """

    name = "ncma-auto"
    OPTIONS = {
        "probe": OptionSpec(0.25, unit_open, "a number in (0, 1)", "budget fraction of the probe"),
        "sep_max": OptionSpec(1.05, positive, "a number > 0", "largest additive/full LOO-MSE ratio"),
        "het_max": OptionSpec(0.3, lambda v: isinstance(v, (int, float)) and -1 <= v <= 1,
                              "a number in [-1, 1]", "largest |residual|-vs-fit Spearman rho"),
        "sep_max2": OptionSpec(0.9, positive, "a number > 0",
                               "a clearly separable landscape (ratio <= this) ..."),
        "het_max2": OptionSpec(0.55, lambda v: isinstance(v, (int, float)) and -1 <= v <= 1,
                               "a number in [-1, 1]", "... may show this much rho (model misfit)"),
        "force": OptionSpec("auto", one_of("auto", "ncma", "swoa"), "auto | ncma | swoa",
                            "skip the landscape test"),
        "start": OptionSpec("scheduled", one_of("scheduled", "fresh"), "scheduled | fresh",
                            "swoa's start: the window a full-budget swoa would have now, centred "
                            "at the CMA mean, or a fresh whole-box swoa for the evaluations left"),
    }

    def _setup(self) -> None:
        o = self.options
        o.update(switch=float(o["probe"]), width_sigmas=4.0, final_window=0.25, popsize_factor=None,
                 sigma0=0.25, recommend="selected-mean")
        super()._setup()
        self.decision: dict[str, Any] | None = None

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        if self.phase == 1 and self._switch_at is not None and self.n_told >= self._switch_at:
            self._decide()
        opt = self._active()
        U = opt.ask(n)
        return U, [self.phase] * n

    def _decide(self) -> None:
        U, y = self.archive
        force = self.options["force"]
        stats = landscape_test(U, y) if force == "auto" else None
        if force == "swoa":
            to_swoa = True
        elif force == "ncma" or stats is None:
            to_swoa = False
        else:
            o = self.options
            sep, het = stats["sep_ratio"], stats["het_rho"]
            to_swoa = ((sep <= float(o["sep_max"]) and het <= float(o["het_max"]))
                       or (sep <= float(o["sep_max2"]) and het <= float(o["het_max2"])))
        self.decision = {**(stats or {}), "at": int(self.n_told), "to": "swoa" if to_swoa else "ncma"}
        self._switch_at = None
        if not to_swoa:
            return
        self._cma_mean = np.clip(np.asarray(self._cma.recommend(), dtype=float), 0.0, 1.0)
        seed = None if self.seed is None else self.seed + 7919
        unit = np.asarray([(0.0, 1.0)] * self.dim)
        if self.options["start"] == "fresh":
            sw = SWOA(unit, seed=seed, noisy=self.noisy, budget=max(1, int(self.budget) - self.n_told))
        else:
            sw = SWOA(unit, seed=seed, noisy=self.noisy, budget=int(self.budget))
        if U.shape[0]:
            sw.tell(U, np.where(np.isfinite(y), y, np.nan))  # foreign: archive only
        if self.options["start"] == "scheduled":
            # the window swoa would have after these evaluations (its own schedule), at the CMA mean
            k = max(0.0, (self.n_told - sw._first_window_samples()) / float(sw.N))
            sw.eps = np.ones(self.dim) * float(sw.xi[0]) ** k
            sw.centre = np.asarray(self._cma._es.mean, dtype=float)[: self.dim].clip(0.0, 1.0)
            sw._open_window()
        self._swoa = sw
        self.phase = 2
        self.recommendation_rule = sw.recommendation_rule
