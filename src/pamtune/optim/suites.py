"""General noisy benchmark suites scored at each algorithm's own recommendation (issue 14).

The first suite is COCO's noisy BBOB testbed, functions f101-f130, taken from pycma's
``cma.bbobbenchmarks`` (installed with ``cma``).  Each function object returns the noisy value
and the noise-free value together (``_evalfull``); the noise is drawn from NumPy's *global*
random state, so this module swaps a run's own ``RandomState`` in around every evaluation: seed
``s`` gives every algorithm the same noise stream (paired seeds), and nothing else's global state
is touched.

Protocol (the conventions of COCO, Nevergrad's and Ax's benchmarks):

* search box ``[-5, 5]^d`` (COCO's region of interest; the functions' penalty outside it is 0);
* every algorithm runs with ``noisy=True`` and a ``budget`` given as a multiple of ``d``;
* the score is the **noise-free** regret ``f(x_rec) - f_opt`` at the algorithm's *own*
  recommendation ``x_rec = opt.recommend()`` -- never the minimum observed value;
* regrets are summarised as ``log10(max(regret, floor))`` with ``floor = 1e-8`` (COCO's final
  target), by the median and the mean over all (problem, seed) runs with 95 % bootstrap CIs; the
  bootstrap resamples (problem, seed) units, the same units for every algorithm, so paired
  differences get CIs too;
* a *problem* is (function, instance, dimension, budget); it is won by the algorithm(s) with
  the lowest median log10 regret over its seeds (ties share the win);
* compute: ``ask`` + ``tell`` time per evaluation and the mean time of one ``recommend()``.

Usage (see ``benchmarks/bench_bbob_noisy.py`` and ``pamtune benchmark noisy --suite bbob-noisy``)::

    from pamtune.optim import suites
    r = suites.run_bbob_noisy(["swoa", "cma"], functions=[101, 102], instances=[1],
                              dims=[2], budget_multipliers=[20, 100], seeds=[0, 1])
    rows = suites.summarise_bbob(r)
"""
from __future__ import annotations

import json
import math
import os
from typing import Any, Iterable, Sequence

import numpy as np

from ..errors import ConfigError

__all__ = ["BBOB_NOISY_IDS", "BBOBNoisy", "log10_regret", "bootstrap_ci", "run_one_bbob",
           "run_bbob_noisy", "summarise_bbob", "win_counts", "paired_deltas", "markdown_bbob",
           "plot_ecdf", "run_from_args", "parse_int_list", "REGRET_FLOOR", "NOT_INSTALLED_HINT", "check_algorithms"]

#: COCO's noisy functions.
BBOB_NOISY_IDS = tuple(range(101, 131))
#: log10 regret is taken of max(regret, REGRET_FLOOR) (COCO's final target precision).
REGRET_FLOOR = 1e-8
#: Shown for an algorithm whose peer library is missing.
NOT_INSTALLED_HINT = "not installed"


