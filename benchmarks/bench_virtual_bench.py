"""The thesis's bench comparison (7.5) on the virtual bench: SA, BO (skopt) and SWOA.

Each run tunes kp, ki, kd of the mass bench (``thesis-table1``: muscle + mass on a spring, the
7.5 bench, capacitive position sensor) against IAE with ``BUDGET`` experiments, one at a time as
on hardware. Experiments run through :class:`pamtune.bench.client.OfflineBenchEvaluator`: the
bench server's own state machine, PID, safety checks and reset-until-at-rest logic on the same
:class:`~pamtune.bench.drivers.VirtualDriver` (plant, capacitive-sensor noise, run-to-run
variation of supply pressure, friction and reset state, PWM jitter) that ``pamtune bench serve
--driver virtual`` uses, driven in-process on a simulated clock (no sockets), so much faster than
real time.

Equivalent bench time of a run (what the same study would take on hardware)::

    sum_i  experiment_i + max(reset_i, compute_i)

``experiment_i`` and ``reset_i`` are the plant seconds the bench loop spent (the reset waits until
the load is at rest, at least 2 s); ``compute_i`` is the measured wall time of the optimiser's
``tell`` + next ``ask`` on this machine (the client computes the next point while the bench
resets; only the part longer than the reset adds to the learning time). On a shared, loaded
machine wall time overstates the compute, so the CPU time of the same calls is recorded too
(``bench_time_cpu_s``: the estimate for a dedicated client computer).

Score of a run: its recommended gains (the optimiser's noise-robust recommendation) re-evaluated
``K`` times on a fresh virtual bench (another seed); the run's score is the mean IAE. Reported:
mean and 95 % t confidence interval over seeds of the learning time and of the score, and the
SWOA-vs-BO ratios next to the thesis's claims (SWOA 48.15 % shorter learning time, 8 % better
IAE than BO).

Usage::

    nice .venv/bin/python benchmarks/bench_virtual_bench.py --optimizers sa,swoa --seeds 0-4 \\
        --budget 500 --out reports/virtual_bench            # one JSON per (optimizer, seed)
    nice .venv/bin/python benchmarks/bench_virtual_bench.py --optimizers skopt --seeds 0 --out ...
    .venv/bin/python benchmarks/bench_virtual_bench.py --summarise reports/virtual_bench
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: The virtual mass bench: thesis-table1 plant; the PID at 200 Hz (a capacitive sensor through the
#: board's ADC; 30 Hz cannot hold this plant: at full duty the mass moves ~24 mm in one 33 ms tick).
#: Position limits: the beam's travel, [-20, 60] mm (a 20 mm step; > 200 % overshoot aborts).
CONFIG = """\
base = "thesis-table1"

[bench]
rate_hz = 200.0
y_min = -0.02
y_max = 0.06
max_duration_s = 10.0

