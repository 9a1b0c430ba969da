"""``ncma``: CMA-ES for noisy, budgeted studies (pamtune's candidate default tuner, issue 14).

pycma's CMA-ES (the wrapper :class:`pamtune.optim.peers.PyCMA`: its own random state, stages,
deterministic replay) with settings for a noisy objective and a small budget:

* population ``popsize_factor`` times pycma's default ``4 + 3 ln d`` (a larger population
  averages the noise in the recombined mean);
* no ``cma.NoiseHandler`` by default (``noise_handler=True`` turns it on): the handler spends
  evaluations on re-evaluations and *inflates* the step size when it detects noise, which keeps
  the mean from settling on an objective with additive noise;
* recommendation ``recommend``:

  ``"selected-mean"`` (default under noise)
      the recombination-weighted mean of the last generation's selected points *as evaluated*
      (pycma's weights, best first).  It equals pycma's new mean wherever the box does not
      bind; near a face it stays among the evaluated points, where ``xfavorite`` (the bound
      transform of the internal mean) can sit on the face itself: on the virtual bench the
      mean drifted to kp = 0.1 of 0-5000 while the selected points were near kp = 300;
  ``"mean"``
      the distribution mean ``xfavorite`` (pycma's own noise-aware recommendation; the
      default before this change);
  ``"mean-avg"``
      the average of the means of the last ``avg_generations`` generations (a further
      noise average along the path of the mean);
  ``"model"``
      the minimiser of a Gaussian-weighted local quadratic model of *all* evaluations around the
      mean (bandwidth by leave-one-out CV, as in ``swoa``), kept inside the mean +- 2 sigma box
      of the current distribution; the mean when no convex model fits.

Development and measurements: docs/optimizers.md ("The default tuner").
"""
from __future__ import annotations

import math

import numpy as np

from .base import OptionSpec, one_of, pos_int, positive
from .peers import PyCMA
from .recommend import fit_local_quadratic_cv, single_blas_thread

__all__ = ["NoisyCMA"]