class BBOBNoisy:
    """One bbob-noisy function instance with a private, seeded noise stream.

    Parameters
    ----------
    fid : int
        Function number, 101..130.
    instance : int
        COCO instance number (>= 1): shifts the optimum and ``f_opt``.
    dim : int
        Dimension (>= 2).
    noise_seed : int or sequence of int, optional
        Seed of the noise stream (``numpy.random.RandomState``); ``None``: seed 0.

    Attributes
    ----------
    fopt : float
        The optimal (noise-free) value.
    xopt : ndarray or None
        The optimum, where the function exposes it.
    lo, hi : float
        The box per coordinate, -5 and 5.
    """

    lo = -5.0
    hi = 5.0

    def __init__(self, fid: int, instance: int, dim: int,
                 noise_seed: int | Sequence[int] | None = None) -> None:
        try:
            import cma.bbobbenchmarks as bb
        except ImportError:  # pragma: no cover - cma is a core dependency
            raise ConfigError("suite", "bbob-noisy", "pycma installed (package 'cma')") from None
        if fid not in BBOB_NOISY_IDS:
            raise ConfigError("function", fid, "an integer 101..130 (COCO bbob-noisy)")
        if isinstance(instance, bool) or not isinstance(instance, (int, np.integer)) or instance < 1:
            raise ConfigError("instance", instance, "an integer >= 1")
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 2:
            raise ConfigError("dim", dim, "an integer >= 2")
        self.fid, self.instance, self.dim = int(fid), int(instance), int(dim)
        saved = np.random.get_state()
        try:
            self._f = bb.dictbbob[self.fid](self.instance)
            self._f._evalfull(np.zeros((1, self.dim)))  # fixes the dimension-dependent state
        finally:
            np.random.set_state(saved)
        self.fopt = float(self._f.fopt)
        xo = getattr(self._f, "xopt", None)
        self.xopt = None if xo is None else np.asarray(xo, dtype=float).reshape(-1)[: self.dim]
        seed = 0 if noise_seed is None else noise_seed
        self._rs = np.random.RandomState(np.asarray(seed, dtype=np.uint32) if not np.isscalar(seed)
                                         else int(seed) % (2 ** 32))

    @property
    def name(self) -> str:
        """``f<fid>-i<instance>-d<dim>``."""
        return f"f{self.fid}-i{self.instance}-d{self.dim}"

    @property
    def bounds(self) -> list[tuple[float, float]]:
        """``[(-5, 5)] * dim``."""
        return [(self.lo, self.hi)] * self.dim

    def _full(self, X: np.ndarray, rs: np.random.RandomState) -> tuple[np.ndarray, np.ndarray]:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[1] != self.dim:
            raise ConfigError("X", X.shape, f"rows of length {self.dim}")
        saved = np.random.get_state()
        np.random.set_state(rs.get_state())
        try:
            fval, ftrue = self._f._evalfull(X)
            rs.set_state(np.random.get_state())
        finally:
            np.random.set_state(saved)
        return (np.asarray(fval, dtype=float).reshape(-1), np.asarray(ftrue, dtype=float).reshape(-1))

    def noisy(self, X: np.ndarray) -> np.ndarray:
        """Noisy values at the rows of ``X`` (draws from this problem's noise stream)."""
        return self._full(X, self._rs)[0]

    def true(self, X: np.ndarray) -> np.ndarray:
        """Noise-free values at the rows of ``X`` (does not advance the noise stream)."""
        return self._full(X, np.random.RandomState(0))[1]

    def regret(self, X: np.ndarray) -> np.ndarray:
        """Noise-free regret ``f(x) - f_opt`` (>= 0 up to rounding)."""
        return self.true(X) - self.fopt


def log10_regret(regret: float | np.ndarray, floor: float = REGRET_FLOOR) -> np.ndarray:
    """``log10(max(regret, floor))`` (negative regrets from rounding count as the floor)."""
    return np.log10(np.maximum(np.asarray(regret, dtype=float), floor))


def bootstrap_ci(samples: np.ndarray, stat: str = "median", n_boot: int = 2000,
                 seed: int = 0, level: float = 0.95) -> tuple[float, float, float]:
    """Statistic of ``samples`` with a percentile-bootstrap confidence interval.

    Parameters
    ----------
    samples : ndarray, shape (n,) or (n, k)
        One row per unit; with ``k`` columns (algorithms on the same units) the same resampled
        units are used for every column.
    stat : {"median", "mean"}
    n_boot : int
        Bootstrap replicates.
    seed : int
        Seed of the resampling (fixed: reproducible tables).
    level : float
        Confidence level.

    Returns
    -------
    (value, lo, hi)
        Arrays of shape (k,) for 2-D input, floats for 1-D input; ``lo``/``hi`` are nan for
        fewer than 2 units.
    """
    x = np.asarray(samples, dtype=float)
    one = x.ndim == 1
    if one:
        x = x[:, None]
    fn = np.median if stat == "median" else np.mean
    if stat not in ("median", "mean"):
        raise ConfigError("stat", stat, "median | mean")
    v = fn(x, axis=0)
    n = x.shape[0]
    if n < 2:
        lo = hi = np.full(x.shape[1], np.nan)
    else:
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, n, size=(n_boot, n))
        reps = fn(x[idx], axis=1)  # (n_boot, k)
        a = (1 - level) / 2
        lo, hi = np.quantile(reps, a, axis=0), np.quantile(reps, 1 - a, axis=0)
    if one:
        return float(v[0]), float(lo[0]), float(hi[0])
    return v, lo, hi


