"""Gain-scheduling tables: tune PID gains for steps between operating points across the muscle's
range, contraction and extension (thesis 6.8.1.2), and compare the schedule against the best
single set of gains.

Which steps: by default **every ordered pair** ``(a -> b), a != b`` of the operating points
(``pairs="all"``: n (n - 1) steps). The gains that suit a step depend on both its ends (the valve
flow, the muscle's force per pressure and the spring load all change along the range) and on its
size, and online the set-point can jump between any two operating points; a table of adjacent
steps only (``pairs="adjacent"``: 2 (n - 1) steps, both directions) is cheaper but has to
extrapolate every larger step. The lookup (:class:`pamtune.control.schedule.ScheduledGains`) uses
the start, the target and the direction.

How: one ask/tell optimiser of :mod:`pamtune.optim` per step, plus one for the single gain set
tuned on all steps jointly (mean objective over the steps). All optimisers run in lock-step: each
round every unfinished optimiser is asked for a batch of points and all of them are simulated in
**one** :func:`pamtune.simulate_batch` call, with per-instance ``initial_y = a``, ``setpoint = b``
and gains (the kernel runs 64-lane blocks, so one step's handful of points alone would waste most
of each block).
"""
from __future__ import annotations

import csv
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError
from ..io import write_json, write_toml
from ..params import ParameterSet

__all__ = ["step_pairs", "tune_schedule", "ScheduleResult", "evaluate_steps", "compare_schedule",
           "write_table", "write_report", "parse_bounds", "DEFAULT_BOUNDS"]

#: The thesis's SA exploration area (6.8.1.2): Kp 0-5000, Ki 0-4000, Kd 0-20.
DEFAULT_BOUNDS = ((0.0, 5000.0), (0.0, 4000.0), (0.0, 20.0))


def parse_bounds(text: str | Mapping[str, Any] | Sequence[Sequence[float]] | None) -> tuple[tuple[float, float], ...]:
    """``"kp=0:5000,ki=0:4000,kd=0:20"`` (or a mapping / three pairs) -> ((lo, hi), x3), kp, ki, kd order."""
    if text is None:
        return DEFAULT_BOUNDS
    if isinstance(text, str):
        d: dict[str, Any] = {}
        for item in (s.strip() for s in text.split(",") if s.strip()):
            if "=" not in item or ":" not in item:
                raise ConfigError("--bounds", item, "items name=lo:hi for kp, ki and kd, separated by commas")
            k, v = item.split("=", 1)
            d[k.strip()] = v.split(":")
        text = d
    if isinstance(text, Mapping):
        out = []
        extra = set(text) - {"kp", "ki", "kd"}
        if extra:
            raise ConfigError("--bounds", ",".join(sorted(extra)), "bounds for kp, ki and kd only")
        for i, k in enumerate(("kp", "ki", "kd")):
            v = text.get(k, DEFAULT_BOUNDS[i])
            try:
                lo, hi = (float(x) for x in v)
            except (TypeError, ValueError):
                raise ConfigError(f"--bounds {k}", v, "lo:hi, two numbers") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
                raise ConfigError(f"--bounds {k}", v, "finite 0 <= lo < hi")
            out.append((lo, hi))
        return tuple(out)
    b = np.asarray(text, float)
    if b.shape != (3, 2) or not np.all(np.isfinite(b)) or np.any(b[:, 0] >= b[:, 1]) or np.any(b < 0):
        raise ConfigError("bounds", text, "three (lo, hi) pairs for kp, ki, kd with 0 <= lo < hi")
    return tuple((float(a), float(c)) for a, c in b)


def step_pairs(points: Sequence[float], pairs: str = "all") -> list[tuple[float, float]]:
    """The steps of a table: every ordered pair (``"all"``) or adjacent pairs both ways (``"adjacent"``)."""
    pts = [float(p) for p in points]
    if len(pts) < 2:
        raise ConfigError("--setpoints", pts, "at least two operating points")
    if len(set(pts)) != len(pts):
        raise ConfigError("--setpoints", pts, "distinct operating points")
    pts = sorted(pts)
    if pairs == "all":
        return [(a, b) for a in pts for b in pts if a != b]
    if pairs == "adjacent":
        return [(a, b) for a, b in zip(pts[:-1], pts[1:])] + [(b, a) for a, b in zip(pts[:-1], pts[1:])]
    raise ConfigError("--pairs", pairs, "'all' (every ordered pair) or 'adjacent' (neighbours, both directions)")


