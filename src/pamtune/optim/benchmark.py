"""The noisy benchmark of thesis 7.4 (Tables 4-5), scored both the thesis's way and honestly.

Problems (thesis eq. 7.8 and 7.9)::

    J1(a, b)       = a^2 + b^2 + 4 sin a + 10 sin b                        + N(0, 5^2)
    J2(a, b, c, d) = a^2 + b^2 + c^2 + d^2 + 4 (sin a + sin c) + 10 (sin b + sin d) + 2 N(0, 5^2)

The thesis gives no search box; pamtune uses [-5, 5] per coordinate.  For every algorithm, budget
and seed the run records

(a) the thesis's metric: the minimum *observed noisy* value (Tables 4-5 report its mean, sd and
    best over repetitions).  It mostly measures the noise: the minimum of n draws of a N(0, 5^2)
    noise sits about 5 * sqrt(2 ln n) below the mean, so it rewards sampling near good regions
    often, and it falls below the true minimum;
(b) the honest metric: the noise-free value at the optimiser's *recommended* point and its regret
    ``J(x_rec) - J*``, at several checkpoints (regret-versus-evaluations curves).

Seeds are paired: seed ``s`` gives every algorithm the same optimiser seed and the same noise
stream (the k-th evaluation of any algorithm gets the k-th draw of ``default_rng([s, problem])``).
The ask/tell overhead per evaluation (excluding the objective) and the time of ``recommend()`` are
measured separately.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..errors import ConfigError

__all__ = ["Problem", "PROBLEMS", "j1", "j2", "true_minimum", "run_one", "run_benchmark", "load_journal",
           "summarise", "markdown_table", "plot_regret", "SLOW_ALGORITHMS", "checkpoints_for", "RunClock", "plan_runs",
           "format_duration"]

#: Algorithms whose cost per evaluation is a tenth of a second or more (Bayesian optimisation, SMAC's
#: random forest: 22 CPU-s for 100 evaluations): fewer seeds, run last, and left out of the default
#: (quick) protocol of ``pamtune benchmark noisy``. A new optimiser of that class belongs here.
SLOW_ALGORITHMS = ("skopt", "optuna-gp", "botorch", "smac")
#: Prior run time per evaluation [s] for the ETA before an algorithm's first run finished (measured
#: on the 2-core development machine at load ~6; the ETA then uses the observed times). Fast
#: algorithms cost about linearly in the budget, Bayesian optimisation about quadratically.
PRIOR_S_PER_EVAL = {"fast": 3e-3, "slow": 3.0}
#: Budget at which the slow prior holds (its cost scales as (budget / this)^2 per evaluation).
_SLOW_PRIOR_BUDGET = 100
#: Thesis values of the true minima (checked against our dense optimisation in the tests).
THESIS_MINIMA = {"J1": -10.3141, "J2": -20.6282}


def j1(X: np.ndarray) -> np.ndarray:
    """Noise-free J1 of thesis eq. 7.8, vectorised over rows of ``X`` (n, 2)."""
    X = np.atleast_2d(X)
    a, b = X[:, 0], X[:, 1]
    return a ** 2 + b ** 2 + 4 * np.sin(a) + 10 * np.sin(b)


def j2(X: np.ndarray) -> np.ndarray:
    """Noise-free J2 of thesis eq. 7.9, vectorised over rows of ``X`` (n, 4)."""
    X = np.atleast_2d(X)
    a, b, c, d = X[:, 0], X[:, 1], X[:, 2], X[:, 3]
    return (a ** 2 + b ** 2 + c ** 2 + d ** 2 + 4 * (np.sin(a) + np.sin(c))
            + 10 * (np.sin(b) + np.sin(d)))


@dataclass(frozen=True)
class Problem:
    """A noisy benchmark problem.

    Attributes
    ----------
    name : str
    dim : int
    f : callable
        Noise-free objective, rows -> values.
    noise_sd : float
        Standard deviation of the additive Gaussian noise (J1: 5; J2: 2 * 5 = 10).
    lo, hi : float
        Box per coordinate (the thesis gives none: [-5, 5]).
    index : int
        Used to seed the noise stream.
    """

    name: str
    dim: int
    f: Callable[[np.ndarray], np.ndarray]
    noise_sd: float
    lo: float = -5.0
    hi: float = 5.0
    index: int = 0

    @property
    def bounds(self) -> list[tuple[float, float]]:
        return [(self.lo, self.hi)] * self.dim


PROBLEMS: dict[str, Problem] = {
    "J1": Problem("J1", 2, j1, 5.0, index=1),
    "J2": Problem("J2", 4, j2, 10.0, index=2),
}


@lru_cache(maxsize=None)
def true_minimum(name: str) -> tuple[tuple[float, ...], float]:
    """Global minimum of the noise-free problem in its box, by dense optimisation.

    A dense grid (2001 points per coordinate for J1; for J2 a 41^4 grid) gives start points; the 20
    best are polished with L-BFGS-B inside the box; the best polished point is returned.

    Returns
    -------
    (x_star, f_star)
    """
    from scipy.optimize import minimize

    p = PROBLEMS[name]
    k = 2001 if p.dim == 2 else 41
    g = np.linspace(p.lo, p.hi, k)
    mesh = np.stack(np.meshgrid(*([g] * p.dim), indexing="ij"), axis=-1).reshape(-1, p.dim)
    v = p.f(mesh)
    starts = mesh[np.argsort(v)[:20]]
    best_x, best_f = None, np.inf
    for s in starts:
        r = minimize(lambda x: float(p.f(x[None, :])[0]), s, method="L-BFGS-B",
                     bounds=p.bounds, options={"ftol": 1e-15, "gtol": 1e-12})
        if r.fun < best_f:
            best_x, best_f = r.x, float(r.fun)
    return tuple(float(t) for t in best_x), best_f


def checkpoints_for(budget: int) -> list[int]:
    """Evaluation counts at which the recommendation is scored."""
    cps = [c for c in (10, 20, 30, 50, 100, 200, 300, 500, 1000, 2000) if c < budget]
    return cps + [budget]


def drive(opt: Any, noisy: Any, budget: int, checkpoints: Sequence[int], batch: int = 1) -> dict[str, Any]:
    """The timed ask/tell loop of one benchmark run.

    ``noisy(X)`` gives the noisy values of the points ``X``; the optimiser is asked ``batch`` points
    at a time (never past the next checkpoint) and recommends at every checkpoint.

    Returns
    -------
    dict
        ``recommended`` (the point at each checkpoint), ``t_opt`` (ask + tell seconds), ``t_rec``
        (recommend seconds in all), ``min_observed`` (thesis metric) and ``done_at`` (evaluations
        when ``opt.done`` first became true before the budget, or None).
    """
    n, ci, t_opt, t_rec = 0, 0, 0.0, 0.0
    min_obs, done_at, recs = np.inf, None, []
    while n < budget:
        m = min(batch, budget - n, checkpoints[ci] - n)
        t0 = time.perf_counter()
        X = opt.ask(m)
        t1 = time.perf_counter()
        y = noisy(X)
        t2 = time.perf_counter()
        opt.tell(X, y)
        t_opt += (t1 - t0) + (time.perf_counter() - t2)
        n += m
        min_obs = min(min_obs, float(np.min(y)))
        if done_at is None and opt.done and n < budget:
            done_at = n
        if n == checkpoints[ci]:
            t4 = time.perf_counter()
            recs.append(opt.recommend())
            t_rec += time.perf_counter() - t4
            ci += 1
    return {"recommended": recs, "t_opt": t_opt, "t_rec": t_rec, "min_observed": min_obs, "done_at": done_at}


def run_one(algorithm: str, problem: str, budget: int, seed: int, batch: int = 1,
            options: dict[str, Any] | None = None) -> dict[str, Any]:
    """One optimisation run on a noisy problem.

    Parameters
    ----------
    algorithm : str
        Registered name.
    problem : str
        ``"J1"`` or ``"J2"``.
    budget : int
        Number of noisy evaluations.
    seed : int
        Optimiser seed and noise-stream seed (paired across algorithms).
    batch : int
        Points per ask.
    options : dict, optional
        Algorithm options.

    Returns
    -------
    dict
        ``min_observed`` (thesis metric), ``checkpoints``, ``regret`` and ``value`` at each
        checkpoint (noise-free, at the recommended point), ``x_rec``, ``overhead_ms_per_eval``
        (ask + tell), ``recommend_ms`` (mean per call), ``rule``, ``done_at`` (evaluations when
        ``done`` first became true, or None).
    """
    from . import make

    p = PROBLEMS[problem]
    _, fstar = true_minimum(problem)
    opt = make(algorithm, bounds=p.bounds, seed=seed, noisy=True, budget=budget, **(options or {}))
    noise = np.random.default_rng([seed, p.index])
    cps = checkpoints_for(budget)
    r = drive(opt, lambda X: p.f(X) + p.noise_sd * noise.standard_normal(len(X)), budget, cps, batch)
    values = [float(p.f(xr[None, :])[0]) for xr in r["recommended"]]
    return {"algorithm": algorithm, "problem": problem, "budget": budget, "seed": seed,
            "min_observed": r["min_observed"], "checkpoints": cps, "regret": [v - fstar for v in values],
            "value": values, "batch": batch, "x_rec": r["recommended"][-1].tolist(),
            "overhead_ms_per_eval": 1e3 * r["t_opt"] / budget,
            "recommend_ms": 1e3 * r["t_rec"] / max(len(r["recommended"]), 1), "rule": opt.recommendation_rule,
            "done_at": r["done_at"]}


def _run_task(task: tuple) -> dict[str, Any]:
    t0 = time.perf_counter()
    r = run_one(*task)
    r["wall_s"] = time.perf_counter() - t0
    return r


def format_duration(seconds: float) -> str:
    """``75`` -> ``"1 min 15 s"``; ``5400`` -> ``"1 h 30 min"``; ``9`` -> ``"9 s"``."""
    if not math.isfinite(seconds):
        return "?"
    s = int(round(max(0.0, seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


class RunClock:
    """Estimated time left of a list of benchmark runs, learning from the runs that finished.

    A run's estimate is the mean observed time of the same (algorithm, budget); else of the same
    algorithm at another budget, scaled by the budget ratio (squared for Bayesian optimisation);
    else :data:`PRIOR_S_PER_EVAL` times the budget, corrected by how fast this machine ran the
    runs seen so far compared with the priors.

    Parameters
    ----------
    tasks : sequence of tuples
        ``(algorithm, problem, budget, seed, ...)`` still to run.
    workers : int
        Processes running them (the time left is divided by it).
    """

    def __init__(self, tasks: Sequence[tuple], workers: int = 1) -> None:
        self.left = {self._key(t): 0 for t in tasks}
        for t in tasks:
            self.left[self._key(t)] += 1
        self.workers = max(1, int(workers))
        self.seen: dict[tuple[str, int], list[float]] = {}
        self.speed = 1.0          # observed / prior, over the runs seen so far

    @staticmethod
    def _key(t: Sequence[Any]) -> tuple[str, int]:
        return (str(t[0]), int(t[2]))

    @staticmethod
    def prior(algorithm: str, budget: int) -> float:
        """Prior seconds of one run."""
        if algorithm in SLOW_ALGORITHMS:
            return PRIOR_S_PER_EVAL["slow"] * budget * max(1.0, budget / _SLOW_PRIOR_BUDGET)
        return PRIOR_S_PER_EVAL["fast"] * budget

    def estimate(self, algorithm: str, budget: int) -> float:
        """Estimated seconds of one run of ``algorithm`` at ``budget`` evaluations."""
        obs = self.seen.get((algorithm, budget))
        if obs:
            return float(np.mean(obs))
        other = [(b, float(np.mean(v))) for (a, b), v in self.seen.items() if a == algorithm and v]
        if other:
            b, v = min(other, key=lambda bv: abs(bv[0] - budget))
            return v * (budget / b) ** (2 if algorithm in SLOW_ALGORITHMS else 1)
        return self.prior(algorithm, budget) * self.speed

    def done(self, algorithm: str, budget: int, seconds: float) -> None:
        """Record a finished run."""
        k = (algorithm, int(budget))
        self.seen.setdefault(k, []).append(float(seconds))
        if self.left.get(k, 0) > 0:
            self.left[k] -= 1
        ratios = [np.mean(v) / self.prior(a, b) for (a, b), v in self.seen.items()]
        self.speed = float(np.exp(np.mean(np.log(np.maximum(ratios, 1e-9)))))

    def seconds_left(self) -> float:
        """Estimated wall seconds until every run is done."""
        return sum(n * self.estimate(a, b) for (a, b), n in self.left.items()) / self.workers


def plan_runs(algorithms: Sequence[str], budgets: Sequence[int], seeds: int,
              problems: Sequence[str] = ("J1", "J2"), slow_seeds: int = 3, batch: int = 1,
              options: dict[str, dict[str, Any]] | None = None, seed_start: int = 0) -> list[tuple]:
    """The runs of a benchmark, ``(algorithm, problem, budget, seed, batch, options)``, in the
    order :func:`run_benchmark` runs them: fast algorithms before :data:`SLOW_ALGORITHMS` (Bayesian
    optimisation), small budgets before large ones, then seed by seed (a partial run holds every
    algorithm on the same first seeds)."""
    options = options or {}
    tasks = []
    for pr in problems:
        for b in budgets:
            for a in algorithms:
                ns = min(seeds, slow_seeds) if a in SLOW_ALGORITHMS else seeds
                for s in range(seed_start, seed_start + ns):
                    tasks.append((a, pr, int(b), s, batch, options.get(a)))
    tasks.sort(key=lambda t: (t[0] in SLOW_ALGORITHMS, t[2], t[3], t[1], t[0]))
    return tasks


def run_benchmark(algorithms: Sequence[str], budgets: Sequence[int], seeds: int,
                  problems: Sequence[str] = ("J1", "J2"), slow_seeds: int = 3,
                  workers: int = 1, progress: bool | str = False, batch: int = 1,
                  options: dict[str, dict[str, Any]] | None = None,
                  seed_start: int = 0, journal: str | None = None, log_every_s: float = 15.0,
                  log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run every (problem, budget, algorithm, seed) combination.

    Parameters
    ----------
    algorithms, budgets, problems : sequences
        What to run.
    seeds : int
        Seeds ``seed_start .. seed_start + seeds - 1`` per combination.
    slow_seeds : int
        Seeds for :data:`SLOW_ALGORITHMS` (Bayesian optimisation costs seconds per step).
    workers : int
        Processes (1 = in this process).
    progress : bool or {"bar", "log"}
        ``"bar"`` (or True): a tqdm bar on stderr with the estimated time left (:class:`RunClock`);
        ``"log"``: a line on stderr at the start (runs, estimated duration), every
        ``log_every_s`` seconds (runs done, elapsed, time left, what runs now) and at the end,
        for logs and pipes without a TTY; False: nothing.
    log_every_s : float
        Interval of the ``"log"`` lines [s].
    log : callable, optional
        Where ``"log"`` lines go (default: stderr).
    batch : int
        Points per ask.
    options : dict, optional
        Per-algorithm options.
    seed_start : int
        First seed.  Develop on one seed range and report on another (the reported table in
        docs/optimizers.md uses ``seed_start=1000``; development runs used ``seed_start=0``).
    journal : str, optional
        A JSON-lines file: every finished run is appended as it completes, and runs already in
        the file are not run again (a killed benchmark resumes where it stopped).

    Returns
    -------
    dict
        ``runs`` (list of :func:`run_one` results), ``true_minima``, ``config``.
    """
    from . import available

    for a in algorithms:
        if a not in available():
            raise ConfigError("--algorithms", a, "comma-separated names from " + ", ".join(available()))
    for pr in problems:
        if pr not in PROBLEMS:
            raise ConfigError("--problems", pr, "J1, J2")
    for b in budgets:
        if not isinstance(b, (int, np.integer)) or b < 1:
            raise ConfigError("--budgets", b, "comma-separated integers >= 1")
    if seeds < 1:
        raise ConfigError("--seeds", seeds, "an integer >= 1")
    if isinstance(seed_start, bool) or not isinstance(seed_start, (int, np.integer)) or seed_start < 0:
        raise ConfigError("--seed-start", seed_start, "an integer >= 0")
    tasks = plan_runs(algorithms, budgets, seeds, problems, slow_seeds, batch, options, seed_start)
    for pr in problems:
        true_minimum(pr)
    runs: list[dict[str, Any]] = []
    jf = None
    n_have = 0
    if journal is not None:
        import json
        import os

        if os.path.exists(journal):
            with open(journal) as fh:
                for line in fh:
                    try:
                        runs.append(json.loads(line))
                    except ValueError:  # a line cut by a kill
                        pass
        key = lambda t: (t[0], t[1], int(t[2]), int(t[3]), int(t[4]))
        have = {(r["algorithm"], r["problem"], r["budget"], r["seed"], r.get("batch", 1)) for r in runs}
        wanted = {key(t) for t in tasks}
        runs = [r for r in runs if (r["algorithm"], r["problem"], r["budget"], r["seed"],
                                    r.get("batch", 1)) in wanted]
        tasks = [t for t in tasks if key(t) not in have]
        jf = open(journal, "a")
    n_have = len(runs)
    import sys

    bar = None
    mode = "bar" if progress is True else (progress or None)
    if mode not in (None, "bar", "log"):
        raise ConfigError("progress", progress, "True/'bar', 'log' or False")
    say = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    if tasks and workers <= 1:   # import every optimiser's library now, so that run times (and the ETA) are clean
        from . import make
        if mode == "log":
            say(f"benchmark noisy: loading {len({t[0] for t in tasks})} optimisers")
        for a in dict.fromkeys(t[0] for t in tasks):
            make(a, bounds=PROBLEMS["J1"].bounds, seed=0, noisy=True, budget=10).ask(1)
    clock = RunClock(tasks, workers)
    t_start = time.perf_counter()
    last_log = [t_start]
    n_total = len(tasks)
    if mode == "bar" and n_total:
        from tqdm import tqdm
        bar = tqdm(total=n_total, desc="benchmark noisy", unit="run", file=sys.stderr,
                   bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} runs [{elapsed}, {postfix}]")
        bar.set_postfix_str(f"about {format_duration(clock.seconds_left())} left")
    elif mode == "log":
        slow = sum(t[0] in SLOW_ALGORITHMS for t in tasks)
        say(f"benchmark noisy: {n_total} runs to do ({len(runs)} already in the journal), estimated "
            f"{format_duration(clock.seconds_left())}; fast runs first" + (f", {slow} Bayesian-optimisation runs "
                                                                        "last" if slow else ""))

    def _done(r: dict[str, Any]) -> None:
        runs.append(r)
        clock.done(r["algorithm"], r["budget"], r.get("wall_s", 0.0))
        if jf is not None:
            import json

            jf.write(json.dumps(r, default=float) + "\n")
            jf.flush()
        if bar:
            bar.set_postfix_str(f"about {format_duration(clock.seconds_left())} left", refresh=False)
            bar.update(1)
        elif mode == "log":
            now = time.perf_counter()
            k = len(runs) - n_have
            if now - last_log[0] >= log_every_s or k == n_total:
                last_log[0] = now
                say(f"benchmark noisy: {k}/{n_total} runs ({100 * k / max(n_total, 1):.0f} %), "
                    f"{format_duration(now - t_start)} elapsed, about {format_duration(clock.seconds_left())} "
                    f"left; last: {r['algorithm']} {r['problem']} budget {r['budget']} seed {r['seed']}")

    try:
        if workers <= 1:
            for t in tasks:
                _done(_run_task(t))
        else:
            from concurrent.futures import ProcessPoolExecutor, as_completed
            with ProcessPoolExecutor(workers) as ex:
                futs = [ex.submit(_run_task, t) for t in tasks]
                for f in as_completed(futs):
                    _done(f.result())
    finally:
        if jf is not None:
            jf.close()
    if bar:
        bar.close()
    runs.sort(key=lambda r: (r["problem"], r["budget"], r["algorithm"], r["seed"]))
    return {"runs": runs,
            "true_minima": {pr: {"x": true_minimum(pr)[0], "f": true_minimum(pr)[1],
                                 "thesis_f": THESIS_MINIMA[pr]} for pr in problems},
            "config": {"algorithms": list(algorithms), "budgets": list(budgets), "seeds": seeds,
                       "slow_seeds": slow_seeds, "seed_start": seed_start, "problems": list(problems), "batch": batch,
                       "box": [-5.0, 5.0]}}


