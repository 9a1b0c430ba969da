"""PID tuning of every shipped plant with sensor noise and run-to-run variation (issue 14).

For each plant (``thesis-table1``, ``thesis-arm``), optimiser, budget and seed, a whole
:func:`pamtune.study.tune` study runs with noise in the loop (sensor noise of a camera and a
+-5 % run-to-run jitter of the plant parameters); its *recommended* gains are then scored as
deployed: the expected objective over ``--k`` fresh noise/variation realisations
(:meth:`pamtune.study.TuneResult.deployed_cost`, ids never used by the study), beside the
noise-free objective.  Seeds are paired (seed s: the same optimiser seed and noise seed for
every optimiser).  Reported: mean and median deployed objective per (plant, budget, optimiser)
with a 95 % bootstrap CI over seeds, the paired ratio to ``--reference`` and problem wins.

Usage::

    OPENBLAS_NUM_THREADS=1 nice .venv/bin/python benchmarks/bench_pid_noisy.py \
        --optimizers ncma,swoa,cma,ng-tbpsa,random --budgets 100,300 --seeds 3 --seed-start 100
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from pamtune.optim.suites import bootstrap_ci

#: plant -> injected noise (sensor sd in the output's unit, relative jitter)
PLANTS = {
    "thesis-table1": {"sensor_std": 0.0005, "jitter": 0.05},   # 0.5 mm, a camera's noise
    "thesis-arm": {"sensor_std": 0.5, "jitter": 0.05},         # 0.5 deg
}


def run_one(plant: str, opt: str, budget: int, seed: int, k: int) -> dict:
    from pamtune.study import tune

    t0 = time.perf_counter()
    res = tune(plant, objective="iae", optimizer=opt, budget=budget, seed=seed,
               noise={**PLANTS[plant], "seed": seed})
    wall = time.perf_counter() - t0
    x = np.array([list(res.recommended.values())])
    dep = res.deployed_cost(x, k=k)[0]
    return {"plant": plant, "optimizer": opt, "budget": budget, "seed": seed,
            "recommended": res.recommended, "noise_free": float(res.noise_free_cost(x)[0]),
            "deployed_mean": dep["mean"], "deployed_ci": dep["ci"], "deployed_failed": dep["failed"],
            "k": k, "wall_s": wall, "batch": res.batch, "rule": res.recommendation_rule}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plants", default=",".join(PLANTS))
    ap.add_argument("--optimizers", default="ncma,swoa,cma,ng-tbpsa,random")
    ap.add_argument("--budgets", default="100,300")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--seed-start", type=int, default=100)
    ap.add_argument("--k", type=int, default=100, help="fresh realisations per deployed score (>= 100)")
    ap.add_argument("--reference", default="swoa")
    ap.add_argument("--out", default=None, help="directory for runs.jsonl (resumable) and table.md")
    a = ap.parse_args(argv)
    plants = [p for p in a.plants.split(",") if p]
    bad = [p for p in plants if p not in PLANTS]
    if bad or a.k < 1 or a.seeds < 1:
        print(f"error: field '--plants/--k/--seeds': got {bad or (a.k, a.seeds)}; allowed: "
              f"plants from {', '.join(PLANTS)}, k >= 1, seeds >= 1", file=sys.stderr)
        return 2
    runs, have = [], set()
    jpath = os.path.join(a.out, "runs.jsonl") if a.out else None
    if jpath:
        os.makedirs(a.out, exist_ok=True)
        if os.path.exists(jpath):
            for line in open(jpath):
                try:
                    r = json.loads(line)
                except ValueError:
                    continue
                runs.append(r)
                have.add((r["plant"], r["optimizer"], r["budget"], r["seed"], r["k"]))
    for s in range(a.seed_start, a.seed_start + a.seeds):
        for p in plants:
            for b in map(int, a.budgets.split(",")):
                for o in a.optimizers.split(","):
                    if (p, o, b, s, a.k) in have:
                        continue
                    r = run_one(p, o, b, s, a.k)
                    runs.append(r)
                    if jpath:
                        with open(jpath, "a") as fh:
                            fh.write(json.dumps(r) + "\n")
    want = set(a.optimizers.split(","))
    runs = [r for r in runs if r["optimizer"] in want and r["plant"] in plants and r["k"] == a.k
            and a.seed_start <= r["seed"] < a.seed_start + a.seeds]
    lines = ["| plant | budget | optimiser | seeds | deployed IAE, mean [95 % CI] | median | "
             f"deployed / {a.reference} (geo. mean of paired ratios) | noise-free IAE, median | "
             "wins | wall s/run | batch |", "|" + "---|" * 11]
    groups: dict = {}
    for r in runs:
        groups.setdefault((r["plant"], r["budget"]), {}).setdefault(r["optimizer"], {})[r["seed"]] = r
    for (p, b), by in sorted(groups.items()):
        seeds = sorted(set.intersection(*(set(v) for v in by.values())))
        wins = {o: 0 for o in by}
        for s in seeds:
            best = min(by[o][s]["deployed_mean"] for o in by)
            for o in by:
                wins[o] += by[o][s]["deployed_mean"] <= best
        for o in sorted(by, key=lambda o: np.mean([by[o][s]["deployed_mean"] for s in seeds])):
            v = np.array([by[o][s]["deployed_mean"] for s in seeds])
            m, lo, hi = bootstrap_ci(v, "mean")
            ratio = "—"
            if a.reference in by and o != a.reference:
                rr = np.log(v / np.array([by[a.reference][s]["deployed_mean"] for s in seeds]))
                g, glo, ghi = bootstrap_ci(rr, "mean")
                ratio = f"{np.exp(g):.2f} [{np.exp(glo):.2f}, {np.exp(ghi):.2f}]"
            nf = np.median([by[o][s]["noise_free"] for s in seeds])
            wall = np.mean([by[o][s]["wall_s"] for s in seeds])
            lines.append(f"| {p} | {b} | {o} | {len(seeds)} | {m:.4g} [{lo:.4g}, {hi:.4g}] | "
                         f"{np.median(v):.4g} | {ratio} | {nf:.4g} | {wins[o]} | {wall:.1f} | "
                         f"{by[o][seeds[0]]['batch']} |")
    table = "\n".join(lines)
    print(table)
    if a.out:
        with open(os.path.join(a.out, "table.md"), "w") as fh:
            fh.write(table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