def evaluate_steps(params: ParameterSet, steps: Sequence[tuple[float, float]], gains: np.ndarray, *,
                   objective: str = "iae", **kw: Any) -> np.ndarray:
    """Objective of each ``(step, gains)`` instance in one batch.

    Parameters
    ----------
    steps : sequence of (y_from, y_to)
        One step per instance.
    gains : array (n, 3)
        Gains per instance.
    """
    from ..sim import simulate_batch
    st = np.asarray(steps, float).reshape(-1, 2)
    G = np.asarray(gains, float).reshape(-1, 3)
    if st.shape[0] != G.shape[0]:
        raise ConfigError("gains", G.shape, f"one gain row per step ({st.shape[0]})")
    if st.shape[0] == 0:
        return np.empty(0)
    res = simulate_batch(params, objective=objective, kp=G[:, 0], ki=G[:, 1], kd=G[:, 2], setpoint=st[:, 1],
                         initial_y=st[:, 0], n=st.shape[0], **kw)
    return np.asarray(res.cost, float)


@dataclass
class ScheduleResult:
    """A tuned table and the jointly tuned single gain set."""

    steps: list[tuple[float, float]]
    gains: np.ndarray                     # (m, 3)
    costs: np.ndarray                     # (m,) objective of each row's gains on its step (re-evaluated)
    evaluations: np.ndarray               # (m,) objective evaluations per row
    single_gains: np.ndarray | None       # (3,)
    single_cost: float | None             # mean objective over the table's steps
    objective: str
    optimizer: str
    budget: int
    bounds: tuple[tuple[float, float], ...]
    pairs: str
    points: list[float]
    wall_s: float
    simulations: int
    meta: dict[str, Any] = field(default_factory=dict)

    def table(self, mode: str = "nearest"):
        """The :class:`pamtune.control.schedule.ScheduledGains` of this result."""
        from ..control.schedule import ScheduledGains
        st = np.asarray(self.steps, float)
        return ScheduledGains(st[:, 0], st[:, 1], self.gains, mode, {"objective": self.objective})