class NoisyCMA(PyCMA):
    """CMA-ES with a noise-averaging population and a mean/model recommendation.

    Options: ``sigma0`` (unit cube, default 0.25), ``popsize_factor`` (default 2),
    ``noise_handler`` (default False), ``recommend`` (``"mean"`` | ``"mean-avg"`` | ``"model"``),
    ``avg_generations`` (for ``"mean-avg"``, default 3), ``max_reevals`` (noise handler).
    Deterministic objectives (``noisy=False``) use pycma's defaults (factor 1) and recommend
    ``xbest`` (argmin-observed) unless options say otherwise.
    """

    name = "ncma"
    OPTIONS = {
        "sigma0": OptionSpec(0.25, positive, "a number > 0", "initial step size (unit cube)"),
        "popsize_factor": OptionSpec(None, lambda v: v is None or (positive(v) and v <= 50),
                                     "None or a number in (0, 50]",
                                     "population / pycma's default (None: 2 if noisy else 1)"),
        "noise_handler": OptionSpec(False, one_of(True, False), "True | False", "cma.NoiseHandler"),
        "recommend": OptionSpec("selected-mean", one_of("selected-mean", "mean", "mean-avg", "model"),
                                "selected-mean | mean | mean-avg | model", "recommendation rule under noise"),
        "avg_generations": OptionSpec(3, pos_int, "an integer >= 1", "generations averaged"),
        "max_reevals": OptionSpec(10, pos_int, "an integer >= 1", "noise handler's maximum"),
        "sigma_final": OptionSpec(None, lambda v: v is None or positive(v), "None or a number > 0",
                                  "budget-aware cap: the largest coordinate sd (unit cube) is at "
                                  "most sigma0 * (sigma_final / sigma0) ** (told / budget)"),
        "popsize": OptionSpec(None, lambda v: v is None or (pos_int(v) and v >= 2),
                              "None or an integer >= 2", "explicit population (overrides the factor)"),
    }

    def _setup(self) -> None:
        f = self.options["popsize_factor"]
        if f is None:
            f = 2.0 if self.noisy else 1.0
        if self.options["popsize"] is None:
            base = 4 + int(3 * math.log(self.dim))
            self.options["popsize"] = max(2, int(round(f * base)))
        nh = bool(self.options["noise_handler"])
        want_noisy = self.noisy
        self.noisy = want_noisy and nh  # the parent builds the NoiseHandler only when noisy
        try:
            self._means: list[np.ndarray] = []
            super()._setup()
        finally:
            self.noisy = want_noisy
        rule = self.options["recommend"]
        self.recommendation_rule = {"selected-mean": "selected-mean", "mean": "population-mean",
                                    "mean-avg": "mean-average", "model": "model-min"}[rule] \
            if self.noisy else "argmin-observed"

    def _new_generation(self) -> None:
        fit = getattr(self, "_fit", None)
        if hasattr(self, "_es") and fit is not None and len(fit) == len(self._X):
            # the generation just told: its selected points as evaluated, pycma's weights
            w = np.asarray(self._es.sp.weights, dtype=float)[: int(self._es.sp.weights.mu)]
            order = np.argsort(np.asarray(fit, dtype=float), kind="stable")[: w.size]
            P = np.asarray([self._X[i][: self.dim] for i in order], dtype=float)
            self._selected_mean = np.clip(w @ P / w.sum(), 0.0, 1.0)
        if hasattr(self, "_es"):
            self._means.append(np.clip(np.asarray(self._es.mean, dtype=float)[: self.dim], 0.0, 1.0))
            del self._means[:-50]
            self._cap_sigma()
        super()._new_generation()

    def _cap_sigma(self) -> None:
        """The budget-aware step-size cap of option ``sigma_final`` (no-op without it or a budget).

        Under noise CMA-ES's step size stalls (selection is partly random, so the evolution path
        does not shorten) and the mean keeps wandering at the scale of sigma; the cap shrinks the
        search geometrically to ``sigma_final`` at the budget, as SWOA shrinks its window."""
        sf = self.options["sigma_final"]
        if sf is None or not self.budget:
            return
        s0 = float(self.options["sigma0"])
        t = min(1.0, self.n_told / float(self.budget))
        cap = s0 * (float(sf) / s0) ** t
        sd = float(self._es.sigma) * float(np.sqrt(np.max(np.diag(self._es.C))))
        if sd > cap:
            self._es.sigma *= cap / sd

    def _recommend_unit(self) -> np.ndarray:
        r = self._es.result
        mean = np.clip(np.asarray(r.xfavorite, dtype=float)[: self.dim], 0.0, 1.0)
        if not self.noisy:
            return (np.clip(np.asarray(r.xbest, dtype=float)[: self.dim], 0.0, 1.0)
                    if r.xbest is not None else mean)
        rule = self.options["recommend"]
        if rule == "selected-mean":
            sm = getattr(self, "_selected_mean", None)
            return mean if sm is None else sm
        if rule == "mean-avg" and self._means:
            k = int(self.options["avg_generations"])
            return np.clip(np.mean(self._means[-k:], axis=0), 0.0, 1.0)
        if rule == "model":
            return self._model_min(mean)
        return mean

    def _model_min(self, mean: np.ndarray) -> np.ndarray:
        U, y = self.archive
        sd = float(self._es.sigma) * np.sqrt(np.maximum(np.diag(self._es.C), 1e-300))[: self.dim]
        half = np.clip(2.0 * sd, 1e-6, 0.5)
        lo, hi = np.clip(mean - half, 0.0, 1.0), np.clip(mean + half, 0.0, 1.0)
        base = float(np.mean(half))
        bws = [base * k for k in (0.5, 1.0, 2.0)]
        with single_blas_thread():
            m = fit_local_quadratic_cv(U, y, mean, bws, lo, hi)
        if m is None:
            return mean
        x = m.minimiser(lo, hi)
        return mean if x is None else x
