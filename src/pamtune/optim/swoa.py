"""Shrinking Window Optimization Algorithm (thesis 7.3, eq. 7.6-7.7) and pamtune's improved SWOA."""
from __future__ import annotations

from typing import Any

import numpy as np

from .base import Optimizer, OptionSpec, one_of, pos_int, positive, unit_open, as_finite_worst
from .recommend import fit_local_quadratic, fit_local_quadratic_cv, single_blas_thread

AUTO_BANDWIDTHS = (0.35, 0.5, 0.7, 1.0, 1.5)

_TINY = 1e-12


def thesis_probabilities(J: np.ndarray, J_max: float, J_best: float) -> np.ndarray:
    """Chooser weights of thesis eq. 7.6, ``P_i = |(J_i - J_max) / J_i| * exp(-(J_i - J_best))``.

    The thesis writes ``x_i``, ``x_max`` and ``x_best`` but defines them as objective values of the
    samples (``x_max`` "is the value of the worst solution"), so J values are used.  The weights
    are normalised to sum to one (the thesis's "range from 0 to 1 filled with sub-regions").

    Handling the cases the formula leaves open: ``J_i = 0`` divides by zero and is replaced by
    ``J_i = 1e-12`` in the denominator (the limit: that point is chosen almost surely); failed
    samples (non-finite J) get weight 0; ``J_max`` is the worst *finite* sample; when every weight
    is 0 (e.g. all samples equal) the weights are uniform.  Note the formula depends on the scale
    and offset of J: shifting J by a constant changes the choice, and for J of both signs the
    factor ``|(J_i - J_max)/J_i|`` is not monotone in J_i.

    Parameters
    ----------
    J : ndarray
        Values of the candidates.
    J_max : float
        Worst value among the window's samples.
    J_best : float
        Best value found so far.

    Returns
    -------
    ndarray
        Probabilities, same shape as ``J``, summing to one.
    """
    J = np.asarray(J, dtype=float)
    fin = np.isfinite(J)
    denom = np.where(J == 0.0, _TINY, J)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        w = np.abs((J - J_max) / denom) * np.exp(-(J - J_best))
    w = np.where(fin & np.isfinite(w), w, 0.0)
    s = w.sum()
    if not np.isfinite(s) or s <= 0:
        if np.isinf(s):  # overflow: keep only the infinite weights
            w = np.isinf(w).astype(float)
            return w / w.sum()
        return np.full(J.shape, 1.0 / J.size)
    return w / s