def load_journal(path: str, algorithms: Sequence[str], budgets: Sequence[int],
                 problems: Sequence[str], seeds: Iterable[int]) -> dict[str, Any]:
    """The result dict of :func:`run_benchmark` from a journal, without running anything.

    Keeps the runs of the given algorithms, budgets, problems and seeds (each algorithm may have
    a different number of seeds: the summary reports it per row).
    """
    import json

    seeds = set(int(s) for s in seeds)
    runs = []
    try:
        with open(path) as fh:
            for line in fh:
                try:
                    r = json.loads(line)
                except ValueError:
                    continue
                if (r["algorithm"] in algorithms and r["budget"] in budgets and r["problem"] in problems
                        and r["seed"] in seeds):
                    runs.append(r)
    except OSError as exc:
        raise ConfigError("--out", path, f"a directory with runs.jsonl ({exc.strerror})") from None
    uniq = {(r["algorithm"], r["problem"], r["budget"], r["seed"]): r for r in runs}
    runs = sorted(uniq.values(), key=lambda r: (r["problem"], r["budget"], r["algorithm"], r["seed"]))
    return {"runs": runs,
            "true_minima": {pr: {"x": true_minimum(pr)[0], "f": true_minimum(pr)[1],
                                 "thesis_f": THESIS_MINIMA[pr]} for pr in problems},
            "config": {"algorithms": list(algorithms), "budgets": list(budgets),
                       "seeds": sorted(seeds), "problems": list(problems), "journal": path,
                       "box": [-5.0, 5.0]}}


