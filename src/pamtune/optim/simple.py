"""Baselines: pure random search, brute-force grid and finite-difference gradient descent."""
from __future__ import annotations

from typing import Any

import numpy as np

from .base import Optimizer, OptionSpec, one_of, pos_int, positive, as_finite_worst
from .recommend import best_mean, gp_mean_evaluated

ARCHIVE_RULES = ("auto", "argmin-observed", "best-mean", "gp-mean-evaluated")


class ArchiveRuleMixin:
    """Recommendation from the archive of evaluated points, chosen by the ``recommend`` option.

    ``auto`` is ``argmin-observed`` for deterministic objectives and ``gp-mean-evaluated`` under
    noise (never the raw argmin of noisy observations).
    """

    def _init_rule(self: Any) -> None:
        rule = self.options.get("recommend", "auto")
        if rule == "auto":
            rule = "gp-mean-evaluated" if self.noisy else "argmin-observed"
        self.recommendation_rule = rule

    def _archive_recommend(self: Any) -> np.ndarray:
        U, y = self.archive
        if self.recommendation_rule == "argmin-observed":
            return U[int(np.argmin(y))]
        if self.recommendation_rule == "best-mean":
            return best_mean(U, y)
        return gp_mean_evaluated(U, y)


_REC = OptionSpec("auto", one_of(*ARCHIVE_RULES), " | ".join(ARCHIVE_RULES),
                  "recommendation rule")


class RandomSearch(ArchiveRuleMixin, Optimizer):
    """Pure random search: independent uniform samples over the box (the thesis's 7.4 baseline).

    ``ask(n)`` draws ``rng.random((n, d))``, so the stream is the same for any batching.
    Recommendation: see :class:`ArchiveRuleMixin`.
    """

    name = "random"
    OPTIONS = {"recommend": _REC}

    def _setup(self) -> None:
        self._init_rule()

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        return self.rng.random((n, self.dim)), [None] * n

    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        pass

    def _recommend_unit(self) -> np.ndarray:
        return self._archive_recommend()


class GridSearch(ArchiveRuleMixin, Optimizer):
    """Brute force (thesis 6.8.2.2): a full factorial grid over the box, including its faces.

    The resolution is ``points_per_dim`` or, if not given, ``floor(budget ** (1/d))`` (at least 2;
    10 without a budget).  Points are asked in C order; after the whole grid was asked it is asked
    again from the start (repeats, useful for averaging under noise).  ``done`` once every grid
    point has a result.  Recommendation: ``auto`` = ``argmin-observed`` (deterministic) or
    ``gp-mean-evaluated`` (noisy); ``best-mean`` is useful once the grid was repeated.
    """

    name = "grid"
    OPTIONS = {
        "points_per_dim": OptionSpec(None, lambda v: v is None or (pos_int(v) and v >= 2),
                                     "None or an integer >= 2", "grid points per parameter"),
        "recommend": _REC,
    }

    def _setup(self) -> None:
        self._init_rule()
        k = self.options["points_per_dim"]
        if k is None:
            k = max(2, int(np.floor(self.budget ** (1.0 / self.dim) + 1e-9))) if self.budget else 10
        self.points_per_dim = int(k)
        self.n_grid = self.points_per_dim ** self.dim
        self._next = 0
        self._seen: set[int] = set()

    def _point(self, i: int) -> np.ndarray:
        idx = np.unravel_index(i % self.n_grid, (self.points_per_dim,) * self.dim)
        return np.asarray(idx, dtype=float) / (self.points_per_dim - 1)

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        ids = list(range(self._next, self._next + n))
        self._next += n
        return np.array([self._point(i) for i in ids]), [i % self.n_grid for i in ids]

    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        self._seen.update(t for t in tags if t is not None)

    def _done(self) -> bool:
        return len(self._seen) >= self.n_grid

    def _recommend_unit(self) -> np.ndarray:
        return self._archive_recommend()