def tune_schedule(params: ParameterSet, points: Sequence[float], *, pairs: str = "all", optimizer: str = "swoa",
                  budget: int = 300, objective: str = "iae", bounds: Any = None, seed: int | None = 0,
                  batch: int = 10, joint: bool = True, noisy: bool = False, options: Mapping[str, Any] | None = None,
                  progress: bool = True, threads: int | None = None, backend: str | None = None) -> ScheduleResult:
    """Tune one gain set per step between operating points (and one for all steps jointly).

    Parameters
    ----------
    params : ParameterSet
        The system; outputs in its measurement units.
    points : sequence of float
        Operating points (outputs) across the range.
    pairs : {"all", "adjacent"}
        Which steps (see the module docstring).
    optimizer : str
        A name of :func:`pamtune.optim.available`.
    budget : int
        Objective evaluations per step (and for the joint gain set: each joint evaluation
        simulates every step).
    objective : str
        Objective name.
    bounds : str, mapping or pairs, optional
        Gain box (default :data:`DEFAULT_BOUNDS`, the thesis's SA area).
    seed : int, optional
        Seed of step k's optimiser is ``seed + k`` (the joint one's ``seed + m``).
    batch : int
        Points asked per optimiser per round (1 for sequential optimisers such as SA).
    joint : bool
        Also tune the single best gain set (mean objective over all steps).
    noisy : bool
        Passed to the optimisers (set it when the parameter set has sensor noise).
    options : mapping, optional
        Optimiser options.
    progress : bool
        tqdm bar on stderr (evaluations told).

    Returns
    -------
    ScheduleResult
    """
    from .. import optim
    from ..sim import simulate_batch
    b = parse_bounds(bounds)
    steps = step_pairs(points, pairs)
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 1:
        raise ConfigError("--budget", budget, "an integer >= 1")
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ConfigError("--batch", batch, "an integer >= 1")
    m = len(steps)
    s0 = 0 if seed is None else int(seed)
    opts = [optim.make(optimizer, bounds=b, seed=s0 + k, noisy=noisy, budget=int(budget), **dict(options or {}))
            for k in range(m + (1 if joint else 0))]
    told = np.zeros(len(opts), int)
    st = np.asarray(steps, float)
    from tqdm.auto import tqdm
    bar = tqdm(total=budget * len(opts), unit="eval", desc="schedule", disable=not progress, dynamic_ncols=True)
    t0 = time.perf_counter()
    n_sims = 0
    while True:
        active = [k for k, o in enumerate(opts) if not o.done and told[k] < budget]
        if not active:
            break
        asks: list[tuple[int, np.ndarray]] = []
        for k in active:
            nb = 1 if getattr(opts[k], "sequential", False) else min(batch, budget - told[k])
            asks.append((k, opts[k].ask(int(nb))))
        Gs, Ss, owners = [], [], []
        for k, X in asks:
            if joint and k == m:
                Gs.append(np.repeat(X, m, axis=0))
                Ss.append(np.tile(st, (X.shape[0], 1)))
            else:
                Gs.append(X)
                Ss.append(np.repeat(st[k][None, :], X.shape[0], axis=0))
            owners.append((k, X))
        G = np.concatenate(Gs)
        S = np.concatenate(Ss)
        res = simulate_batch(params, objective=objective, kp=G[:, 0], ki=G[:, 1], kd=G[:, 2], setpoint=S[:, 1],
                             initial_y=S[:, 0], n=G.shape[0], seed=s0 + n_sims, threads=threads, backend=backend)
        n_sims += G.shape[0]
        c = np.asarray(res.cost, float)
        pos = 0
        for k, X in owners:
            if joint and k == m:
                y = c[pos:pos + X.shape[0] * m].reshape(X.shape[0], m)
                with np.errstate(invalid="ignore"):
                    y = y.mean(axis=1)
                pos += X.shape[0] * m
            else:
                y = c[pos:pos + X.shape[0]]
                pos += X.shape[0]
            opts[k].tell(X, y)
            told[k] += X.shape[0]
            bar.update(X.shape[0])
    bar.close()
    rec = np.array([o.recommend() for o in opts])
    gains = rec[:m]
    # the recommended gains re-evaluated on their own step (and the joint ones on every step)
    final = evaluate_steps(params, steps, gains, objective=objective, threads=threads, backend=backend)
    single = rec[m] if joint else None
    single_cost = None
    if joint:
        sc = evaluate_steps(params, steps, np.repeat(single[None, :], m, axis=0), objective=objective,
                            threads=threads, backend=backend)
        single_cost = float(np.mean(sc))
    n_sims += m * (2 if joint else 1)
    return ScheduleResult(steps=steps, gains=gains, costs=final, evaluations=told[:m].copy(), single_gains=single,
                          single_cost=single_cost, objective=objective, optimizer=optimizer, budget=int(budget),
                          bounds=b, pairs=pairs, points=sorted(float(p) for p in points),
                          wall_s=time.perf_counter() - t0, simulations=n_sims,
                          meta={"config": params.name, "unit": params.measurement_unit, "seed": seed,
                                "batch": batch, "noisy": noisy,
                                "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None})


def write_table(result: ScheduleResult, out_dir: str | Path) -> dict[str, str]:
    """Write ``schedule.csv`` and ``schedule.toml`` (readable by ``ScheduledGains.from_table``)."""
    from ..control.schedule import direction
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    csv_p, toml_p = d / "schedule.csv", d / "schedule.toml"
    cols = ["y_from", "y_to", "direction", "kp", "ki", "kd", result.objective, "evaluations"]
    with csv_p.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for (a, b), g, c, n in zip(result.steps, result.gains, result.costs, result.evaluations):
            w.writerow([repr(a), repr(b), direction(a, b), repr(float(g[0])), repr(float(g[1])), repr(float(g[2])),
                        repr(float(c)), int(n)])
    meta: dict[str, Any] = {"objective": result.objective, "optimizer": result.optimizer, "budget": result.budget,
                            "pairs": result.pairs, "unit": result.meta.get("unit", ""),
                            "config": result.meta.get("config", ""), "points": [float(p) for p in result.points],
                            "bounds": [[float(lo), float(hi)] for lo, hi in result.bounds]}
    if result.single_gains is not None:
        meta["single_gains"] = [float(v) for v in result.single_gains]
        meta[f"single_mean_{result.objective}"] = float(result.single_cost)
    entries = [{"y_from": float(a), "y_to": float(b), "direction": direction(a, b), "kp": float(g[0]),
                "ki": float(g[1]), "kd": float(g[2]),
                result.objective: float(c) if math.isfinite(c) else math.inf,  # a failed pair: inf
                "evaluations": int(n)}
               for (a, b), g, c, n in zip(result.steps, result.gains, result.costs, result.evaluations)]
    write_toml({"meta": meta, "entry": entries}, toml_p, header="pamtune gain-scheduling table (pamtune schedule)")
    return {"csv": str(csv_p), "toml": str(toml_p)}


def compare_schedule(params: ParameterSet, result: ScheduleResult, eval_points: Sequence[float] | None = None, *,
                     threads: int | None = None, backend: str | None = None) -> dict[str, Any]:
    """Scheduled gains (nearest and interpolated) against the single best gain set.

    The evaluation steps are every ordered pair of ``eval_points`` (default: the table's points
    and the midpoints between neighbours, so that most steps are not in the table), all simulated
    in one batch, each scheduled step with its looked-up gains as per-instance ``kp/ki/kd``.

    Returns
    -------
    dict
        ``steps`` (k, 2), ``in_table`` (k,), ``cost`` {method: (k,)}, ``gains`` {method: (k, 3)},
        ``summary`` {method: {mean, median, max, wins_vs_single, ...}}.
    """
    pts = sorted(result.points)
    if eval_points is None:
        mids = [(a + b) / 2 for a, b in zip(pts[:-1], pts[1:])]
        eval_points = sorted(set(pts) | set(mids))
    steps = step_pairs(eval_points, "all")
    k = len(steps)
    st = np.asarray(steps, float)
    table_steps = {(round(a, 12), round(b, 12)) for a, b in result.steps}
    in_table = np.array([(round(a, 12), round(b, 12)) in table_steps for a, b in steps])
    methods: dict[str, np.ndarray] = {}
    for mode in ("nearest", "interpolate"):
        methods[f"scheduled-{mode}"] = result.table(mode).gains_many(st[:, 0], st[:, 1])
    if result.single_gains is not None:
        methods["single"] = np.repeat(np.asarray(result.single_gains, float)[None, :], k, axis=0)
    names = list(methods)
    G = np.concatenate([methods[n] for n in names])
    S = np.tile(st, (len(names), 1))
    c = evaluate_steps(params, [tuple(r) for r in S], G, objective=result.objective, threads=threads, backend=backend)
    cost = {n: c[i * k:(i + 1) * k] for i, n in enumerate(names)}
    summary: dict[str, Any] = {}
    for n in names:
        v = cost[n]
        s = {"mean": float(np.mean(v)), "median": float(np.median(v)), "max": float(np.max(v)),
             "mean_in_table": float(np.mean(v[in_table])) if in_table.any() else None,
             "mean_not_in_table": float(np.mean(v[~in_table])) if (~in_table).any() else None}
        if "single" in cost and n != "single":
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = v / cost["single"]
            s["wins_vs_single"] = int(np.sum(v < cost["single"]))
            s["median_ratio_vs_single"] = float(np.nanmedian(ratio))
            s["geo_mean_ratio_vs_single"] = float(np.exp(np.nanmean(np.log(ratio[np.isfinite(ratio) & (ratio > 0)]))))
        summary[n] = s
    return {"steps": st, "in_table": in_table, "cost": cost, "gains": methods, "summary": summary,
            "eval_points": list(eval_points), "n_steps": k}


def write_report(params: ParameterSet, result: ScheduleResult, comparison: Mapping[str, Any],
                 out_dir: str | Path) -> dict[str, str]:
    """Write ``report.md``, ``report.png`` and ``evaluation.csv`` for a schedule and its comparison."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    st = comparison["steps"]
    cost = comparison["cost"]
    names = list(cost)
    obj = result.objective
    unit = result.meta.get("unit", "")
    # evaluation.csv
    ev = d / "evaluation.csv"
    with ev.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["y_from", "y_to", "in_table"] + [f"{obj}_{n}" for n in names]
                   + [f"{g}_{n}" for n in names for g in ("kp", "ki", "kd")])
        for i in range(st.shape[0]):
            w.writerow([repr(float(st[i, 0])), repr(float(st[i, 1])), int(comparison["in_table"][i])]
                       + [repr(float(cost[n][i])) for n in names]
                       + [repr(float(comparison["gains"][n][i, j])) for n in names for j in range(3)])
    # figure
    pts = np.asarray(comparison["eval_points"], float)
    fig, axs = plt.subplots(1, 3 if "single" in cost else 1, figsize=(15, 4.6), squeeze=False, layout="constrained")
    if "single" in cost:
        for ax, n in zip(axs[0][:2], ("scheduled-nearest", "scheduled-interpolate")):
            M = np.full((pts.size, pts.size), np.nan)
            for (a, b), v, s in zip(st, cost[n], cost["single"]):
                i, j = int(np.argmin(np.abs(pts - a))), int(np.argmin(np.abs(pts - b)))
                M[j, i] = np.log2(v / s) if (v > 0 and s > 0 and np.isfinite(v) and np.isfinite(s)) else np.nan
            lim = float(np.nanmax(np.abs(M))) if np.isfinite(M).any() else 1.0
            im = ax.imshow(M, origin="lower", cmap="RdBu_r", norm=TwoSlopeNorm(0.0, -max(lim, 1e-3), max(lim, 1e-3)))
            ax.set_xticks(range(pts.size), [f"{p:g}" for p in pts], rotation=60, fontsize=7)
            ax.set_yticks(range(pts.size), [f"{p:g}" for p in pts], fontsize=7)
            for a, b in result.steps:
                i, j = int(np.argmin(np.abs(pts - a))), int(np.argmin(np.abs(pts - b)))
                ax.plot(i, j, "k.", ms=3)
            ax.set_xlabel(f"from [{unit}]")
            ax.set_ylabel(f"to [{unit}]")
            ax.set_title(f"log2({obj} {n} / {obj} single)\nblue: schedule better; dots: steps in the table", fontsize=9)
            fig.colorbar(im, ax=ax, shrink=0.85)
        ax = axs[0][2]
    else:
        ax = axs[0][0]
    order = np.argsort(cost[names[-1]])
    for n in names:
        ax.plot(np.arange(order.size), cost[n][order], ".-" if n != "single" else "k-", ms=4, lw=1, label=n)
    ax.set_yscale("log")
    ax.set_xlabel("evaluation step (sorted by the last method's cost)")
    ax.set_ylabel(obj)
    ax.set_title(f"{comparison['n_steps']} steps across the range", fontsize=9)
    ax.legend(fontsize=8)
    png = d / "report.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)
    # markdown
    sm = comparison["summary"]
    L = [f"# Gain schedule vs single gains ({params.name})", "",
         f"Objective **{obj}**, optimiser **{result.optimizer}**, budget {result.budget} evaluations per step, "
         f"steps: **{result.pairs}** pairs of the operating points {', '.join(f'{p:g}' for p in result.points)} {unit} "
         f"({len(result.steps)} table rows). Tuning took {result.wall_s:.1f} s ({result.simulations} simulations; "
         f"load average {result.meta.get('load_average')}).", ""]
    if result.single_gains is not None:
        g = result.single_gains
        L += [f"Single best gains (tuned on the mean {obj} over all table steps): kp = {g[0]:.4g}, ki = {g[1]:.4g}, "
              f"kd = {g[2]:.4g}; mean {obj} on the table steps {result.single_cost:.4g}.", ""]
    L += [f"Evaluated on {comparison['n_steps']} steps (every ordered pair of {len(comparison['eval_points'])} "
          f"points: the table's and the midpoints; {int(np.sum(~comparison['in_table']))} steps not in the table).", "",
          f"| method | mean {obj} | median | worst | mean (table steps) | mean (other steps) | wins vs single | "
          "geo-mean ratio vs single |", "|---|---|---|---|---|---|---|---|"]

    def f(v):
        return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))
    for n in names:
        s = sm[n]
        L.append(f"| {n} | {f(s['mean'])} | {f(s['median'])} | {f(s['max'])} | {f(s['mean_in_table'])} | "
                 f"{f(s['mean_not_in_table'])} | {f(s.get('wins_vs_single'))}"
                 f"{'/' + str(comparison['n_steps']) if 'wins_vs_single' in s else ''} | "
                 f"{f(s.get('geo_mean_ratio_vs_single'))} |")
    L += ["", "![report](report.png)", "", "## Table", "", f"| from | to | dir | kp | ki | kd | {obj} |",
          "|---|---|---|---|---|---|---|"]
    from ..control.schedule import direction
    for (a, b), g, c in zip(result.steps, result.gains, result.costs):
        L.append(f"| {a:g} | {b:g} | {direction(a, b)} | {g[0]:.4g} | {g[1]:.4g} | {g[2]:.4g} | {c:.4g} |")
    L += ["", "Files: schedule.csv, schedule.toml (load with `ScheduledGains.from_table`), evaluation.csv, report.png."]
    md = d / "report.md"
    md.write_text("\n".join(L) + "\n")
    write_json({"summary": sm, "single_gains": None if result.single_gains is None
                else [float(v) for v in result.single_gains]}, d / "summary.json")
    return {"report": str(md), "png": str(png), "evaluation": str(ev)}