def _t_ci(x: np.ndarray) -> tuple[float, float, float]:
    from scipy import stats

    x = np.asarray(x, dtype=float)
    m = float(x.mean())
    if x.size < 2:
        return m, math.nan, math.nan
    h = float(stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return m, m - h, m + h


def summarise(result: dict[str, Any], reference: str = "swoa") -> list[dict[str, Any]]:
    """Aggregate runs per (problem, budget, algorithm).

    Each row has the thesis metric (``min_obs_mean``, ``min_obs_sd``, ``min_obs_best``), the final
    regret (``regret_mean`` with a 95 % t confidence interval, ``regret_median``), the paired
    difference of regret to ``reference`` over the common seeds (``delta_vs_ref`` and its CI;
    negative = better than the reference), mean regret at each checkpoint, overheads and the rule.
    """
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in result["runs"]:
        groups.setdefault((r["problem"], r["budget"], r["algorithm"]), []).append(r)
    rows = []
    for (pr, b, a), rs in sorted(groups.items()):
        reg = np.array([r["regret"][-1] for r in rs])
        mo = np.array([r["min_observed"] for r in rs])
        m, lo, hi = _t_ci(reg)
        row = {"problem": pr, "budget": b, "algorithm": a, "seeds": len(rs),
               "min_obs_mean": float(mo.mean()), "min_obs_sd": float(mo.std(ddof=1)) if mo.size > 1 else math.nan,
               "min_obs_best": float(mo.min()), "regret_mean": m, "regret_ci": [lo, hi],
               "regret_median": float(np.median(reg)),
               "overhead_ms_per_eval": float(np.mean([r["overhead_ms_per_eval"] for r in rs])),
               "recommend_ms": float(np.mean([r["recommend_ms"] for r in rs])),
               "rule": rs[0]["rule"], "checkpoints": rs[0]["checkpoints"],
               "regret_curve": np.mean([r["regret"] for r in rs], axis=0).tolist(),
               "regret_curve_ci": [list(_t_ci(np.array([r["regret"][i] for r in rs]))[1:])
                                   for i in range(len(rs[0]["regret"]))]}
        ref = {r["seed"]: r["regret"][-1] for r in groups.get((pr, b, reference), [])}
        common = [r for r in rs if r["seed"] in ref]
        if a != reference and common:
            dm, dlo, dhi = _t_ci(np.array([r["regret"][-1] - ref[r["seed"]] for r in common]))
            row["delta_vs_ref"], row["delta_ci"] = dm, [dlo, dhi]
        rows.append(row)
    return rows


def _fmt(v: float, nd: int = 2) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{nd}f}"


