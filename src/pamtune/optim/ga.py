"""Genetic algorithm with rank-based selection (thesis 7.1, eq. 7.1)."""
from __future__ import annotations

from typing import Any

import numpy as np

from .base import Optimizer, OptionSpec, nonneg_int, one_of, pos_int, positive, unit_closed, unit_open
from .simple import ARCHIVE_RULES, ArchiveRuleMixin


def rank_probabilities(n: int, pc: float) -> np.ndarray:
    """Selection probability of each rank (thesis eq. 7.1), rank 1 = best.

    ``P(r) = Pc (1 - Pc)^(r-1)`` for ``r < N`` and ``P(N) = (1 - Pc)^(N-1)`` for the last rank,
    which takes the remainder so that the probabilities sum to one.  (Eq. 7.1 as printed has a
    garbled middle condition, "r > 1 < N", and its first line is the ``r = 1`` case of the second;
    this is the reading under which the three lines form a distribution.)

    Parameters
    ----------
    n : int
        Population size N >= 1.
    pc : float
        Probability constant Pc in (0, 1).

    Returns
    -------
    ndarray, shape (n,)
    """
    r = np.arange(1, n + 1)
    p = pc * (1.0 - pc) ** (r - 1)
    p[-1] = (1.0 - pc) ** (n - 1)
    return p


class GeneticAlgorithm(ArchiveRuleMixin, Optimizer):
    """Real-coded GA: rank selection (eq. 7.1), uniform crossover, Gaussian mutation, elitism.

    The steps of thesis 7.1: *creation* (``pop_size`` uniform points), *selection* (parents drawn
    with the rank probabilities of :func:`rank_probabilities`), *reproduction* (with probability
    ``crossover_rate`` a child takes each gene from one of two parents at random, else it copies
    the first parent), *mutation* (each gene with probability ``mutation_rate`` gets
    ``N(0, mutation_scale^2)`` in the unit cube, clipped), *populate* (``immigrants`` fresh random
    points per generation) and elitism (the ``elite`` best of the ranked pool pass unchanged).
    The thesis names the steps but fixes none of these operators or numbers: they are pamtune's
    choices.  Under noise (``reevaluate_elite="auto"`` = ``noisy``) elites are evaluated again
    instead of keeping a lucky value forever.

    The ranked pool of a generation is its evaluated children plus the carried elites.  A
    generation is complete when each of its members has a result; asked for more points than the
    generation has left before that, the GA breeds extra members of the same generation.

    Recommendation: ``auto`` = ``argmin-observed`` (deterministic) / ``gp-mean-evaluated`` (noisy).
    """

    name = "ga"
    OPTIONS = {
        "pop_size": OptionSpec(20, lambda v: pos_int(v) and v >= 2, "an integer >= 2",
                               "population size N"),
        "pc": OptionSpec(0.2, unit_open, "a number in (0, 1)", "Pc of eq. 7.1"),
        "crossover_rate": OptionSpec(0.9, unit_closed, "a number in [0, 1]", ""),
        "mutation_rate": OptionSpec(None, lambda v: v is None or unit_closed(v),
                                    "None (= 1/d) or a number in [0, 1]", "per-gene probability"),
        "mutation_scale": OptionSpec(0.1, positive, "a number > 0", "sd in the unit cube"),
        "elite": OptionSpec(1, nonneg_int, "an integer >= 0", "elites per generation"),
        "immigrants": OptionSpec(0, nonneg_int, "an integer >= 0", "random newcomers per generation"),
        "reevaluate_elite": OptionSpec("auto", one_of("auto", True, False), "'auto' | True | False", ""),
        "recommend": OptionSpec("auto", one_of(*ARCHIVE_RULES), " | ".join(ARCHIVE_RULES), ""),
    }

    def _setup(self) -> None:
        o = self.options
        self._init_rule()
        self.pop_size = int(o["pop_size"])
        self.elite = min(int(o["elite"]), self.pop_size - 1)
        self.mutation_rate = o["mutation_rate"] if o["mutation_rate"] is not None else 1.0 / self.dim
        re = o["reevaluate_elite"]
        self.reevaluate_elite = self.noisy if re == "auto" else bool(re)
        self.generation = 0
        self.parents: np.ndarray | None = None   # ranked pool of the previous generation
        self.parent_y: np.ndarray | None = None
        self.carried: list[tuple[np.ndarray, float]] = []  # elites with their values
        self.history_best: list[float] = []
        self._members = list(self.rng.random((self.pop_size, self.dim)))
        self._results: list[float | None] = [None] * self.pop_size
        self._cursor = 0

    # -- breeding -----------------------------------------------------------------------------
    def _child(self) -> np.ndarray:
        if self.parents is None:
            return self.rng.random(self.dim)
        P = rank_probabilities(self.parents.shape[0], float(self.options["pc"]))
        i, j = self.rng.choice(self.parents.shape[0], size=2, p=P)
        a, b = self.parents[i], self.parents[j]
        if self.rng.random() < float(self.options["crossover_rate"]):
            mask = self.rng.random(self.dim) < 0.5
            child = np.where(mask, a, b)
        else:
            child = a.copy()
        mut = self.rng.random(self.dim) < self.mutation_rate
        child = child + mut * self.rng.normal(0.0, float(self.options["mutation_scale"]), self.dim)
        return np.clip(child, 0.0, 1.0)

    def _new_generation(self) -> None:
        # ranked pool of the finished generation (+ carried elites)
        pts = [m for m in self._members] + [c[0] for c in self.carried]
        ys = [float(v) for v in self._results] + [c[1] for c in self.carried]
        order = np.argsort(np.asarray(ys), kind="stable")
        self.parents = np.asarray(pts)[order]
        self.parent_y = np.asarray(ys)[order]
        self.history_best.append(float(self.parent_y[0]))
        self.generation += 1
        elites = [(self.parents[i].copy(), float(self.parent_y[i])) for i in range(self.elite)]
        n_new = self.pop_size - (0 if self.reevaluate_elite else self.elite)
        members: list[np.ndarray] = []
        if self.reevaluate_elite:
            members += [e[0] for e in elites]
            self.carried = []
        else:
            self.carried = elites
        n_imm = min(int(self.options["immigrants"]), n_new - len(members))
        while len(members) < n_new - n_imm:
            members.append(self._child())
        members += list(self.rng.random((n_imm, self.dim)))
        self._members = members
        self._results = [None] * len(members)
        self._cursor = 0

    # -- protocol -----------------------------------------------------------------------------
    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        pts, tags = [], []
        for _ in range(n):
            if self._cursor >= len(self._members):  # extra member of this generation
                self._members.append(self._child())
                self._results.append(None)
            i = self._cursor
            self._cursor += 1
            pts.append(self._members[i])
            tags.append((self.generation, i))
        return np.array(pts), tags

    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        for v, t in zip(y, tags):
            if t is None or t[0] != self.generation:
                continue
            self._results[t[1]] = float(v)
        if all(r is not None for r in self._results):
            self._new_generation()

    @property
    def population(self) -> tuple[np.ndarray, np.ndarray]:
        """The last ranked pool (points in the unit cube, values), best first."""
        if self.parents is None:
            return np.empty((0, self.dim)), np.empty(0)
        return self.parents, self.parent_y

    def _recommend_unit(self) -> np.ndarray:
        return self._archive_recommend()