def split_variant(label: str) -> tuple[str, dict[str, Any]]:
    """``"ncma:recommend=model/popsize_factor=3"`` -> ``("ncma", {"recommend": "model",
    "popsize_factor": 3})``: a registered name with options, for development variants.  Values
    are read as int, float, True/False/None, else kept as strings."""
    if ":" not in label:
        return label, {}
    name, rest = label.split(":", 1)
    opts: dict[str, Any] = {}
    for part in rest.split("/"):
        if not part.strip():
            continue
        if "=" not in part:
            raise ConfigError("--algorithms", label, "NAME or NAME:opt=value/opt=value")
        k, v = (t.strip() for t in part.split("=", 1))
        val: Any = v
        for conv in (int, float):
            try:
                val = conv(v)
                break
            except ValueError:
                pass
        if v in ("True", "False", "None"):
            val = {"True": True, "False": False, "None": None}[v]
        opts[k] = val
    return name, opts


def check_algorithms(algorithms: Sequence[str]) -> tuple[list[str], dict[str, str]]:
    """Split ``algorithms`` into runnable ones and those whose peer is not installed.

    Returns
    -------
    (runnable, missing)
        ``missing`` maps a name to the reason (the ConfigError's allowed text).

    Raises
    ------
    ConfigError
        For a name that is not registered at all.
    """
    from . import available, make

    ok, missing = [], {}
    for a in algorithms:
        name, opts = split_variant(a)
        if name not in available():
            raise ConfigError("--algorithms", a, "comma-separated names from " + ", ".join(available()))
        try:
            make(name, bounds=[(0.0, 1.0), (0.0, 1.0)], seed=0, noisy=True, budget=10, **opts)
        except ConfigError as exc:
            if exc.field == "name":
                missing[a] = f"{NOT_INSTALLED_HINT}: {exc.allowed}"
                continue
            raise
        ok.append(a)
    return ok, missing