class FiniteDifferenceGD(Optimizer):
    """Gradient descent with a central finite-difference gradient (thesis 4.2.2, eq. 4.10).

    ``x_{n+1} = x_n - gamma * grad F(x_n)`` with ``grad_k F ~ (F(x + h e_k) - F(x - h e_k)) / (2h)``
    (the thesis: "the gradient can be substituted by the finite difference").  Interpretations,
    since the thesis gives no numbers: everything is in the unit cube; the start is the box centre;
    the stencil points are clipped into the cube (one-sided widths are then used); each iteration
    costs ``2 d`` evaluations; the iterate is clipped into the cube.  ``gamma`` is in unit-cube
    units per objective unit, so it depends on the objective's scale (as in eq. 4.10);
    ``normalize=True`` (a pamtune option, not the thesis) uses ``gamma * g / |g|`` instead and
    halves ``gamma`` whenever a step did not lower the centre estimate.  Asked for more points
    than the stencil has left, it repeats stencil points (their results are averaged).
    ``done`` when the step is below ``tol`` or after ``max_iter`` iterations.

    Recommendation: ``current-iterate`` (the thesis's answer), never the argmin of observations.
    """

    name = "fdgd"
    OPTIONS = {
        "learning_rate": OptionSpec(1e-3, positive, "a number > 0", "gamma (unit cube / J unit)"),
        "fd_step": OptionSpec(0.01, lambda v: positive(v) and v < 0.5, "a number in (0, 0.5)",
                              "finite-difference half width h (unit cube)"),
        "normalize": OptionSpec(False, one_of(True, False), "True | False", "normalised steps"),
        "tol": OptionSpec(1e-6, positive, "a number > 0", "stop when the step is below this"),
        "max_iter": OptionSpec(10_000, pos_int, "an integer >= 1", "maximum iterations"),
    }

    def _setup(self) -> None:
        self.x = np.full(self.dim, 0.5)
        self.gamma = float(self.options["learning_rate"])
        self.h = float(self.options["fd_step"])
        self.iteration = 0
        self._last_step = np.inf
        self._prev_centre_est: float | None = None
        self.recommendation_rule = "current-iterate"
        self._new_stencil()

    def _new_stencil(self) -> None:
        d = self.dim
        pts = []
        for k in range(d):
            for s in (+1, -1):
                p = self.x.copy()
                p[k] = np.clip(p[k] + s * self.h, 0.0, 1.0)
                pts.append(p)
        self._stencil = np.array(pts)
        self._sum = np.zeros(2 * d)
        self._cnt = np.zeros(2 * d, dtype=int)
        self._cursor = 0

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        m = self._stencil.shape[0]
        ids = [(self._cursor + i) % m for i in range(n)]
        self._cursor += n
        return self._stencil[ids], [(self.iteration, i) for i in ids]

    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        y = as_finite_worst(self.archive[1])[-len(tags):]  # failed -> worse than all seen
        for t, v in zip(tags, y):
            if t is None or t[0] != self.iteration:
                continue
            self._sum[t[1]] += v
            self._cnt[t[1]] += 1
        if np.all(self._cnt > 0):
            self._step()

    def _step(self) -> None:
        f = self._sum / self._cnt
        d = self.dim
        g = np.empty(d)
        for k in range(d):
            width = self._stencil[2 * k, k] - self._stencil[2 * k + 1, k]
            g[k] = (f[2 * k] - f[2 * k + 1]) / width if width > 0 else 0.0
        centre_est = float(f.mean())
        if self.options["normalize"]:
            if self._prev_centre_est is not None and centre_est >= self._prev_centre_est:
                self.gamma *= 0.5
            gn = np.linalg.norm(g)
            step = self.gamma * g / gn if gn > 0 else np.zeros(d)
        else:
            step = self.gamma * g
        self._prev_centre_est = centre_est
        new = np.clip(self.x - step, 0.0, 1.0)
        self._last_step = float(np.linalg.norm(new - self.x))
        self.x = new
        self.iteration += 1
        self._new_stencil()

    def _done(self) -> bool:
        return self._last_step < float(self.options["tol"]) or self.iteration >= self.options["max_iter"]

    def _recommend_unit(self) -> np.ndarray:
        return self.x.copy()