[bench.virtual]
sensor = "capacitive"
"""

BOUNDS = {"kp": (0.0, 5000.0), "ki": (0.0, 4000.0), "kd": (0.0, 20.0)}  # the thesis's SA area (6.8.1.2)
THESIS = {"learning_time_reduction_pct": 48.15, "iae_improvement_pct": 8.0,
          "bo_learning_time_h": 2.7, "swoa_learning_time_h": 1.4}


def _params(workdir: Path):
    from pamtune.params import load_params
    path = workdir / "virtual_bench.toml"
    path.write_text(CONFIG)
    return load_params(str(path))


def one_run(optimizer: str, seed: int, budget: int, k_rescore: int, workdir: Path,
            progress: Path | None = None) -> dict:
    """Tune once; return the run's record (learning time, score, counts)."""
    from pamtune import optim
    from pamtune.bench.client import OfflineBenchEvaluator

    params = _params(workdir)
    names = list(BOUNDS)
    lo = np.array([BOUNDS[n][0] for n in names])
    hi = np.array([BOUNDS[n][1] for n in names])
    ev = OfflineBenchEvaluator(params, "iae", names, seed=1000 + seed)
    t_make = time.perf_counter()
    opt = optim.make(optimizer, np.c_[lo, hi].tolist(), seed=seed, noisy=True, budget=budget)
    compute = [time.perf_counter() - t_make]
    costs, status, faults = [], [], 0
    compute_cpu: list[float] = []
    X = opt.ask(1)
    compute[0] = time.perf_counter() - t_make
    wall0 = time.perf_counter()
    for i in range(budget):
        tid = f"{optimizer}-s{seed}:{i:06d}"
        try:
            res = ev.evaluate(X, [tid])
            c, st = float(res.costs[0]), int(res.status[0])
        except Exception as exc:  # a latched fault: the operator resets it (counted, reported)
            if getattr(exc, "code", None) != "fault":
                raise
            faults += 1
            ev.bench.reset_fault()
            res = ev.evaluate(X, [tid + "r"])
            c, st = float(res.costs[0]), int(res.status[0])
        costs.append(c)
        status.append(st)
        t0, c0 = time.perf_counter(), time.process_time()
        opt.tell(X, [c])
        if i + 1 < budget:
            X = opt.ask(1)
        compute.append(time.perf_counter() - t0)
        compute_cpu.append(time.process_time() - c0)
        if progress is not None and (i + 1) % 25 == 0:
            progress.write_text(json.dumps({"optimizer": optimizer, "seed": seed, "done": i + 1, "budget": budget,
                                            "experiment_s": float(sum(ev.experiment_s)), "reset_s": float(sum(ev.reset_s)),
                                            "compute_s": float(sum(compute)), "best_observed_iae": float(min(costs)),
                                            "compute_last25_s": float(np.mean(compute[-25:])),
                                            "compute_cpu_last25_s": float(np.mean(compute_cpu[-25:]))}))
    loop_wall = time.perf_counter() - wall0
    t0 = time.perf_counter()
    rec = {n: float(v) for n, v in zip(names, opt.recommend())}
    t_rec = time.perf_counter() - t0
    exp_s = np.array(ev.experiment_s[:budget + faults])
    reset_s = np.array(ev.reset_s[:budget + faults])
    comp = np.array(compute[1:budget + 1])  # compute after experiment i (tell + next ask)
    n = min(exp_s.size, comp.size)
    bench_s = float(np.sum(exp_s[:n] + np.maximum(reset_s[:n], comp[:n])) + compute[0] + t_rec)
    cpu = np.array(compute_cpu[:n])
    bench_cpu_s = float(np.sum(exp_s[:n] + np.maximum(reset_s[:n], cpu)) + compute[0] + t_rec)
    # score: K re-evaluations of the recommended gains on a fresh bench
    sc = OfflineBenchEvaluator(params, "iae", names, seed=50_000 + seed)
    Xr = np.array([[rec[n] for n in names]])
    scores = []
    for k in range(k_rescore):
        r = sc.evaluate(Xr, [f"score-{optimizer}-s{seed}-{k}"])
        scores.append(float(r.costs[0]))
        if sc.bench.server.state == "fault":
            sc.bench.reset_fault()
    scores_a = np.array(scores)
    ok = np.isfinite(scores_a)
    return {
        "optimizer": optimizer, "seed": seed, "budget": budget, "recommended": rec,
        "recommendation_rule": getattr(opt, "recommendation_rule", None),
        "score_iae_mean": float(scores_a[ok].mean()) if ok.all() else math.inf,
        "score_iae": scores, "k_rescore": k_rescore,
        "bench_time_s": bench_s, "bench_time_cpu_s": bench_cpu_s, "compute_cpu_per_eval_s": float(cpu.mean()), "experiment_s": float(exp_s.sum()), "reset_s": float(reset_s.sum()),
        "compute_s": float(comp.sum() + compute[0] + t_rec), "compute_not_hidden_s": float(np.maximum(comp[:n] - reset_s[:n], 0).sum()),
        "compute_per_eval_s": float(comp.mean()), "loop_wall_s": loop_wall,
        "aborted": int(np.sum(np.array(status) != 0)), "faults_reset": faults,
        "best_observed_iae": float(np.min(costs)),
        "abort_reasons": _count(ev), "machine": "shared, loaded 2-core machine (wall times of optimiser compute)",
    }


def _count(ev) -> dict:
    out: dict[str, int] = {}
    srv = ev.bench.server
    for r in srv.results.values():
        s = r.get("status", "")
        if s != "ok":
            out[s] = out.get(s, 0) + 1
    return out


def _ci(x: list[float]) -> tuple[float, float]:
    from scipy import stats
    a = np.asarray(x, float)
    if a.size < 2:
        return float(a.mean()), math.nan
    return float(a.mean()), float(stats.t.ppf(0.975, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size))