def run_one_bbob(algorithm: str, fid: int, instance: int, dim: int, budget_mult: int, seed: int,
                 batch: int = 1, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """One run of ``algorithm`` on a bbob-noisy problem.

    Parameters
    ----------
    algorithm : str
        Registered name.
    fid, instance, dim : int
        The problem.
    budget_mult : int
        Budget = ``budget_mult * dim`` noisy evaluations.
    seed : int
        Optimiser seed; the noise stream is seeded with ``(seed, fid, instance, dim)``, so every
        algorithm sees the same noise stream for the same seed.
    batch : int
        Points per ask.
    options : dict, optional
        Algorithm options.

    Returns
    -------
    dict
        ``regret`` and ``log10_regret`` (noise-free, at the recommendation) at every checkpoint,
        ``x_rec``, ``overhead_ms_per_eval`` (ask + tell), ``recommend_ms`` (mean per call),
        ``rule``, ``fopt``.
    """
    from . import make
    from .benchmark import drive

    name, opts = split_variant(algorithm)
    opts.update(options or {})
    budget = int(budget_mult) * int(dim)
    prob = BBOBNoisy(fid, instance, dim, noise_seed=[seed, fid, instance, dim])
    opt = make(name, bounds=prob.bounds, seed=seed, noisy=True, budget=budget, **opts)
    cps = [budget]  # one run per budget: budget-aware algorithms plan for the budget they get
    xr = opt.recommend()
    r = drive(opt, prob.noisy, budget, cps, batch)
    regrets = [float(prob.regret(x[None, :])[0]) for x in r["recommended"]]
    xr = r["recommended"][-1] if r["recommended"] else xr
    t_opt, t_rec = r["t_opt"], r["t_rec"]
    return {"algorithm": algorithm, "fid": int(fid), "instance": int(instance), "dim": int(dim),
            "budget_mult": int(budget_mult), "budget": budget, "seed": int(seed), "batch": int(batch),
            "checkpoints": cps, "regret": regrets,
            "log10_regret": log10_regret(regrets).tolist(), "fopt": prob.fopt,
            "x_rec": np.asarray(xr, dtype=float).tolist(),
            "overhead_ms_per_eval": 1e3 * t_opt / budget, "recommend_ms": 1e3 * t_rec / len(cps),
            "rule": opt.recommendation_rule}


def _run_task(task: tuple) -> dict[str, Any]:
    return run_one_bbob(*task)


def _key(r: dict[str, Any]) -> tuple:
    return (r["algorithm"], r["fid"], r["instance"], r["dim"], r["budget_mult"], r["seed"],
            r.get("batch", 1))


def run_bbob_noisy(algorithms: Sequence[str], functions: Sequence[int] = BBOB_NOISY_IDS,
                   instances: Sequence[int] = (1,), dims: Sequence[int] = (2,),
                   budget_multipliers: Sequence[int] = (20, 100), seeds: Sequence[int] = (0,),
                   batch: int = 1, workers: int = 1, journal: str | None = None,
                   progress: bool = False, options: dict[str, dict[str, Any]] | None = None,
                   slow: dict[str, Sequence[int]] | None = None) -> dict[str, Any]:
    """Run every (algorithm, function, instance, dim, budget, seed) combination.

    Parameters
    ----------
    algorithms : sequence of str
        Registered names; those whose peer library is missing are not run and are listed in
        the result's ``not_installed``.
    functions, instances, dims, budget_multipliers, seeds : sequences of int
        The grid.  Develop on some instances/dimensions/seeds, report on others.
    batch : int
        Points per ask.
    workers : int
        Processes (1 = in this process).
    journal : str, optional
        JSON-lines file; finished runs are appended and not run again (resumable).
    progress : bool
        A tqdm bar on stderr.
    options : dict, optional
        Per-algorithm options.
    slow : dict, optional
        ``{algorithm: functions}``: run an expensive algorithm on these functions only (its
        rows then report fewer problems; comparisons use the common units).

    Returns
    -------
    dict
        ``runs``, ``config``, ``not_installed`` (name -> reason).
    """
    for name, vals, lo in (("--functions", functions, 101), ("--instances", instances, 1),
                           ("--dims", dims, 2), ("--budgets", budget_multipliers, 1),
                           ("--seeds", seeds, 0)):
        vals = list(vals)
        if not vals or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo
                           for v in vals):
            raise ConfigError(name, vals, f"a non-empty list of integers >= {lo}")
    bad = [f for f in functions if f not in BBOB_NOISY_IDS]
    if bad:
        raise ConfigError("--functions", bad[0], "integers 101..130")
    runnable, missing = check_algorithms(algorithms)
    options = options or {}
    slow = slow or {}
    tasks = []
    for s in seeds:
        for d in dims:
            for bm in budget_multipliers:
                for f in functions:
                    for i in instances:
                        for a in runnable:
                            if a in slow and f not in slow[a]:
                                continue
                            tasks.append((a, int(f), int(i), int(d), int(bm), int(s), int(batch),
                                          options.get(a)))
    runs: list[dict[str, Any]] = []
    jf = None
    if journal is not None:
        if os.path.exists(journal):
            with open(journal) as fh:
                for line in fh:
                    try:
                        runs.append(json.loads(line))
                    except ValueError:  # a line cut by a kill
                        pass
        wanted = {t[:7] for t in tasks}
        runs = list({_key(r): r for r in runs if _key(r) in wanted}.values())
        have = {_key(r) for r in runs}
        tasks = [t for t in tasks if t[:7] not in have]
        jf = open(journal, "a")
    bar = None
    if progress:
        import sys

        from tqdm import tqdm
        bar = tqdm(total=len(tasks), desc="bbob-noisy", unit="run", file=sys.stderr)

    def _done(r: dict[str, Any]) -> None:
        runs.append(r)
        if jf is not None:
            jf.write(json.dumps(r, default=float) + "\n")
            jf.flush()
        if bar:
            bar.update(1)

    try:
        if workers <= 1:
            for t in tasks:
                _done(_run_task(t))
        else:
            from concurrent.futures import ProcessPoolExecutor, as_completed
            with ProcessPoolExecutor(workers) as ex:
                for fut in as_completed([ex.submit(_run_task, t) for t in tasks]):
                    _done(fut.result())
    finally:
        if jf is not None:
            jf.close()
        if bar:
            bar.close()
    runs.sort(key=_key)
    return {"runs": runs, "not_installed": missing,
            "config": {"suite": "bbob-noisy", "algorithms": list(algorithms),
                       "functions": list(map(int, functions)), "instances": list(map(int, instances)),
                       "dims": list(map(int, dims)), "budget_multipliers": list(map(int, budget_multipliers)),
                       "seeds": list(map(int, seeds)), "batch": int(batch), "box": [-5.0, 5.0],
                       "regret_floor": REGRET_FLOOR,
                       "slow": {k: list(map(int, v)) for k, v in slow.items()}}}


def _units(runs: Iterable[dict[str, Any]]) -> dict[str, dict[tuple, float]]:
    """algorithm -> {(fid, instance, dim, seed): final log10 regret} for one budget group."""
    out: dict[str, dict[tuple, float]] = {}
    for r in runs:
        out.setdefault(r["algorithm"], {})[(r["fid"], r["instance"], r["dim"], r["seed"])] = \
            float(r["log10_regret"][-1])
    return out