def markdown_table(rows: Iterable[dict[str, Any]], reference: str = "swoa") -> str:
    """Markdown table of :func:`summarise` rows."""
    head = ("| problem | evals | algorithm | seeds | min observed J (thesis metric) mean ± sd | best "
            f"| regret at recommendation, mean [95 % CI] | median | Δ regret vs {reference} [95 % CI] "
            "| overhead ms/eval | recommend ms | rule |")
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        d = (f"{_fmt(r['delta_vs_ref'])} [{_fmt(r['delta_ci'][0])}, {_fmt(r['delta_ci'][1])}]"
             if "delta_vs_ref" in r else "—")
        lines.append(
            f"| {r['problem']} | {r['budget']} | {r['algorithm']} | {r['seeds']} | "
            f"{_fmt(r['min_obs_mean'])} ± {_fmt(r['min_obs_sd'])} | {_fmt(r['min_obs_best'])} | "
            f"{_fmt(r['regret_mean'], 3)} [{_fmt(r['regret_ci'][0], 3)}, {_fmt(r['regret_ci'][1], 3)}] | "
            f"{_fmt(r['regret_median'], 3)} | {d} | {_fmt(r['overhead_ms_per_eval'], 3)} | "
            f"{_fmt(r['recommend_ms'], 1)} | {r['rule']} |")
    return "\n".join(lines)


def plot_regret(rows: Sequence[dict[str, Any]], out_dir: str) -> list[str]:
    """One PNG per (problem, budget): mean regret at the recommendation against evaluations,
    with the 95 % CI band, log scale.  Returns the file paths."""
    import os

    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    paths = []
    keys = sorted({(r["problem"], r["budget"]) for r in rows})
    for pr, b in keys:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for r in rows:
            if (r["problem"], r["budget"]) != (pr, b):
                continue
            x = r["checkpoints"]
            y = np.maximum(np.asarray(r["regret_curve"]), 1e-6)
            line, = ax.plot(x, y, marker="o", ms=3, label=f"{r['algorithm']} (n={r['seeds']})")
            ci = np.asarray(r["regret_curve_ci"], dtype=float)
            if np.all(np.isfinite(ci)):
                ax.fill_between(x, np.maximum(ci[:, 0], 1e-6), np.maximum(ci[:, 1], 1e-6),
                                color=line.get_color(), alpha=0.12)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("evaluations")
        ax.set_ylabel("regret J(x_rec) − J*  (noise-free)")
        ax.set_title(f"{pr}, budget {b}: regret of the recommended point (mean, 95 % CI)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        path = os.path.join(out_dir, f"regret_{pr}_{b}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
