"""The main job, ``pamtune demo``: the thesis's Table 1 system end to end in under a minute.

Steps (each writes its figures into the report folder and a section of ``README.md`` there):

1. The thesis's published SA gains (Tables 2 and 3) simulated on pamtune's model, next to the
   thesis's own scores.
2. A spread of alternatives: thousands of random gains in one batched simulator call, the
   distribution of their IAE and the best responses.
3. Tuning in simulation with a small budget, several optimisers side by side (convergence plot,
   recommended gains, noise-free score).
4. A coarse brute-force map of the objective (fig. 41 style) with the tuned gains on it.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..params import ParameterSet, load_params

#: Gain box of the demo (the thesis's SA search area for Table 1).
BOUNDS = {"kp": (0.0, 5000.0), "ki": (0.0, 4000.0), "kd": (0.0, 20.0)}


@dataclass
class DemoReport:
    """What :func:`run_demo` produced."""

    out_dir: Path
    files: dict[str, str] = field(default_factory=dict)
    sections: list[str] = field(default_factory=list)
    facts: dict[str, Any] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    tuned: dict[str, Any] = field(default_factory=dict)  # optimiser name -> TuneResult (step 3)

    def to_dict(self) -> dict[str, Any]:
        return {"out_dir": str(self.out_dir), "files": self.files, "facts": self.facts, "timings_s": self.timings_s}


def _table(header: list[str], rows: list[list[Any]]) -> str:
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(out)


def step_thesis_gains(p: ParameterSet, rep: DemoReport) -> None:
    """Simulate the thesis's Table 2 and 3 gains; plot and tabulate against the published scores."""
    from ..report.plots import plot_response
    from ..sim import simulate_batch
    from ..study import THESIS_GAINS

    G = np.array([[r["kp"], r["ki"], r["kd"]] for r in THESIS_GAINS])
    res = simulate_batch(p, kp=G[:, 0], ki=G[:, 1], kd=G[:, 2], record=10)
    m = res.metrics
    rows = []
    for i, r in enumerate(THESIS_GAINS):
        ours = m["direct"][i] if r["objective"] == "direct" else m["iae"][i]
        rows.append([f"T{r['table']}.{r['test']}", r["kp"], r["ki"], r["kd"], r["objective"], r["score"], float(ours),
                     float(m["t98"][i]), float(m["overshoot_pct"][i])])
    for table in (2, 3):
        idx = [i for i, r in enumerate(THESIS_GAINS) if r["table"] == table]
        path = rep.out_dir / f"thesis_table{table}_responses.png"
        plot_response([res[i] for i in idx], labels=[f"Table {table} test {THESIS_GAINS[i]['test']}" for i in idx],
                      path=str(path), title=f"Thesis Table {table} gains on pamtune's Table 1 model")
        rep.files[f"thesis_table{table}"] = path.name
    rep.facts["thesis_gains"] = [{"row": r[0], "objective": r[4], "thesis_score": r[5], "pamtune_score": r[6]}
                                 for r in rows]
    rep.sections.append(
        "## 1. The thesis's published gains\n\n"
        "Simulated Annealing results of the thesis (Table 2: direct penalisation, eq. 6.15-6.18, score in s; "
        "Table 3: IAE, score in m s) simulated on pamtune's model of the Table 1 system (Euler, dt = 1e-4 s, 5 s). "
        "The thesis leaves the valve constants, supply pressure and damping out; pamtune's defaults are "
        "estimates (see `pamtune params show thesis-table1 --reasons`), so the scores need not match.\n\n"
        + _table(["row", "kp", "ki", "kd", "objective", "thesis score", "pamtune score", "t98 [s]", "overshoot [%]"],
                 rows)
        + f"\n\n![Table 2]({rep.files['thesis_table2']})\n![Table 3]({rep.files['thesis_table3']})\n")