def summarise(out: Path) -> dict:
    """Table of all runs found under ``out``; prints Markdown and returns the dict."""
    runs = [json.loads(p.read_text()) for p in sorted(out.glob("run-*.json"))]
    by: dict[str, list[dict]] = {}
    for r in runs:
        by.setdefault(r["optimizer"], []).append(r)
    table = {}
    print("| optimizer | runs (seeds) | budget | learning time [h] (95 % CI), wall compute | same, CPU compute "
          "| compute/eval wall / CPU [s] | score IAE [m s] (95 % CI) | aborted trials/run |")
    print("|---|---|---|---|---|---|---|---|")
    for o, rs in sorted(by.items()):
        lt = _ci([r["bench_time_s"] / 3600 for r in rs])
        ltc = _ci([r.get("bench_time_cpu_s", math.nan) / 3600 for r in rs])
        cpu_pe = float(np.mean([r.get("compute_cpu_per_eval_s", math.nan) for r in rs]))
        fin = [r["score_iae_mean"] for r in rs if math.isfinite(r["score_iae_mean"])]
        sc = _ci(fin) if fin else (math.inf, math.nan)
        table[o] = {"n": len(rs), "seeds": [r["seed"] for r in rs], "learning_time_h": lt, "score_iae": sc,
                    "learning_time_cpu_h": ltc, "compute_cpu_per_eval_s": cpu_pe,
                    "n_score_finite": len(fin),
                    "compute_per_eval_s": float(np.mean([r["compute_per_eval_s"] for r in rs])),
                    "aborted_per_run": float(np.mean([r["aborted"] for r in rs]))}
        print(f"| {o} | {len(rs)} ({','.join(str(r['seed']) for r in rs)}) | {rs[0]['budget']} | "
              f"{lt[0]:.3f} ± {lt[1]:.3f} | {ltc[0]:.3f} ± {ltc[1]:.3f} | "
              f"{table[o]['compute_per_eval_s']:.3f} / {cpu_pe:.3f} | "
              f"{sc[0]:.5f} ± {sc[1]:.5f} ({len(fin)}/{len(rs)} finite) | {table[o]['aborted_per_run']:.1f} |")
    if "swoa" in table and "skopt" in table:
        s, b = table["swoa"], table["skopt"]
        red = 100 * (1 - s["learning_time_h"][0] / b["learning_time_h"][0])
        imp = 100 * (1 - s["score_iae"][0] / b["score_iae"][0])
        table["swoa_vs_bo"] = {"learning_time_reduction_pct": red, "iae_improvement_pct": imp, "thesis": THESIS}
        print(f"\nSWOA vs BO (skopt): learning time {red:+.1f} % shorter (thesis 48.15 %), "
              f"IAE {imp:+.1f} % better (thesis 8 %)")
    (out / "summary.json").write_text(json.dumps(table, indent=1))
    return table


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--optimizers", default="sa,skopt,swoa")
    ap.add_argument("--seeds", default="0-2", help="e.g. 0-4 or 0,3")
    ap.add_argument("--budget", type=int, default=500)
    ap.add_argument("--k", type=int, default=10, help="re-evaluations of the recommended gains")
    ap.add_argument("--out", default="reports/virtual_bench")
    ap.add_argument("--summarise", metavar="DIR", help="only summarise the runs in DIR")
    a = ap.parse_args(argv)
    import logging
    logging.getLogger("pamtune.bench").setLevel(logging.ERROR)  # aborted trials are counted, not logged
    if a.summarise:
        summarise(Path(a.summarise))
        return 0
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for o in a.optimizers.split(","):
            for s in _seeds(a.seeds):
                t0 = time.perf_counter()
                r = one_run(o, s, a.budget, a.k, Path(tmp), progress=out / f"progress-{o}-{s}.json")
                r["wall_s"] = time.perf_counter() - t0
                (out / f"run-{o}-{s}.json").write_text(json.dumps(r, indent=1))
                print(f"{o} seed {s}: bench time {r['bench_time_s'] / 3600:.3f} h, score IAE {r['score_iae_mean']:.5f}, "
                      f"aborted {r['aborted']}, compute/eval {r['compute_per_eval_s']:.3f} s, wall {r['wall_s']:.0f} s",
                      flush=True)
    summarise(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