class _SwoaBase(Optimizer):
    """Window mechanics shared by both SWOA variants (see the subclasses)."""

    def _setup(self) -> None:
        o = self.options
        self.N = int(o["n_samples"])
        xi = o["xi"]
        if xi is None:
            xi = self._default_xi()
        self.xi = np.broadcast_to(np.asarray(xi, dtype=float), (self.dim,)).copy()
        self.eps = np.ones(self.dim)  # window widths in the unit cube; the first window is the box
        self.centre = np.full(self.dim, 0.5)
        self.iteration = 0
        self.windows: list[dict[str, Any]] = []
        self.best_u: np.ndarray | None = None
        self.best_y = np.inf
        self._open_window()

    def _default_xi(self) -> float:
        return 0.9

    def window_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Current window [lo, hi] in the unit cube."""
        lo = self.centre - self.eps / 2
        hi = self.centre + self.eps / 2
        return np.clip(lo, 0, 1), np.clip(hi, 0, 1)

    def _first_window_samples(self) -> int:
        return self.N

    def _open_window(self) -> None:
        lo, hi = self.window_bounds()
        self._wlo, self._whi = lo, hi
        n = self._first_window_samples() if self.iteration == 0 else self.N
        self._samples = list(lo + (hi - lo) * self.rng.random((n, self.dim)))
        self._results: list[float | None] = [None] * len(self._samples)
        self._cursor = 0

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        pts, tags = [], []
        for _ in range(n):
            if self._cursor >= len(self._samples):  # extra sample of this window
                self._samples.append(self._wlo + (self._whi - self._wlo) * self.rng.random(self.dim))
                self._results.append(None)
            i = self._cursor
            self._cursor += 1
            pts.append(self._samples[i])
            tags.append((self.iteration, i))
        return np.array(pts), tags

    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        for u, v, t in zip(U, y, tags):
            if v < self.best_y:
                self.best_y, self.best_u = float(v), u.copy()
            if t is None or t[0] != self.iteration:
                continue
            self._results[t[1]] = float(v)
        if all(r is not None for r in self._results):
            S = np.asarray(self._samples)
            J = np.asarray(self._results, dtype=float)
            chosen, info = self._choose(S, J)
            self.windows.append({"iteration": self.iteration, "eps": self.eps.copy(),
                                 "centre": self.centre.copy(), "lo": self._wlo.copy(),
                                 "hi": self._whi.copy(), "samples": S, "J": J,
                                 "chosen": chosen.copy(), **info})
            self.centre = np.clip(chosen, 0.0, 1.0)
            self.eps = self.eps * self.xi  # eq. 7.7
            self.iteration += 1
            self._open_window()

    def _choose(self, S: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        raise NotImplementedError

    def _done(self) -> bool:
        return bool(np.all(self.eps < float(self.options["min_window"])))


class SWOAThesis(_SwoaBase):
    """SWOA exactly as thesis 7.3 describes it (eq. 7.6 chooser, eq. 7.7 shrinking).

    Each iteration samples ``n_samples`` points uniformly in the window (the first window is the
    whole box), gives every candidate the weight of eq. 7.6 (:func:`thesis_probabilities`; the
    candidates are the window's samples plus the best solution found so far, "the best solution is
    always considered"), picks one at random with those weights, centres the next window there and
    shrinks it, ``eps_{i+1} = eps_i * xi`` (eq. 7.7, constant ``xi``: "geometrical window
    shrinking").  Interpretations: the window is clipped to the box (the thesis has no bounds);
    window sizes are relative to the box; defaults ``n_samples=20`` (fig. 46 uses 20 per iteration)
    and ``xi=0.9`` (no value is given).  ``done`` when every window width is below ``min_window``.

    Recommendation: ``argmin-observed`` (the thesis reports the best solution) for deterministic
    objectives; under noise ``window-centre``, the point the chain has chosen last.
    """

    name = "swoa-thesis"
    OPTIONS = {
        "n_samples": OptionSpec(20, pos_int, "an integer >= 1", "samples per window N"),
        "xi": OptionSpec(0.9, lambda v: v is None or (np.all(np.asarray(v, float) > 0) and
                                                     np.all(np.asarray(v, float) <= 1)),
                         "a number or per-parameter sequence in (0, 1]", "convergence factor"),
        "min_window": OptionSpec(1e-6, positive, "a number > 0", "stop below this width"),
        "recommend": OptionSpec("auto", one_of("auto", "argmin-observed", "window-centre"),
                                "auto | argmin-observed | window-centre", ""),
    }

    def _setup(self) -> None:
        super()._setup()
        rule = self.options["recommend"]
        if rule == "auto":
            rule = "window-centre" if self.noisy else "argmin-observed"
        self.recommendation_rule = rule

    def _choose(self, S: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        fin = J[np.isfinite(J)]
        J_max = float(fin.max()) if fin.size else np.inf
        cand = np.vstack([S, self.best_u[None, :]]) if self.best_u is not None else S
        Jc = np.append(J, self.best_y) if self.best_u is not None else J
        P = thesis_probabilities(Jc, J_max, self.best_y)
        i = int(self.rng.choice(len(P), p=P))
        return cand[i], {"candidates": cand, "P": P}

    def _recommend_unit(self) -> np.ndarray:
        if self.recommendation_rule == "window-centre":
            return self.centre.copy()
        return self._argmin_observed()


class SWOA(_SwoaBase):
    """pamtune's SWOA: scale-invariant chooser, surrogate smoothing, budget-aware shrinking.

    Same skeleton as :class:`SWOAThesis` (N samples per window, a chooser, ``eps_{i+1} = eps_i *
    xi``, the best-so-far always a candidate, next window centred at the chosen point), with the
    changes that measurement on the J1/J2 benchmark showed to help (docs/optimizers.md):

    * **smoothing** (``smooth=True``): candidates are compared by the prediction of a
      Gaussian-weighted local quadratic regression fitted to *all* evaluated points around the
      window centre (bandwidth ``bandwidth * max(eps)``), which averages the noise over neighbours
      instead of trusting single draws; with too few points the raw values are used;
    * **candidates**: the window's samples, the best-so-far (by smoothed value when smoothing,
      else by observed value) and, if the local model is convex, its minimiser within the window;
    * **chooser** (scale invariant): ``"rank"``, ``P_i ~ exp(-rank_i / tau)``; ``"softmin"``,
      ``P_i ~ exp(-(J_i - J_min) / (tau * sd(J)))`` on standardised values; ``"greedy"``;
    * **window clipping**: the window keeps its size and is shifted to lie inside the box;
    * **budget-aware shrinking**: with ``xi=None`` and a budget, ``xi`` is set so that the window
      reaches ``final_window`` of the box after ``budget / n_samples`` iterations (0.85 without a
      budget).

    Recommendation: ``auto`` = ``model-min`` under noise (the minimiser of the local quadratic model
    inside the current window and within the range of the window's evaluated points, when the model
    is convex, else the window centre) and ``argmin-observed``
    for deterministic objectives; ``window-centre`` is also available.
    """

    name = "swoa"
    OPTIONS = {
        "n_samples": OptionSpec(None, lambda v: v is None or pos_int(v),
                                "None (= max(8, 4 d)) or an integer >= 1", "samples per window"),
        "xi": OptionSpec(None, lambda v: v is None or (np.all(np.asarray(v, float) > 0) and
                                                      np.all(np.asarray(v, float) <= 1)),
                         "None or a number / per-parameter sequence in (0, 1]", ""),
        "final_window": OptionSpec(0.2, unit_open, "a number in (0, 1)",
                                   "window width reached at the budget"),
        "n_first": OptionSpec(None, lambda v: v is None or pos_int(v),
                              "None (= n_samples) or an integer >= 1",
                              "samples of the first window (the whole box)"),
        "chooser": OptionSpec("rank", one_of("rank", "softmin", "greedy"),
                              "'rank' | 'softmin' | 'greedy'", ""),
        "tau": OptionSpec(1.0, positive, "a number > 0", "chooser temperature"),
        "smooth": OptionSpec(True, one_of(True, False), "True | False", "local quadratic smoothing"),
        "bandwidth": OptionSpec("auto", lambda v: v == "auto" or positive(v), "'auto' or a number > 0",
                                "kernel sd / window width ('auto': leave-one-out CV)"),
        "model": OptionSpec("full", one_of("full", "diag", "auto"), "'full' | 'diag' | 'auto'",
                            "local model: full quadratic, separable (no cross terms), or full "
                            "with a separable fallback while too few points support the full one"),
        "min_window": OptionSpec(1e-6, positive, "a number > 0", "stop below this width"),
        "recommend": OptionSpec("auto", one_of("auto", "argmin-observed", "window-centre", "model-min"),
                                "auto | argmin-observed | window-centre | model-min", ""),
    }

    def _setup(self) -> None:
        if self.options["n_samples"] is None:
            self.options["n_samples"] = max(8, 4 * self.dim)
        super()._setup()
        rule = self.options["recommend"]
        if rule == "auto":
            rule = "model-min" if self.noisy else "argmin-observed"
        self.recommendation_rule = rule

    def _first_window_samples(self) -> int:
        return int(self.options["n_first"] or self.N)

    def _default_xi(self) -> float:
        if self.budget:
            n_first = self.options["n_first"] or int(self.options["n_samples"])
            K = max(1.0, (self.budget - n_first) / int(self.options["n_samples"]))
            return float(self.options["final_window"]) ** (1.0 / K)
        return 0.85

    def window_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Window of width ``eps`` centred at ``centre``, shifted to lie inside the unit cube."""
        w = np.minimum(self.eps, 1.0)
        lo = np.clip(self.centre - w / 2, 0.0, 1.0 - w)
        return lo, lo + w

    def _model(self, lo: np.ndarray | None = None, hi: np.ndarray | None = None) -> Any:
        """Local quadratic model around the window centre (None if not enough points)."""
        if not self.options["smooth"]:
            return None
        U, y = self.archive
        if lo is None:
            lo, hi = self._wlo, self._whi
        scale = float(np.max(self.eps))
        bw = self.options["bandwidth"]
        diag_first = self.options.get("model") == "diag"
        if bw == "auto":
            bws = [b * scale for b in AUTO_BANDWIDTHS]
            m = fit_local_quadratic_cv(U, y, self.centre, bws, lo, hi, diag=diag_first)
            if m is None and self.options.get("model") == "auto":
                m = fit_local_quadratic_cv(U, y, self.centre, bws, lo, hi, diag=True)
            return m
        m = fit_local_quadratic(U, y, self.centre, float(bw) * scale, diag=diag_first)
        if m is None and self.options.get("model") == "auto":
            m = fit_local_quadratic(U, y, self.centre, float(bw) * scale, diag=True)
        return m

    def _choose(self, S: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        with single_blas_thread():
            return self._choose_smoothed(S, J)

    def _choose_smoothed(self, S: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        model = self._model()
        U, y = self.archive
        lo, hi = self._wlo, self._whi
        if model is not None:
            inwin = np.all((U >= lo - 1e-12) & (U <= hi + 1e-12), axis=1)
            pool = U[inwin] if inwin.any() else U
            pv = model.predict(pool)
            best = pool[int(np.argmin(pv))]
            cand = [S, best[None, :]]
            m = model.minimiser(lo, hi)
            if m is not None:
                cand.append(m[None, :])
            cand = np.vstack(cand)
            val = model.predict(cand)
        else:
            b = self.best_u if self.best_u is not None else S[0]
            cand = np.vstack([S, b[None, :]])
            val = as_finite_worst(np.append(J, self.best_y))
        P = self._probabilities(val)
        i = int(self.rng.choice(len(P), p=P))
        return cand[i], {"candidates": cand, "P": P, "smoothed": model is not None}

    def _probabilities(self, val: np.ndarray) -> np.ndarray:
        ch = self.options["chooser"]
        tau = float(self.options["tau"])
        if ch == "greedy":
            P = np.zeros(val.size)
            P[int(np.argmin(val))] = 1.0
            return P
        if ch == "rank":
            r = np.argsort(np.argsort(val, kind="stable"), kind="stable")
            w = np.exp(-r / tau)
        else:
            s = float(np.std(val))
            w = np.exp(-(val - val.min()) / (tau * s)) if s > 0 else np.ones(val.size)
        return w / w.sum()

    def _recommend_unit(self) -> np.ndarray:
        rule = self.recommendation_rule
        if rule == "argmin-observed":
            return self._argmin_observed()
        if rule == "model-min":
            m = self.model_minimiser(self.archive[0])
            if m is not None:
                return m
        return self.centre.copy()

    def model_minimiser(self, U: np.ndarray) -> np.ndarray | None:
        """The local model's minimiser in the current window, not beyond the points of ``U`` (unit
        coordinates) evaluated inside it (the quadratic is not trusted where it has no data: on the
        virtual bench it once extrapolated to the box face kp = 0); None without a convex model."""
        lo, hi = self.window_bounds()
        with single_blas_thread():
            model = self._model(lo, hi)
        if model is None:
            return None
        inwin = np.all((U >= lo - 1e-12) & (U <= hi + 1e-12), axis=1)
        if inwin.sum() > self.dim:
            lo = np.maximum(lo, U[inwin].min(axis=0))
            hi = np.minimum(hi, U[inwin].max(axis=0))
        return model.minimiser(lo, hi)