def step_spread(p: ParameterSet, rep: DemoReport, n: int = 4096, seed: int = 0) -> None:
    """Random gains over the demo box in one batched call: IAE distribution and best responses."""
    import matplotlib.pyplot as plt

    from ..report.plots import plot_response
    from ..sim import simulate, simulate_batch

    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(lo, hi, n) for lo, hi in BOUNDS.values()])
    # compile (or load) the kernel first, so that the timing below is the simulation alone
    simulate_batch(p, kp=X[:256, 0], ki=X[:256, 1], kd=X[:256, 2], duration_s=10 * p["simulation.dt_s"])
    t0 = time.perf_counter()
    res = simulate_batch(p, kp=X[:, 0], ki=X[:, 1], kd=X[:, 2], objective="iae")
    wall = time.perf_counter() - t0
    iae = res.cost
    ok = res.ok
    steps = n * round(res.duration_s / p["simulation.dt_s"])
    fig, ax = plt.subplots(figsize=(6, 3.4))
    finite = iae[np.isfinite(iae)]
    ax.hist(np.log10(finite), bins=60, color="tab:blue")
    ax.set_xlabel("log10 IAE [m s]")
    ax.set_ylabel("gain sets")
    ax.set_title(f"{n} random gain sets in one batch ({wall:.2f} s)")
    fig.tight_layout()
    hp = rep.out_dir / "spread_iae_hist.png"
    fig.savefig(hp, dpi=110)
    plt.close(fig)
    best = np.argsort(np.where(np.isfinite(iae), iae, np.inf))[:3]
    worst_ok = int(np.nanargmax(np.where(ok & np.isfinite(iae), iae, -np.inf)))
    picks = list(best) + [worst_ok]
    sims = [simulate(p, kp=X[i, 0], ki=X[i, 1], kd=X[i, 2]) for i in picks]
    rp = rep.out_dir / "spread_responses.png"
    plot_response(sims, labels=[f"best {k + 1}" for k in range(3)] + ["worst"], path=str(rp),
                  title="Best and worst of the random spread (IAE)")
    rep.files["spread_hist"], rep.files["spread_responses"] = hp.name, rp.name
    rep.timings_s["spread_batch"] = wall
    rep.facts["spread"] = {"n": n, "wall_s": wall, "instance_steps_per_s": steps / wall,
                           "best_iae": float(iae[best[0]]), "best_gains": X[best[0]].tolist(),
                           "median_iae": float(np.median(finite)),
                           "flagged": {k: int(np.sum(res.status == c)) for c, k in enumerate(("ok", "crossed", "capped", "diverged", "geometry")) if np.any(res.status == c)}}
    rows = [[f"best {k + 1}", *X[i].tolist(), float(iae[i])] for k, i in enumerate(best)]
    rep.sections.append(
        "## 2. A spread of alternatives\n\n"
        f"{n} gain sets drawn uniformly from kp in [0, 5000], ki in [0, 4000], kd in [0, 20] (the thesis's SA box), "
        f"simulated in one batched call in {wall:.2f} s ({steps / wall / 1e6:.0f} M instance-steps/s on this machine). "
        f"Median IAE {np.median(finite):.3g} m s.\n\n"
        + _table(["", "kp", "ki", "kd", "IAE [m s]"], rows)
        + f"\n\n![IAE histogram]({hp.name})\n![responses]({rp.name})\n")


