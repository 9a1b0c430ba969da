"""The main job, ``pamtune demo``: a system end to end in under a minute (default the thesis's
Table 1 system; ``--config thesis-arm`` or any TOML config works the same, with the set's own
labels, units and tuning box from :mod:`pamtune.params.labels`).

Steps (each writes its figures into the report folder and a section of ``README.md`` there):

1. The thesis's published SA gains (Tables 2 and 3) simulated on pamtune's model, next to the
   thesis's own scores (for a set whose ``[labels]`` say the thesis's gains were tuned for
   another system: the set's own gains instead).
2. A spread of alternatives: thousands of random gains in one batched simulator call, the
   distribution of their IAE and the best responses.
3. Tuning in simulation with a small budget, several optimisers side by side (convergence plot,
   recommended gains, noise-free score).
4. A coarse brute-force map of the objective (fig. 41 style) with the tuned gains on it.
5. From a real recording to tuned gains: rig A fitted, validated on another cycle, tuned
   (:mod:`pamtune.report.real_rig`; skipped, with a note, without ``../shared/data/real/``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..io import write_json
from ..params import ParameterSet, load_params

#: Gain box of the demo for Table 1 (the thesis's SA search area); other sets use their own
#: ``[tuning]`` bounds (:func:`pamtune.params.labels.labels_for`).
BOUNDS = {"kp": (0.0, 5000.0), "ki": (0.0, 4000.0), "kd": (0.0, 20.0)}

#: Optimisers of the tuning step; optimiser ``j`` is drawn in colour ``C{j+1}`` in every figure
#: (the map's markers use the same rule), ``C0`` is kept for single curves.
OPTIMIZERS = ("swoa", "random", "optuna-tpe")


def optimizer_colors(names: Any) -> dict[str, str]:
    """One matplotlib colour per optimiser, the same in every plot of the report."""
    return {n: f"C{(j + 1) % 10}" for j, n in enumerate(names)}


def _labels(p: ParameterSet) -> Any:
    from ..params.labels import labels_for
    return labels_for(p)


def _box(p: ParameterSet) -> dict[str, tuple[float, float]]:
    b = _labels(p).bounds
    return {k: b[k] for k in ("kp", "ki", "kd") if k in b}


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
    from ..objectives import DIRECT_CATEGORIES, direct_category
    from ..report.plots import plot_response
    from ..sim import simulate, simulate_batch
    from ..study import THESIS_GAINS

    lab = _labels(p)
    iae_label = lab.objective_label("iae")
    if not lab.thesis_gains:  # the thesis's gains belong to another system: show this set's own
        g = {k: p[f"controller.{k}"] for k in ("kp", "ki", "kd")}
        r = simulate(p)
        path = rep.out_dir / "set_gains_response.png"
        plot_response([r], labels=["kp={kp:.4g}, ki={ki:.4g}, kd={kd:.4g}".format(**g)], path=str(path),
                      title=f"{p.name}: the set's own gains")
        rep.files["set_gains"] = path.name
        rep.facts["set_gains"] = {"gains": g, "iae": float(r.metrics["iae"]), "t98": float(r.metrics["t98"]),
                                  "overshoot_pct": float(r.metrics["overshoot_pct"])}
        units = {k: lab.gain_unit(k) for k in g}
        rep.sections.append(
            f"## 1. The set's own gains\n\nThe thesis's Table 2/3 gains were tuned for its Table 1 mass-spring "
            f"system (PWM duty per metre); {p.name} is {lab.system}, controlled in {lab.unit}, so they are not "
            "simulated here. The set's own gains (`pamtune params show "
            f"{p.name} --reasons` says where they come from):\n\n"
            + _table(["kp [" + units["kp"] + "]", "ki [" + units["ki"] + "]", "kd [" + units["kd"] + "]",
                      iae_label, "t98 [s]", "overshoot [%]"],
                     [[g["kp"], g["ki"], g["kd"], float(r.metrics["iae"]), float(r.metrics["t98"]),
                       float(r.metrics["overshoot_pct"])]])
            + f"\n\n![response]({path.name})\n")
        return
    G = np.array([[r["kp"], r["ki"], r["kd"]] for r in THESIS_GAINS])
    res = simulate_batch(p, kp=G[:, 0], ki=G[:, 1], kd=G[:, 2], record=10)
    m = res.metrics
    cat = direct_category(m["t98"], m["overshoot"], m["final_y"], m["setpoint"], m["y0"])
    rows = []
    for i, r in enumerate(THESIS_GAINS):
        ours = m["direct"][i] if r["objective"] == "direct" else m["iae"][i]
        unit = "s" if r["objective"] == "direct" else lab.objective_unit("iae")
        what = (f"direct, {DIRECT_CATEGORIES[int(cat[i])]}" if r["objective"] == "direct" else "IAE")
        rows.append([f"T{r['table']}.{r['test']}", r["kp"], r["ki"], r["kd"], what, f"{r['score']:.4g} {unit}",
                     f"{float(ours):.4g} {unit}", float(m["t98"][i]), float(m["overshoot_pct"][i])])
    for table in (2, 3):
        idx = [i for i, r in enumerate(THESIS_GAINS) if r["table"] == table]
        path = rep.out_dir / f"thesis_table{table}_responses.png"
        plot_response([res[i] for i in idx], labels=[f"Table {table} test {THESIS_GAINS[i]['test']}" for i in idx],
                      path=str(path), title=f"Thesis Table {table} gains on pamtune's Table 1 model")
        rep.files[f"thesis_table{table}"] = path.name
    rep.facts["thesis_gains"] = [{"row": r[0], "objective": THESIS_GAINS[i]["objective"],
                                  "thesis_score": THESIS_GAINS[i]["score"],
                                  "pamtune_score": float(m["direct"][i] if THESIS_GAINS[i]["objective"] == "direct"
                                                         else m["iae"][i]),
                                  "direct_category": DIRECT_CATEGORIES[int(cat[i])]}
                                 for i, r in enumerate(rows)]
    t2 = [i for i, r in enumerate(THESIS_GAINS) if r["table"] == 2]
    n_late = int(sum(int(cat[i]) != 1 for i in t2))
    cats = sorted({DIRECT_CATEGORIES[int(cat[i])] for i in t2 if int(cat[i]) != 1})
    rep.sections.append(
        "## 1. The thesis's published gains\n\n"
        "Simulated Annealing results of the thesis simulated on pamtune's model of the Table 1 system "
        f"(Euler, dt = {p['simulation.dt_s']:g} s, {p['scenario.duration_s']:g} s). Table 3's score is the IAE "
        f"[{lab.objective_unit('iae')}]. Table 2's score is the thesis's *direct penalisation* (eq. 6.15-6.18) "
        "[s]: each response is put into one of four categories and scored by it: *under 98 %* "
        "(never reaches 98 % of the step): t_s + distance left; *0 -> 98 % rise* (reaches 98 % without "
        "overshoot): the 0 -> 98 % rise time itself; *overshoot*: t_s + 350 x overshoot + time of the last "
        "overshoot; *raise only*: t_s + 600 x final excess. The thesis's 0.15 are rise times (no overshoot). "
        + (f"On pamtune's model {n_late} of the {len(t2)} Table 2 gain sets fall in the "
           f"{' / '.join(repr(c) for c in cats)} category instead (they overshoot or end a little above "
           f"the set-point), which is scored from t_s = {p['scenario.duration_s']:g} s upwards: a small "
           "difference in the response makes the score jump from ~0.15 to ~5 (each row's category is in "
           "the table). " if n_late else "On pamtune's model they are rise times too. ")
        + "The thesis leaves the valve constants, supply pressure and damping out; pamtune's "
        "defaults are estimates (see `pamtune params show thesis-table1 --reasons`), so the scores need "
        "not match.\n\n"
        + _table(["row", "kp", "ki", "kd", "score (category)", "thesis score", "pamtune score", "t98 [s]",
                  "overshoot [%]"], rows)
        + f"\n\n![Table 2]({rep.files['thesis_table2']})\n![Table 3]({rep.files['thesis_table3']})\n")


def step_spread(p: ParameterSet, rep: DemoReport, n: int = 4096, seed: int = 0) -> None:
    """Random gains over the demo box in one batched call: IAE distribution and best responses."""
    from matplotlib.figure import Figure

    from ..report.plots import plot_response
    from ..sim import simulate, simulate_batch

    lab = _labels(p)
    box = _box(p)
    iae_label = lab.objective_label("iae")
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(lo, hi, n) for lo, hi in box.values()])
    # compile (or load) the kernel first, so that the timing below is the simulation alone
    simulate_batch(p, kp=X[:256, 0], ki=X[:256, 1], kd=X[:256, 2], duration_s=10 * p["simulation.dt_s"])
    t0 = time.perf_counter()
    res = simulate_batch(p, kp=X[:, 0], ki=X[:, 1], kd=X[:, 2], objective="iae")
    wall = time.perf_counter() - t0
    iae = res.cost
    ok = res.ok
    steps = n * round(res.duration_s / p["simulation.dt_s"])
    fig = Figure(figsize=(6, 3.4))
    ax = fig.subplots()
    finite = iae[np.isfinite(iae)]
    ax.hist(np.log10(finite), bins=60, color="tab:blue")
    ax.set_xlabel(f"log10 of the {iae_label}")
    ax.set_ylabel("gain sets")
    ax.set_title(f"{n} random gain sets in one batch ({wall:.2f} s)")
    fig.tight_layout()
    hp = rep.out_dir / "spread_iae_hist.png"
    fig.savefig(hp, dpi=110)
    best = np.argsort(np.where(np.isfinite(iae), iae, np.inf))[:3]
    worst_ok = int(np.nanargmax(np.where(ok & np.isfinite(iae), iae, -np.inf)))
    picks = list(best) + [worst_ok]
    sims = [simulate(p, kp=X[i, 0], ki=X[i, 1], kd=X[i, 2]) for i in picks]
    rp = rep.out_dir / "spread_responses.png"
    plot_response(sims, labels=[f"best {k + 1}" for k in range(3)] + ["worst"], path=str(rp),
                  title="Best three and the worst (not diverged) of the random spread (IAE)")
    rep.files["spread_hist"], rep.files["spread_responses"] = hp.name, rp.name
    rep.timings_s["spread_batch"] = wall
    rep.facts["spread"] = {"n": n, "wall_s": wall, "instance_steps_per_s": steps / wall,
                           "best_iae": float(iae[best[0]]), "best_gains": X[best[0]].tolist(),
                           "median_iae": float(np.median(finite)),
                           "flagged": {k: int(np.sum(res.status == c))
                                       for c, k in enumerate(("ok", "crossed", "capped", "diverged", "geometry"))
                                       if np.any(res.status == c)}}
    rows = [[f"best {k + 1}", *X[i].tolist(), float(iae[i])] for k, i in enumerate(best)]
    rep.sections.append(
        "## 2. A spread of alternatives\n\n"
        f"{n} gain sets drawn uniformly from "
        + ", ".join(f"{k} in [{lo:g}, {hi:g}] {lab.gain_unit(k)}" for k, (lo, hi) in box.items())
        + f" ({lab.bounds_reason or 'the [tuning] bounds of the set'}), "
        f"simulated in one batched call in {wall:.2f} s ({steps / wall / 1e6:.0f} M instance-steps/s on this machine). "
        f"Median IAE {np.median(finite):.3g} {lab.objective_unit('iae')}.\n\n"
        + _table(["", "kp", "ki", "kd", iae_label], rows)
        + f"\n\n![IAE histogram]({hp.name})\n![responses]({rp.name})\n")


def step_tuning(p: ParameterSet, rep: DemoReport, budget: int = 150,
                optimizers: tuple[str, ...] = OPTIMIZERS, seed: int = 0) -> None:
    """Tune kp, ki, kd on the IAE with a small budget, several optimisers side by side."""
    from matplotlib.figure import Figure

    from ..report.plots import plot_response
    from ..sim import simulate
    from ..study import tune

    lab = _labels(p)
    box = _box(p)
    iae_label = lab.objective_label("iae")
    colors = optimizer_colors(optimizers)
    results = {}
    for name in optimizers:
        t0 = time.perf_counter()
        # 10 asks: small enough batches for the adaptive optimisers to adapt within the budget
        results[name] = tune(p, objective="iae", optimizer=name, budget=budget, bounds=box, seed=seed,
                             batch=max(1, budget // 10))
        rep.timings_s[f"tune_{name}"] = time.perf_counter() - t0
    fig = Figure(figsize=(6.5, 3.8))
    ax = fig.subplots()
    rows = []
    for name, r in results.items():
        c = r.convergence()
        ax.plot(c["evals"], c["best_so_far"], label=f"{name} (best observed)", color=colors[name])
        rows.append([name, *[r.recommended[k] for k in ("kp", "ki", "kd")], r.recommendation_rule,
                     float(r.scores()["recommended"]), rep.timings_s[f"tune_{name}"]])
    ax.set_yscale("log")
    ax.set_xlabel("evaluations")
    ax.set_ylabel(iae_label)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Tuning in simulation, budget {budget}")
    fig.tight_layout()
    cp = rep.out_dir / "tuning_convergence.png"
    fig.savefig(cp, dpi=110)
    sims = [simulate(p, **{k: r.recommended[k] for k in ("kp", "ki", "kd")}) for r in results.values()]
    rp = rep.out_dir / "tuning_responses.png"
    plot_response(sims, labels=list(results), path=str(rp), title="Responses of the recommended gains",
                  colors=[colors[n] for n in results])
    rep.files["tuning_convergence"], rep.files["tuning_responses"] = cp.name, rp.name
    rep.facts["tuning"] = {name: {"recommended": r.recommended, "noise_free_iae": float(r.scores()["recommended"]),
                                  "rule": r.recommendation_rule} for name, r in results.items()}
    rep.sections.append(
        "## 3. Tuning in simulation\n\n"
        f"Each optimiser gets {budget} evaluations of the IAE on the box above (seed {seed}, 10 batches); the table gives the "
        "gains it recommends (by its declared rule) and their IAE. The thesis's SA took 5-12 h per run for Table 3.\n\n"
        + _table(["optimiser", f"kp [{lab.gain_unit('kp')}]", f"ki [{lab.gain_unit('ki')}]",
                  f"kd [{lab.gain_unit('kd')}]", "rule", iae_label, "wall [s]"], rows)
        + "\n\nEach optimiser has the same colour in every figure of this report."
        + f"\n\n![convergence]({cp.name})\n![responses]({rp.name})\n")
    rep.tuned.update(results)


def step_map(p: ParameterSet, rep: DemoReport, n_axis: int = 41) -> None:
    """A coarse kp-ki map of the IAE (at the first tuned kd, or the set's own), tuned gains marked."""
    import matplotlib.pyplot as plt

    from ..sweep.maps import coarse_map_figure

    lab = _labels(p)
    box = _box(p)
    tuned = rep.tuned
    kd = float(next(iter(tuned.values())).recommended["kd"]) if tuned else float(p["controller.kd"])
    # same order as the tuning step, so that optimiser j has marker colour C{j+1} as in its plots
    mark = {name: (r.recommended["kp"], r.recommended["ki"]) for name, r in tuned.items()}
    where = "the first optimiser's tuned kd" if tuned else "the set's own kd"
    title = f"IAE over kp, ki at kd = {kd:.3g} {lab.gain_unit('kd')}"
    fig = coarse_map_figure(p, objective="iae", kp=(box["kp"][0], box["kp"][1], n_axis),
                            ki=(box["ki"][0], box["ki"][1], n_axis), kd=kd, out_dir=rep.out_dir,
                            mark=mark or None, title=title)
    # redraw from the computed map with units on the axes and the colour bar (no new simulations)
    f = fig.map.plot(None, marks=mark or None, log=True, title=title)
    main_axes = [a for a in f.axes if a.get_label() != "<colorbar>"]
    for ax in main_axes:
        if ax.get_xlabel() == "kp":
            ax.set_xlabel(f"kp [{lab.gain_unit('kp')}]")
        if ax.get_ylabel() == "ki":
            ax.set_ylabel(f"ki [{lab.gain_unit('ki')}]")
    for ax in f.axes:
        if ax.get_label() == "<colorbar>":
            ax.set_ylabel(lab.objective_label("iae") + " (log scale)")
    f.savefig(fig.path, dpi=130, bbox_inches="tight")
    plt.close(f)
    opt = {k: (float(v) if isinstance(v, (int, float, np.floating)) else v) for k, v in fig.optimum.items()
           if k != "index"}
    rep.timings_s["map"] = fig.wall_s
    rep.files["map"] = Path(fig.path).name
    rep.facts["map"] = {"n": fig.simulations, "kd": kd, "optimum": opt, "wall_s": fig.wall_s}
    marked = (" The tuned gains are marked (each optimiser in its colour of the tuning plots); they were tuned "
              "in 3-D, so at their own kd the map's optimum need not coincide with them." if mark else
              " No tuning ran in this demo (step `tuning` not selected), so no tuned gains are marked.")
    rep.sections.append(
        "## 4. Brute-force map\n\n"
        f"{n_axis} x {n_axis} grid of kp and ki at kd = {kd:.4g} {lab.gain_unit('kd')} ({where}; "
        f"{fig.simulations} simulations, {fig.wall_s:.1f} s). Grid optimum: "
        + ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in opt.items())
        + f" (cost: {lab.objective_label('iae')})." + marked + "\n\n" + f"![map]({rep.files['map']})\n")


from .real_rig import step_real_rig  # noqa: E402  (issue 13: rig A from its recording to tuned gains)

STEPS: dict[str, Callable[..., None]] = {"thesis": step_thesis_gains, "spread": step_spread,
                                         "tuning": step_tuning, "map": step_map, "real": step_real_rig}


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
            f"System: {_labels(p).system}; controlled output: {_labels(p).output_label}.\n\n"
            f"Total {rep.timings_s['total']:.1f} s. Reproduce with `pamtune demo --out {out}"
            + ("" if p.name == "thesis-table1" else f" --config {p.source if p.source and not p.source.startswith('<') else p.name}")
            + (f" --steps {','.join(steps)}" if tuple(steps) != tuple(STEPS) else "") + "`.\n\n")
    (out / "README.md").write_text(head + "\n".join(rep.sections))
    write_json(rep.to_dict(), out / "summary.json")
    rep.files["summary"] = "README.md"
    return rep
