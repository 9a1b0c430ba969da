"""ask + tell overhead per evaluation of pamtune's optimisers (issue 3 target: < 1 ms).

The objective is a noisy 3-D sphere whose cost is excluded from the timing: only ``opt.ask`` and
``opt.tell`` are timed (``recommend`` is timed separately, once at the end, because a study calls
it per batch, not per evaluation).  Each configuration is run ``--repeats`` times and the median
is reported.  Figures depend on the machine and its load; report the machine with them.

Usage::

    nice .venv/bin/python benchmarks/bench_optim_overhead.py            # Markdown table
    nice .venv/bin/python benchmarks/bench_optim_overhead.py --json
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np

import pamtune.optim as po

TARGET_MS = 1.0


def measure(name: str, budget: int, batch: int, noisy: bool, seed: int, rec: bool = True) -> dict:
    """One run: returns ask+tell ms per evaluation and the time of one recommend()."""
    opt = po.make(name, bounds=[(0.0, 5000.0), (0.0, 4000.0), (0.0, 20.0)], seed=seed,
                  noisy=noisy, budget=budget)
    rng = np.random.default_rng(seed)
    centre = np.array([800.0, 300.0, 15.0])
    scale = np.array([5000.0, 4000.0, 20.0])
    t_opt = 0.0
    c_opt = 0.0
    n = 0
    while n < budget:
        m = min(batch, budget - n)
        c0, t0 = time.process_time(), time.perf_counter()
        X = opt.ask(m)
        t1, c1 = time.perf_counter(), time.process_time()
        y = np.sum(((X - centre) / scale) ** 2, axis=1) + (0.01 * rng.standard_normal(m) if noisy else 0)
        c2, t2 = time.process_time(), time.perf_counter()
        opt.tell(X, y)
        t3, c3 = time.perf_counter(), time.process_time()
        t_opt += (t1 - t0) + (t3 - t2)
        c_opt += (c1 - c0) + (c3 - c2)
        n += m
    t4 = time.perf_counter()
    if rec:
        opt.recommend()
    t_rec = time.perf_counter() - t4 if rec else float("nan")
    return {"ms_per_eval": 1e3 * t_opt / budget, "cpu_ms_per_eval": 1e3 * c_opt / budget,
            "recommend_ms": 1e3 * t_rec, "rule": opt.recommendation_rule}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--algorithms", default="swoa,sa,ga,random,swoa-thesis,grid")
    ap.add_argument("--budgets", default="500,2000")
    ap.add_argument("--batches", default="1,64")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-recommend", action="store_true", help="do not time recommend()")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    rows = []
    for name in a.algorithms.split(","):
        for budget in map(int, a.budgets.split(",")):
            for batch in map(int, a.batches.split(",")):
                for noisy in (False, True):
                    rs = [measure(name, budget, batch, noisy, s, not a.no_recommend)
                          for s in range(a.repeats)]
                    rows.append({"algorithm": name, "budget": budget, "batch": batch, "noisy": noisy,
                                 "ms_per_eval": statistics.median(r["ms_per_eval"] for r in rs),
                                 "ms_per_eval_max": max(r["ms_per_eval"] for r in rs),
                                 "cpu_ms_per_eval": statistics.median(r["cpu_ms_per_eval"] for r in rs),
                                 "recommend_ms": statistics.median(r["recommend_ms"] for r in rs),
                                 "rule": rs[0]["rule"]})
    if a.json:
        print(json.dumps({"target_ms": TARGET_MS, "rows": rows}, indent=1))
        return 0
    print(f"ask+tell overhead per evaluation (median of {a.repeats}; target < {TARGET_MS} ms)\n")
    print("| algorithm | budget | batch | noisy | ask+tell ms/eval (median) | max | < 1 ms | "
          "CPU ms/eval (process time: load-independent) | one recommend() ms | rule |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ok = "yes" if r["ms_per_eval"] < TARGET_MS else "**no**"
        print(f"| {r['algorithm']} | {r['budget']} | {r['batch']} | {r['noisy']} | {r['ms_per_eval']:.4f} | "
              f"{r['ms_per_eval_max']:.4f} | {ok} | {r['cpu_ms_per_eval']:.4f} | {r['recommend_ms']:.1f} | "
              f"{r['rule']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