def step_tuning(p: ParameterSet, rep: DemoReport, budget: int = 150,
                optimizers: tuple[str, ...] = ("swoa", "random", "optuna-tpe"), seed: int = 0) -> None:
    """Tune kp, ki, kd on the IAE with a small budget, several optimisers side by side."""
    import matplotlib.pyplot as plt

    from ..report.plots import plot_response
    from ..sim import simulate
    from ..study import tune

    results = {}
    for name in optimizers:
        t0 = time.perf_counter()
        # 10 asks: small enough batches for the adaptive optimisers to adapt within the budget
        results[name] = tune(p, objective="iae", optimizer=name, budget=budget, bounds=BOUNDS, seed=seed,
                             batch=max(1, budget // 10))
        rep.timings_s[f"tune_{name}"] = time.perf_counter() - t0
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    rows = []
    for name, r in results.items():
        c = r.convergence()
        ax.plot(c["evals"], c["best_so_far"], label=f"{name} (best observed)")
        rows.append([name, *[r.recommended[k] for k in ("kp", "ki", "kd")], r.recommendation_rule,
                     float(r.scores()["recommended"]), rep.timings_s[f"tune_{name}"]])
    ax.set_yscale("log")
    ax.set_xlabel("evaluations")
    ax.set_ylabel("IAE [m s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Tuning in simulation, budget {budget}")
    fig.tight_layout()
    cp = rep.out_dir / "tuning_convergence.png"
    fig.savefig(cp, dpi=110)
    plt.close(fig)
    sims = [simulate(p, **{k: r.recommended[k] for k in ("kp", "ki", "kd")}) for r in results.values()]
    rp = rep.out_dir / "tuning_responses.png"
    plot_response(sims, labels=list(results), path=str(rp), title="Responses of the recommended gains")
    rep.files["tuning_convergence"], rep.files["tuning_responses"] = cp.name, rp.name
    rep.facts["tuning"] = {name: {"recommended": r.recommended, "noise_free_iae": float(r.scores()["recommended"]),
                                  "rule": r.recommendation_rule} for name, r in results.items()}
    rep.sections.append(
        "## 3. Tuning in simulation\n\n"
        f"Each optimiser gets {budget} evaluations of the IAE on the box above (seed {seed}, 10 batches); the table gives the "
        "gains it recommends (by its declared rule) and their IAE. The thesis's SA took 5-12 h per run for Table 3.\n\n"
        + _table(["optimiser", "kp", "ki", "kd", "rule", "IAE [m s]", "wall [s]"], rows)
        + f"\n\n![convergence]({cp.name})\n![responses]({rp.name})\n")
    rep.tuned.update(results)


def step_map(p: ParameterSet, rep: DemoReport, n_axis: int = 41) -> None:
    """A coarse kp-ki map of the IAE at the first tuned kd, with the tuned gains marked."""
    from ..sweep.maps import coarse_map_figure

    tuned = rep.tuned
    kd = float(next(iter(tuned.values())).recommended["kd"]) if tuned else 16.0
    mark = {name: (r.recommended["kp"], r.recommended["ki"]) for name, r in tuned.items()}
    fig = coarse_map_figure(p, objective="iae", kp=(0.0, BOUNDS["kp"][1], n_axis), ki=(0.0, BOUNDS["ki"][1], n_axis),
                            kd=kd, out_dir=rep.out_dir, mark=mark or None,
                            title=f"IAE over kp, ki at kd = {kd:.3g} ({n_axis} x {n_axis}), tuned gains marked")
    opt = {k: (float(v) if isinstance(v, (int, float, np.floating)) else v) for k, v in fig.optimum.items()
           if k != "index"}
    rep.timings_s["map"] = fig.wall_s
    rep.files["map"] = Path(fig.path).name
    rep.facts["map"] = {"n": fig.simulations, "kd": kd, "optimum": opt, "wall_s": fig.wall_s}
    rep.sections.append(
        "## 4. Brute-force map\n\n"
        f"{n_axis} x {n_axis} grid of kp and ki at kd = {kd:.4g} ({fig.simulations} simulations, "
        f"{fig.wall_s:.1f} s). Grid optimum: " + ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                                                           for k, v in opt.items())
        + ". The tuned gains are marked; they were tuned in 3-D, so at their own kd the map's optimum need "
          "not coincide with them.\n\n" + f"![map]({rep.files['map']})\n")


STEPS: dict[str, Callable[..., None]] = {"thesis": step_thesis_gains, "spread": step_spread,
                                         "tuning": step_tuning, "map": step_map}


def run_demo(out_dir: str | Path = "reports/demo", params: str | ParameterSet = "thesis-table1",
             steps: tuple[str, ...] = tuple(STEPS), progress: bool = True, **step_options: Any) -> DemoReport:
    """Run the demo and write ``out_dir/README.md`` with its figures.

    Parameters
    ----------
    out_dir : str or Path
        Report folder (created).
    params : str or ParameterSet
        The system (default the thesis's Table 1).
    steps : tuple of str
        Which steps to run, among :data:`STEPS`.
    progress : bool
        Print one line per step on stderr.

    Returns
    -------
    DemoReport
    """
    import sys

    from ..errors import ConfigError

    for s in steps:
        if s not in STEPS:
            raise ConfigError("steps", s, "among " + ", ".join(STEPS))
    p = params if isinstance(params, ParameterSet) else load_params(params)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = DemoReport(out)
    t_all = time.perf_counter()
    for k, s in enumerate(steps, 1):
        if progress:
            print(f"[{k}/{len(steps)}] {STEPS[s].__doc__.splitlines()[0]}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        STEPS[s](p, rep, **step_options.get(s, {}))
        rep.timings_s[f"step_{s}"] = time.perf_counter() - t0
    rep.timings_s["total"] = time.perf_counter() - t_all
    head = (f"# pamtune demo: {p.name}\n\n{p.extra.get('meta', {}).get('description', '')}\n\n"
            f"Total {rep.timings_s['total']:.1f} s. Reproduce with `pamtune demo --out {out}`.\n\n")
    (out / "README.md").write_text(head + "\n".join(rep.sections))
    (out / "summary.json").write_text(json.dumps(rep.to_dict(), indent=2, default=float))
    rep.files["summary"] = "README.md"
    return rep