def summarise_bbob(result: dict[str, Any], reference: str | None = None,
                   n_boot: int = 2000) -> list[dict[str, Any]]:
    """Rows per (budget multiple, algorithm) over every function, instance, dimension and seed.

    Each row: ``units`` (runs), ``median``/``mean`` log10 regret with 95 % bootstrap CIs
    (``median_ci``, ``mean_ci``), ``wins`` (problems won, see :func:`win_counts`; computed over
    the problems every algorithm of the group ran), ``problems``, per-dimension medians,
    ``overhead_ms_per_eval``, ``recommend_ms`` (means), ``rule``; with ``reference``, the paired
    difference of median and mean log10 regret to it on the common units (``d_median`` and CI;
    negative = lower regret than the reference).
    """
    groups: dict[int, list[dict[str, Any]]] = {}
    for r in result["runs"]:
        groups.setdefault(r["budget_mult"], []).append(r)
    rows = []
    for bm, rs in sorted(groups.items()):
        units = _units(rs)
        wins, nprob = win_counts(rs)
        for a in sorted(units):
            u = units[a]
            v = np.array(list(u.values()))
            med, mlo, mhi = bootstrap_ci(v, "median", n_boot)
            mean, alo, ahi = bootstrap_ci(v, "mean", n_boot)
            ra = [r for r in rs if r["algorithm"] == a]
            per_dim = {}
            for d in sorted({k[2] for k in u}):
                per_dim[str(d)] = float(np.median([x for k, x in u.items() if k[2] == d]))
            row = {"budget_mult": bm, "algorithm": a, "units": int(v.size),
                   "median": med, "median_ci": [mlo, mhi], "mean": mean, "mean_ci": [alo, ahi],
                   "wins": int(wins.get(a, 0)), "problems": int(nprob), "median_by_dim": per_dim,
                   "overhead_ms_per_eval": float(np.mean([r["overhead_ms_per_eval"] for r in ra])),
                   "recommend_ms": float(np.mean([r["recommend_ms"] for r in ra])),
                   "rule": ra[0]["rule"]}
            if reference is not None and a != reference and reference in units:
                dd = paired_deltas(units[a], units[reference], n_boot)
                if dd is not None:
                    row.update(dd)
            rows.append(row)
    return rows


def paired_deltas(a: dict[tuple, float], ref: dict[tuple, float],
                  n_boot: int = 2000) -> dict[str, Any] | None:
    """Paired differences ``a - ref`` of median and mean log10 regret on the common units.

    Returns ``d_median``, ``d_median_ci``, ``d_mean``, ``d_mean_ci``, ``common``; None when no
    unit is common.  The median difference is the difference of the two medians on each
    bootstrap resample of the common units (not the median of the differences).
    """
    keys = sorted(set(a) & set(ref))
    if not keys:
        return None
    M = np.array([[a[k], ref[k]] for k in keys])
    out: dict[str, Any] = {"common": len(keys)}
    rng = np.random.default_rng(0)
    n = len(keys)
    idx = rng.integers(0, n, size=(n_boot, n)) if n >= 2 else None
    for stat, fn in (("median", np.median), ("mean", np.mean)):
        d = float(fn(M[:, 0]) - fn(M[:, 1]))
        if idx is None:
            lo = hi = math.nan
        else:
            reps = fn(M[idx, 0], axis=1) - fn(M[idx, 1], axis=1)
            lo, hi = float(np.quantile(reps, 0.025)), float(np.quantile(reps, 0.975))
        out[f"d_{stat}"], out[f"d_{stat}_ci"] = d, [lo, hi]
    return out


def win_counts(runs: Sequence[dict[str, Any]], tol: float = 1e-9) -> tuple[dict[str, int], int]:
    """Problems won per algorithm.

    A problem is (function, instance, dimension, budget multiple); its score per algorithm is the
    median final log10 regret over the seeds that every competing algorithm ran on it; the
    lowest score wins, ties within ``tol`` share the win.  Only problems run by every algorithm
    present in ``runs`` count.

    Returns
    -------
    (wins, n_problems)
    """
    algs = sorted({r["algorithm"] for r in runs})
    per: dict[tuple, dict[str, dict[int, float]]] = {}
    for r in runs:
        p = (r["fid"], r["instance"], r["dim"], r["budget_mult"])
        per.setdefault(p, {}).setdefault(r["algorithm"], {})[r["seed"]] = float(r["log10_regret"][-1])
    wins = {a: 0 for a in algs}
    n = 0
    for p, by in per.items():
        if set(by) != set(algs):
            continue
        seeds = set.intersection(*(set(v) for v in by.values()))
        if not seeds:
            continue
        n += 1
        sc = {a: float(np.median([by[a][s] for s in seeds])) for a in algs}
        best = min(sc.values())
        for a, v in sc.items():
            if v <= best + tol:
                wins[a] += 1
    return wins, n


