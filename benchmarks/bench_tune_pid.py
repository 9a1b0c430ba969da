"""PID tuning of the thesis's Table 1 system in simulation: speed and quality of the result.

For each optimiser, :func:`pamtune.study.tune` runs a whole in-memory study (``--budget``
evaluations, one batched simulator call per ask, batch 64 by default) and is timed end to end
after a warm-up call has compiled the numba kernel (issue 3 target: 500 evaluations in < 2 s).
The recommended gains are then scored with the *noise-free* objective and compared with a
brute-force reference of the same objective over the same box: a coarse full grid
(``--grid`` points per gain, one ``simulate_batch`` call per chunk) refined twice by a finer grid
around the best cell (``--refine`` points per gain).  The reference is an upper bound on the true
minimum (a grid can miss a narrow valley); a negative "gap" means the optimiser beat the grid.

The time of one ``simulate_batch`` call of ``--budget`` instances is also measured: it is the
floor of the end-to-end time (the simulator's own cost), so the optimiser/storage overhead is the
difference.

Usage::

    nice .venv/bin/python benchmarks/bench_tune_pid.py                        # Markdown table
    nice .venv/bin/python benchmarks/bench_tune_pid.py --optimizers swoa,sa --seeds 3 --json

Figures depend on the machine and its load: report the machine with them.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time

import numpy as np

import pamtune
from pamtune.sim import simulate_batch
from pamtune.study import tune

BOUNDS = {"kp": (0.0, 5000.0), "ki": (0.0, 4000.0), "kd": (0.0, 20.0)}
TARGET_S = 2.0


def _costs(p, objective: str, G: np.ndarray, chunk: int = 512) -> np.ndarray:
    out = []
    for s in range(0, G.shape[0], chunk):
        g = G[s:s + chunk]
        b = simulate_batch(p, objective=objective, inputs={"kp": g[:, 0], "ki": g[:, 1], "kd": g[:, 2]})
        out.append(np.asarray(b.cost, dtype=float))
    return np.concatenate(out)


def _grid(lo: np.ndarray, hi: np.ndarray, k: int) -> np.ndarray:
    axes = [np.linspace(a, b, k) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(lo))


def brute_force(p, objective: str, k: int, k_refine: int, rounds: int = 2) -> dict:
    """Coarse grid + ``rounds`` local refinements around the best point."""
    lo = np.array([b[0] for b in BOUNDS.values()])
    hi = np.array([b[1] for b in BOUNDS.values()])
    G = _grid(lo, hi, k)
    c = _costs(p, objective, G)
    n = G.shape[0]
    i = int(np.nanargmin(np.where(np.isfinite(c), c, np.inf)))
    best_x, best_c = G[i], float(c[i])
    step = (hi - lo) / (k - 1)
    for _ in range(rounds):
        rlo = np.maximum(lo, best_x - step)
        rhi = np.minimum(hi, best_x + step)
        G2 = _grid(rlo, rhi, k_refine)
        c2 = _costs(p, objective, G2)
        n += G2.shape[0]
        j = int(np.argmin(np.where(np.isfinite(c2), c2, np.inf)))
        if c2[j] < best_c:
            best_x, best_c = G2[j], float(c2[j])
        step = (rhi - rlo) / (k_refine - 1)
    return {"gains": dict(zip(BOUNDS, map(float, best_x))), "cost": best_c, "n_simulations": n,
            "grid": k, "refine": k_refine, "rounds": rounds}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="thesis-table1")
    ap.add_argument("--objective", default="iae")
    ap.add_argument("--optimizers", default="swoa,swoa-thesis,sa,ga,random,optuna-tpe,ng-tbpsa,cma")
    ap.add_argument("--budget", type=int, default=500)
    ap.add_argument("--batch", type=int, default=None, help="points per ask (default: tune()'s, 64)")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--grid", type=int, default=9, help="coarse grid points per gain")
    ap.add_argument("--refine", type=int, default=5, help="refinement grid points per gain")
    ap.add_argument("--reference", default=None,
                    help="JSON file caching the brute-force reference (computed if absent)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    p = pamtune.load_params(a.config)

    t0 = time.perf_counter()
    simulate_batch(p, objective=a.objective, kp=800.0, ki=100.0, kd=16.0, duration_s=0.01)
    compile_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    G = np.column_stack([rng.uniform(lo, hi, a.budget) for lo, hi in BOUNDS.values()])
    t0, c0 = time.perf_counter(), time.process_time()
    _costs(p, a.objective, G, chunk=64)
    sim_s, sim_cpu = time.perf_counter() - t0, time.process_time() - c0

    ref = None
    if a.reference and os.path.exists(a.reference):
        with open(a.reference) as fh:
            ref = json.load(fh)
        if (ref.get("config"), ref.get("objective"), ref.get("grid"), ref.get("refine")) != \
                (a.config, a.objective, a.grid, a.refine):
            ref = None
    if ref is None:
        t0 = time.perf_counter()
        ref = brute_force(p, a.objective, a.grid, a.refine)
        ref.update(config=a.config, objective=a.objective, wall_s=time.perf_counter() - t0)
        if a.reference:
            with open(a.reference, "w") as fh:
                json.dump(ref, fh, indent=1)

    rows = []
    for name in a.optimizers.split(","):
        for seed in range(a.seeds):
            t0, c0 = time.perf_counter(), time.process_time()
            res = tune(p, objective=a.objective, optimizer=name, budget=a.budget, batch=a.batch,
                       bounds=BOUNDS, seed=seed)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            s = res.scores()
            rows.append({"optimizer": name, "seed": seed, "wall_s": wall, "cpu_s": cpu, "study_wall_s": res.wall_s,
                         "evaluations": res.n_evaluations, "batch": res.batch,
                         "recommended": res.recommended, "rule": res.recommendation_rule,
                         "cost": s["recommended"], "gap_pct": 100 * (s["recommended"] / ref["cost"] - 1),
                         "thesis_best_cost": min(r["cost"] for r in s["thesis"] if r["table"] == 3)})
    summary = []
    for name in a.optimizers.split(","):
        rs = [r for r in rows if r["optimizer"] == name]
        summary.append({"optimizer": name, "seeds": len(rs),
                        "wall_s_median": statistics.median(r["wall_s"] for r in rs),
                        "wall_s_max": max(r["wall_s"] for r in rs),
                        "cpu_s_median": statistics.median(r["cpu_s"] for r in rs),
                        "cost_median": statistics.median(r["cost"] for r in rs),
                        "cost_worst": max(r["cost"] for r in rs),
                        "gap_pct_median": statistics.median(r["gap_pct"] for r in rs),
                        "rule": rs[0]["rule"], "evaluations": rs[0]["evaluations"], "batch": rs[0]["batch"]})
    out = {"config": a.config, "objective": a.objective, "budget": a.budget, "compile_s": compile_s,
           "simulate_batch_budget_s": sim_s, "simulate_batch_budget_cpu_s": sim_cpu, "reference": ref, "summary": summary, "runs": rows,
           "thesis_table3_best_cost": rows[0]["thesis_best_cost"] if rows else math.nan}
    if a.json:
        print(json.dumps(out, indent=1, default=float))
        return 0
    print(f"{a.config}, objective {a.objective}, {a.budget} evaluations per study, box "
          + ", ".join(f"{k} {lo:g}..{hi:g}" for k, (lo, hi) in BOUNDS.items()))
    print(f"warm-up / compile call: {compile_s:.2f} s; {a.budget} simulations alone "
          f"(simulate_batch, chunks of 64): {sim_s:.2f} s wall, {sim_cpu:.2f} s CPU (all threads)")
    print(f"brute-force reference ({ref['grid']}^3 grid + 2 x {ref['refine']}^3 refinements, "
          f"{ref['n_simulations']} simulations): {a.objective} = {ref['cost']:.6g} at "
          + ", ".join(f"{k} = {v:.5g}" for k, v in ref["gains"].items()))
    print(f"best thesis Table 3 gains in this simulator: {a.objective} = {out['thesis_table3_best_cost']:.6g}\n")
    print(f"| optimizer | seeds | end-to-end wall s (median) | max | CPU s (median, all threads) | "
          f"< {TARGET_S:g} s wall | noise-free {a.objective} at recommendation (median) | worst | "
          "gap to brute force % (median) | rule |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in summary:
        ok = "yes" if r["wall_s_median"] < TARGET_S else "**no**"
        print(f"| {r['optimizer']} | {r['seeds']} | {r['wall_s_median']:.2f} | {r['wall_s_max']:.2f} | "
              f"{r['cpu_s_median']:.2f} | {ok} | "
              f"{r['cost_median']:.6g} | {r['cost_worst']:.6g} | {r['gap_pct_median']:+.1f} | {r['rule']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
