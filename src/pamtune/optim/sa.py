"""Simulated Annealing with the crystallisation heuristic (thesis 4.2.6, fig. 22; 6.8.1.1)."""
from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from .base import (Optimizer, OptionSpec, nonneg, one_of, pos_int, positive, unit_open,
                   as_finite_worst)
from .recommend import best_mean, gp_mean_evaluated

_RULES = ("auto", "current-state", "argmin-observed", "best-mean", "gp-mean-evaluated")


class SimulatedAnnealing(Optimizer):
    """Simulated Annealing with the crystallisation heuristic, under ask/tell.

    Follows the pseudo code of thesis fig. 22 with the conditions of 6.8.1.1:

    * line 7, the crystallisation step: one parameter ``k`` is perturbed by
      ``(1/c_k) * sum_{1..c_k} random(-1/2, 1/2) * dr_k`` (``dr_k`` = ``delta_r`` times the box
      width, i.e. ``delta_r`` in the unit cube); ``c_k`` is reset to 1 on every acceptance
      (positive feedback) and incremented on every rejection (negative feedback), so repeated
      rejections refine the search along ``k``;
    * lines 9-15, Metropolis acceptance without Boltzmann constant (6.8.1.1): accept if
      ``dE < 0``, else accept with probability ``exp(-dE / T)`` (so ``dE = 0`` is always accepted);
    * line 4, ``T <- T * alpha`` at the start of every temperature (the first level runs at
      ``T0 * alpha``);
    * local condition (6.8.1.1): a temperature ends after ``max_accepted`` acceptances or
      ``max_iter`` iterations;
    * global condition (6.8.1.1): go on while the last temperature accepted at least one solution;
      otherwise the system is frozen and :attr:`done` becomes true;
    * termination fix (end of 6.8.1.1.1): also stop after ``max_equal`` consecutive proposals
      whose value equals the current one (``|dE| <= equal_tol``), the plateaus that made the
      thesis's run never end;
    * dead zone (6.8.2.1, option ``dead_zone`` = delta > 0): when ``|dE| < delta`` the decision is
      postponed, the current point and the proposal are asked again (one pair per round, at most
      ``max_repeats`` rounds), and ``dE`` is recomputed from the means of all their evaluations.

    Interpretations (the thesis leaves these open): ``k`` is drawn uniformly (``select="random"``)
    or cycled (``"cyclic"``); a proposal is clipped into the box; ``T0="auto"`` evaluates
    ``n_init`` random points, starts from the best one and sets ``T0`` to the standard deviation of
    their values (an uphill move of one spread is accepted with probability 1/e at the start); with
    a numeric ``T0`` and ``n_init=1`` the start is one random point, as in fig. 22.

    SA is sequential: ``ask(n > 1)`` returns ``n`` independent proposals from the *current* state;
    their results are processed one by one, in tell order, against the state as it is then.
    While a dead-zone decision is pending, asks return the repeat points and proposals told
    meanwhile wait in a backlog.  After :attr:`done` the annealing goes on at the last temperature.

    Recommendation: ``auto`` = ``argmin-observed`` (best seen) for deterministic objectives and
    ``gp-mean-evaluated`` under noise; ``current-state`` is the annealed state ``x``.
    """

    name = "sa"
    sequential = True
    OPTIONS = {
        "T0": OptionSpec("auto", lambda v: v == "auto" or positive(v), "'auto' or a number > 0",
                         "initial temperature (objective units)"),
        "alpha": OptionSpec(0.9, unit_open, "a number in (0, 1)", "cooling factor"),
        "max_iter": OptionSpec(None, lambda v: v is None or pos_int(v), "None or an integer >= 1",
                               "iterations per temperature (default 10 d)"),
        "max_accepted": OptionSpec(None, lambda v: v is None or pos_int(v),
                                   "None or an integer >= 1",
                                   "acceptances per temperature (default 5 d)"),
        "max_equal": OptionSpec(50, pos_int, "an integer >= 1",
                                "stop after this many consecutive equal solutions"),
        "equal_tol": OptionSpec(0.0, nonneg, "a number >= 0", "|dE| counted as 'equal'"),
        "delta_r": OptionSpec(1.0, lambda v: positive(v) and v <= 2, "a number in (0, 2]",
                              "perturbation range, fraction of the box width"),
        "select": OptionSpec("random", one_of("random", "cyclic"), "'random' | 'cyclic'",
                             "how the parameter k is chosen"),
        "n_init": OptionSpec(None, lambda v: v is None or pos_int(v), "None or an integer >= 1",
                             "initial random points (default 1 with numeric T0, else max(5, 2d))"),
        "dead_zone": OptionSpec(0.0, nonneg, "a number >= 0", "dead zone delta (0 = off)"),
        "max_repeats": OptionSpec(5, pos_int, "an integer >= 1",
                                  "dead-zone re-evaluation rounds"),
        "recommend": OptionSpec("auto", one_of(*_RULES), " | ".join(_RULES), "recommendation rule"),
    }

    def _setup(self) -> None:
        o = self.options
        d = self.dim
        self.max_iter = o["max_iter"] or 10 * d
        self.max_accepted = o["max_accepted"] or 5 * d
        n_init = o["n_init"] or (1 if o["T0"] != "auto" else max(5, 2 * d))
        self.c = np.ones(d, dtype=int)
        self.T = None if o["T0"] == "auto" else float(o["T0"])
        self.x: np.ndarray | None = None
        self.Fsum = 0.0
        self.Fn = 0
        self.temperature_level = 0
        self.iters = 0
        self.accepted = 0
        self.equal_count = 0
        self.frozen = False
        self.stopped_equal = False
        self.n_accept_total = 0
        self.n_decisions = 0
        self._k_cursor = 0
        self._init_pts = list(self.rng.random((n_init, d)))
        self._init_y: list[float | None] = [None] * n_init
        self._init_cursor = 0
        self._decision: dict[str, Any] | None = None
        self._decision_id = 0
        self._repeat_q: deque = deque()
        self._backlog: deque = deque()
        rule = o["recommend"]
        if rule == "auto":
            rule = "gp-mean-evaluated" if self.noisy else "argmin-observed"
        self.recommendation_rule = rule

    # -- state -------------------------------------------------------------------------------
    @property
    def Fx(self) -> float:
        """Current estimate of the objective at the current state (mean of its evaluations)."""
        return self.Fsum / self.Fn if self.Fn else np.inf

    def _start_temperature(self) -> None:
        self.T *= float(self.options["alpha"])  # fig. 22 line 4
        self.temperature_level += 1
        self.iters = 0
        self.accepted = 0

    # -- ask ---------------------------------------------------------------------------------
    def _propose(self) -> tuple[np.ndarray, Any]:
        d = self.dim
        if self.options["select"] == "cyclic":
            k = self._k_cursor % d
            self._k_cursor += 1
        else:
            k = int(self.rng.integers(d))
        ck = int(self.c[k])
        step = self.rng.uniform(-0.5, 0.5, size=ck).sum() / ck * float(self.options["delta_r"])
        u = self.x.copy()
        u[k] = np.clip(u[k] + step, 0.0, 1.0)
        return u, ("p", k)

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        pts, tags = [], []
        for _ in range(n):
            if self.x is None:  # initialisation phase
                if self._init_cursor >= len(self._init_pts):  # extra init points
                    self._init_pts.append(self.rng.random(self.dim))
                    self._init_y.append(None)
                i = self._init_cursor
                self._init_cursor += 1
                pts.append(self._init_pts[i])
                tags.append(("i", i))
            elif self._decision is not None:
                if not self._repeat_q:
                    self._queue_repeat_pair()
                pts.append(self._repeat_q[0][0])
                tags.append(self._repeat_q.popleft()[1])
            else:
                u, t = self._propose()
                pts.append(u)
                tags.append(t)
        return np.array(pts), tags

    def _queue_repeat_pair(self) -> None:
        D = self._decision
        self._repeat_q.append((D["u"].copy(), ("r", "star", D["id"])))
        self._repeat_q.append((self.x.copy(), ("r", "x", D["id"])))

    # -- tell --------------------------------------------------------------------------------
    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        for u, v, t in zip(U, y, tags):
            if t is None:
                continue
            if t[0] == "i":
                if self.x is None and t[1] < len(self._init_y):
                    self._init_y[t[1]] = float(v)
                    self._maybe_finish_init()
            elif t[0] == "p":
                if self._decision is not None:
                    self._backlog.append((u, float(v), t))
                else:
                    self._process_proposal(u, float(v), t[1])
            elif t[0] == "r" and self._decision is not None and t[2] == self._decision["id"]:
                self._process_repeat(float(v), t[1])
        while self._decision is None and self._backlog:
            u, v, t = self._backlog.popleft()
            self._process_proposal(u, v, t[1])

    def _maybe_finish_init(self) -> None:
        if any(v is None for v in self._init_y[: self._init_cursor]) or self._init_cursor == 0:
            return
        ys = np.array(self._init_y[: self._init_cursor], dtype=float)
        fin = ys[np.isfinite(ys)]
        i = int(np.argmin(as_finite_worst(ys)))
        self.x = np.array(self._init_pts[i], dtype=float)
        self.Fsum, self.Fn = float(ys[i]), 1
        if self.T is None:
            s = float(np.std(fin)) if fin.size > 1 else 0.0
            self.T = s if s > 0 else 1.0
        self.T0 = self.T
        self._start_temperature()

    def _process_proposal(self, u: np.ndarray, v: float, k: int) -> None:
        dE = v - self.Fx if np.isfinite(v) else np.inf
        if not np.isfinite(self.Fx) and np.isfinite(v):
            dE = -np.inf
        delta = float(self.options["dead_zone"])
        if delta > 0 and np.isfinite(dE) and abs(dE) < delta:
            self._decision_id += 1
            self._decision = {"u": u.copy(), "k": k, "sum": v, "n": 1, "round": 0,
                              "got": set(), "id": self._decision_id}
            self._repeat_q.clear()
            self._queue_repeat_pair()
            return
        self._decide(u, k, dE, v, 1)

    def _process_repeat(self, v: float, which: str) -> None:
        D = self._decision
        v = v if np.isfinite(v) else (max(self.Fx, D["sum"] / D["n"]) + 1e6)
        if which == "star":
            D["sum"] += v
            D["n"] += 1
        else:
            self.Fsum += v
            self.Fn += 1
        D["got"].add(which)
        if D["got"] == {"star", "x"}:
            D["round"] += 1
            D["got"] = set()
            dE = D["sum"] / D["n"] - self.Fx
            if abs(dE) < float(self.options["dead_zone"]) and D["round"] < self.options["max_repeats"]:
                if not self._repeat_q:
                    self._queue_repeat_pair()
                return
            self._decision = None
            self._repeat_q.clear()
            self._decide(D["u"], D["k"], dE, D["sum"], D["n"])

    def _decide(self, u: np.ndarray, k: int, dE: float, ysum: float, yn: int) -> None:
        """Metropolis decision (fig. 22 lines 9-19) and the local/global conditions."""
        self.n_decisions += 1
        if np.isfinite(dE) and abs(dE) <= float(self.options["equal_tol"]):
            self.equal_count += 1
        else:
            self.equal_count = 0
        if dE < 0:
            accept = True
        else:
            r = self.rng.random()
            accept = bool(np.isfinite(dE)) and r < np.exp(-dE / self.T)
        if accept:
            self.x = np.array(u, dtype=float)
            self.Fsum, self.Fn = ysum, yn
            self.c[k] = 1
            self.accepted += 1
            self.n_accept_total += 1
        else:
            self.c[k] += 1
        self.iters += 1
        if self.equal_count >= self.options["max_equal"]:
            self.stopped_equal = True
        if self.accepted >= self.max_accepted or self.iters >= self.max_iter:
            if self.accepted == 0:
                self.frozen = True
            if not self.frozen:
                self._start_temperature()
            else:
                self.iters = 0

    def _done(self) -> bool:
        return self.frozen or self.stopped_equal

    def _recommend_unit(self) -> np.ndarray:
        rule = self.recommendation_rule
        U, y = self.archive
        if rule == "current-state" and self.x is not None:
            return self.x.copy()
        if rule == "best-mean":
            return best_mean(U, y)
        if rule == "gp-mean-evaluated":
            return gp_mean_evaluated(U, y)
        return U[int(np.argmin(y))]