def _f(v: Any, nd: int = 2) -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{nd}f}"


def markdown_bbob(rows: Sequence[dict[str, Any]], not_installed: dict[str, str] | None = None,
                  reference: str | None = None) -> str:
    """Markdown table of :func:`summarise_bbob` rows (plus one line per missing peer)."""
    head = ("| budget | algorithm | runs | median log10 regret [95 % CI] | mean log10 regret [95 % CI] "
            f"| Δ median vs {reference or '—'} [95 % CI] | wins / problems | median by d "
            "| ask+tell ms/eval | recommend ms | rule |")
    lines = [head, "|" + "---|" * 11]
    for r in sorted(rows, key=lambda r: (r["budget_mult"], r["median"])):
        d = (f"{_f(r['d_median'])} [{_f(r['d_median_ci'][0])}, {_f(r['d_median_ci'][1])}]"
             if "d_median" in r else "—")
        bd = ", ".join(f"{k}: {v:.2f}" for k, v in r["median_by_dim"].items())
        lines.append(
            f"| {r['budget_mult']}·d | {r['algorithm']} | {r['units']} | "
            f"{_f(r['median'])} [{_f(r['median_ci'][0])}, {_f(r['median_ci'][1])}] | "
            f"{_f(r['mean'])} [{_f(r['mean_ci'][0])}, {_f(r['mean_ci'][1])}] | {d} | "
            f"{r['wins']} / {r['problems']} | {bd} | {_f(r['overhead_ms_per_eval'], 3)} | "
            f"{_f(r['recommend_ms'], 1)} | {r['rule']} |")
    for a, why in sorted((not_installed or {}).items()):
        lines.append(f"| all | {a} | 0 | {why} | | | | | | | |")
    return "\n".join(lines)


def plot_ecdf(result: dict[str, Any], out_dir: str) -> list[str]:
    """ECDF-style plots, one PNG per budget multiple: for each algorithm the fraction of
    (problem, seed) runs whose final log10 regret is <= t, against t (higher and further left is
    better; COCO's runtime ECDFs read the same way across targets).  Returns the file paths."""
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    paths = []
    groups: dict[int, list[dict[str, Any]]] = {}
    for r in result["runs"]:
        groups.setdefault(r["budget_mult"], []).append(r)
    for bm, rs in sorted(groups.items()):
        units = _units(rs)
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for a in sorted(units, key=lambda a: np.median(list(units[a].values()))):
            v = np.sort(np.array(list(units[a].values())))
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post",
                    label=f"{a} (median {np.median(v):.2f}, n={v.size})")
        ax.set_xlabel("log10 noise-free regret at the recommendation (floor 1e-8)")
        ax.set_ylabel("fraction of (problem, seed) runs")
        ax.set_title(f"bbob-noisy f101-f130, budget {bm}·d: ECDF of final regret")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
        fig.tight_layout()
        path = os.path.join(out_dir, f"ecdf_bbob_noisy_{bm}d.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def parse_int_list(text: str | Sequence[int], field: str, lo: int = 0) -> list[int]:
    """``"1-3,5"`` -> ``[1, 2, 3, 5]``; raises ConfigError(field, text, allowed) on bad input."""
    if not isinstance(text, str):
        vals = list(text)
    else:
        vals = []
        try:
            for part in text.split(","):
                part = part.strip()
                if not part:
                    continue
                if "-" in part[1:]:
                    a, b = part.split("-", 1)
                    vals.extend(range(int(a), int(b) + 1))
                else:
                    vals.append(int(part))
        except ValueError:
            vals = []
    if not vals or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo for v in vals):
        raise ConfigError(field, text, f"comma-separated integers >= {lo} or ranges A-B (e.g. 1-3,5)")
    return [int(v) for v in vals]


def write_outputs(result: dict[str, Any], rows: Sequence[dict[str, Any]], table: str,
                  out_dir: str) -> list[str]:
    """Write ``results.json`` (summary + config, runs in ``runs.jsonl`` when journaled),
    ``table.md`` and the ECDF PNGs into ``out_dir``; returns the plot paths."""
    os.makedirs(out_dir, exist_ok=True)
    from ..io import write_json

    write_json({"config": result["config"], "not_installed": result.get("not_installed", {}),
                "summary": list(rows)}, os.path.join(out_dir, "results.json"), indent=1)
    with open(os.path.join(out_dir, "table.md"), "w") as fh:
        fh.write(table + "\n")
    return plot_ecdf(result, out_dir)


def load_bbob_journal(path: str, algorithms: Sequence[str], functions: Sequence[int],
                      instances: Sequence[int], dims: Sequence[int],
                      budget_multipliers: Sequence[int], seeds: Sequence[int]) -> dict[str, Any]:
    """The result of :func:`run_bbob_noisy` rebuilt from its journal (runs nothing)."""
    sel = (set(algorithms), set(functions), set(instances), set(dims), set(budget_multipliers), set(seeds))
    runs: dict[tuple, dict[str, Any]] = {}
    try:
        with open(path) as fh:
            for line in fh:
                try:
                    r = json.loads(line)
                except ValueError:
                    continue
                vals = (r["algorithm"], r["fid"], r["instance"], r["dim"], r["budget_mult"], r["seed"])
                if all(v in s for v, s in zip(vals, sel)):
                    runs[_key(r)] = r
    except OSError as exc:
        raise ConfigError("--out", path, f"a directory with runs.jsonl ({exc.strerror})") from None
    return {"runs": sorted(runs.values(), key=_key), "not_installed": {},
            "config": {"suite": "bbob-noisy", "algorithms": list(algorithms), "functions": list(functions),
                       "instances": list(instances), "dims": list(dims),
                       "budget_multipliers": list(budget_multipliers), "seeds": list(seeds),
                       "journal": path, "box": [-5.0, 5.0], "regret_floor": REGRET_FLOOR}}


def run_from_args(args: Any) -> int:
    """Run (or summarise) the benchmark described by ``args`` (the options of
    ``benchmarks/bench_bbob_noisy.py``: algorithms, functions, instances, dims, budgets, seeds as
    strings; workers, reference, slow, out, summarise_only, json); prints the table, returns 0."""
    import sys

    algs = [a.strip() for a in args.algorithms.split(",") if a.strip()]
    fns = parse_int_list(args.functions, "--functions", 101)
    inst = parse_int_list(args.instances, "--instances", 1)
    dims = parse_int_list(args.dims, "--dims", 2)
    bms = parse_int_list(args.budgets, "--budgets", 1)
    seeds = parse_int_list(args.seeds, "--seeds", 0)
    if args.workers < 1:
        raise ConfigError("--workers", args.workers, "an integer >= 1")
    slow = {}
    for s in args.slow:
        if "=" not in s:
            raise ConfigError("--slow", s, "ALG=FUNCS, e.g. optuna-gp=101,110,119")
        a, f = s.split("=", 1)
        slow[a.strip()] = parse_int_list(f, "--slow", 101)
    journal = os.path.join(args.out, "runs.jsonl") if args.out else None
    if args.out:
        os.makedirs(args.out, exist_ok=True)
    if args.summarise_only:
        if not journal:
            raise ConfigError("--summarise-only", True, "together with --out DIR holding runs.jsonl")
        _, missing = check_algorithms(algs)
        res = load_bbob_journal(journal, algs, fns, inst, dims, bms, seeds)
        res["not_installed"] = missing
    else:
        res = run_bbob_noisy(algs, fns, inst, dims, bms, seeds, workers=args.workers,
                                    journal=journal, slow=slow,
                                    progress=sys.stderr.isatty() and not args.json)
    rows = summarise_bbob(res, reference=args.reference)
    table = markdown_bbob(rows, res.get("not_installed"), args.reference)
    plots = write_outputs(res, rows, table, args.out) if args.out else []
    if args.json:
        from ..io import dumps_json

        print(dumps_json({"config": res["config"], "not_installed": res["not_installed"],
                          "summary": rows, "plots": plots}, indent=1))
    else:
        print(table)
        if plots:
            print(f"wrote {args.out}/results.json, table.md, runs.jsonl and {len(plots)} plot(s)")
    return 0
