"""The thesis's bench comparison (7.5) on the virtual bench: SA, BO (skopt, BoTorch), SWOA, the default.

Each run tunes kp, ki, kd of the mass bench (``thesis-table1``: muscle + mass on a spring, the
7.5 bench, capacitive position sensor) against IAE with ``BUDGET`` experiments, one at a time as
on hardware. Experiments run through :class:`pamtune.bench.client.OfflineBenchEvaluator`: the
bench server's own state machine, PID, safety checks and reset-until-at-rest logic on the same
:class:`~pamtune.bench.drivers.VirtualDriver` (plant, capacitive-sensor noise, run-to-run
variation of supply pressure, friction and reset state, PWM jitter) that ``pamtune bench serve
--driver virtual`` uses, driven in-process on a simulated clock (no sockets), so much faster than
real time.

**Learning time** of a run (what the same study would take on hardware)::

    sum_i  experiment_i + reset_i + compute_i             (sequential, ``learning_time_s``)
    sum_i  experiment_i + max(reset_i, compute_i)         (compute overlapped with the reset)

``experiment_i`` and ``reset_i`` are modelled as the real bench takes them: the plant seconds
the bench loop spent on the virtual bench's simulated clock (a 5 s experiment; the reset waits
until the load is at rest, at least 2 s: the thesis's 7 s per test, 5 s experiment + 2 s reset,
section 6.8.1.2). ``compute_i`` is *measured*: the optimiser's ``tell`` + next ``ask`` on this
machine (wall seconds; the CPU seconds of the same calls are recorded as well, the estimate for
a dedicated client computer), plus the first ``ask`` and the final ``recommend``.

**Score** of a run: its recommended gains (the optimiser's noise-robust recommendation) re-run
``K`` times on a fresh virtual bench (another seed: fresh noise and variation); the run's score is
the mean IAE. Seed s gives every optimiser the same learning bench seed and the same scoring
bench seed (paired). Reported per budget: mean and 95 % t CI over seeds of the learning time and
of the score, the median score, and the paired differences to BO (skopt).

Usage::

    nice .venv/bin/python benchmarks/bench_virtual_bench.py --quick          # smoke test, ~1 min
    nice .venv/bin/python benchmarks/bench_virtual_bench.py --optimizers default,sa,swoa \\
        --seeds 0-9 --budgets 100,200,500 --k 10 --workers 2 --out reports/vb
    nice .venv/bin/python benchmarks/bench_virtual_bench.py --optimizers skopt,botorch \\
        --seeds 0-4 --budgets 100,200 --out reports/vb             # the slow BO peers
    .venv/bin/python benchmarks/bench_virtual_bench.py --summarise reports/vb [--json]

One JSON per (optimizer, budget, seed) in OUT; finished runs are skipped (resume by re-running).
``default`` stands for ``pamtune.optim.DEFAULT`` (the record names the algorithm it was).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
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
          "bo_learning_time_h": 2.7, "swoa_learning_time_h": 1.4, "s_per_test": 7.0,
          "experiment_s": 5.0, "reset_s": 2.0}
#: Reference of the paired differences (the thesis's BO).
REFERENCE = "skopt"
QUICK = {"optimizers": "default,sa,swoa", "seeds": "0-1", "budgets": "30", "k": 3}


def _params(workdir: Path):
    from pamtune.params import load_params
    path = workdir / "virtual_bench.toml"
    path.write_text(CONFIG)
    return load_params(str(path))


def resolve(optimizer: str) -> str:
    """``default`` -> the name of :data:`pamtune.optim.DEFAULT`; other names unchanged."""
    from pamtune import optim
    return optim.DEFAULT if optimizer == "default" else optimizer


def one_run(optimizer: str, seed: int, budget: int, k_rescore: int, workdir: Path,
            progress: Path | None = None) -> dict:
    """Tune once on a fresh virtual bench; return the run's record (learning time, score, counts).

    Parameters
    ----------
    optimizer : str
        A registered name or ``default``.
    seed : int
        Optimiser seed; the learning bench is seeded ``1000 + seed``, the scoring bench
        ``50000 + seed`` (paired across optimisers).
    budget : int
        Experiments in the study.
    k_rescore : int
        Re-runs of the recommended gains on the scoring bench.
    workdir : Path
        Folder for the parameter file.
    progress : Path, optional
        JSON progress file, rewritten every 25 experiments.
    """
    from pamtune import optim
    from pamtune.bench.client import OfflineBenchEvaluator
    from pamtune.optim.suites import split_variant

    algo = resolve(optimizer)
    name, opts = split_variant(algo)    # development variants: NAME:opt=value/opt=value
    params = _params(workdir)
    names = list(BOUNDS)
    lo = np.array([BOUNDS[n][0] for n in names])
    hi = np.array([BOUNDS[n][1] for n in names])
    ev = OfflineBenchEvaluator(params, "iae", names, seed=1000 + seed)
    t_make, c_make = time.perf_counter(), time.process_time()
    opt = optim.make(name, np.c_[lo, hi].tolist(), seed=seed, noisy=True, budget=budget, **opts)
    X = opt.ask(1)
    compute0, compute0_cpu = time.perf_counter() - t_make, time.process_time() - c_make
    costs, status, faults = [], [], 0
    compute: list[float] = []
    compute_cpu: list[float] = []
    wall0 = time.perf_counter()
    for i in range(budget):
        tid = f"{algo}-b{budget}-s{seed}:{i:06d}"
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
            progress.write_text(json.dumps({"optimizer": algo, "seed": seed, "done": i + 1, "budget": budget,
                                            "experiment_s": float(sum(ev.experiment_s)), "reset_s": float(sum(ev.reset_s)),
                                            "compute_s": float(sum(compute)),
                                            "compute_last25_s": float(np.mean(compute[-25:])),
                                            "compute_cpu_last25_s": float(np.mean(compute_cpu[-25:]))}))
    loop_wall = time.perf_counter() - wall0
    t0, c0 = time.perf_counter(), time.process_time()
    rec = {n: float(v) for n, v in zip(names, opt.recommend())}
    t_rec, c_rec = time.perf_counter() - t0, time.process_time() - c0
    exp_s = np.array(ev.experiment_s)
    reset_s = np.array(ev.reset_s)
    comp = np.array(compute)
    cpu = np.array(compute_cpu)
    n = min(exp_s.size, comp.size)          # retried experiments after a fault: counted, no compute
    extra = float(exp_s[n:].sum() + reset_s[n:].sum())
    seq_s = float(exp_s.sum() + reset_s.sum() + comp.sum() + compute0 + t_rec)
    seq_cpu_s = float(exp_s.sum() + reset_s.sum() + cpu.sum() + compute0_cpu + c_rec)
    ovl_s = float(np.sum(exp_s[:n] + np.maximum(reset_s[:n], comp[:n])) + extra + compute0 + t_rec)
    # score: K re-runs of the recommended gains on a fresh bench
    sc = OfflineBenchEvaluator(params, "iae", names, seed=50_000 + seed)
    Xr = np.array([[rec[n] for n in names]])
    scores = []
    for k in range(k_rescore):
        r = sc.evaluate(Xr, [f"score-{algo}-b{budget}-s{seed}-{k}"])
        scores.append(float(r.costs[0]))
        if sc.bench.server.state == "fault":
            sc.bench.reset_fault()
    scores_a = np.array(scores)
    ok = np.isfinite(scores_a)
    return {
        "optimizer": optimizer, "algorithm": algo, "seed": seed, "budget": budget, "recommended": rec,
        "recommendation_rule": getattr(opt, "recommendation_rule", None),
        "score_iae_mean": float(scores_a[ok].mean()) if ok.all() else math.inf,
        "score_iae": scores, "k_rescore": k_rescore,
        "learning_time_s": seq_s, "learning_time_cpu_s": seq_cpu_s, "learning_time_overlapped_s": ovl_s,
        "experiment_s": float(exp_s.sum()), "reset_s": float(reset_s.sum()),
        "compute_s": float(comp.sum() + compute0 + t_rec), "compute_cpu_s": float(cpu.sum() + compute0_cpu + c_rec),
        "compute_per_eval_s": float(comp.mean()), "compute_cpu_per_eval_s": float(cpu.mean()),
        "compute_last10pct_per_eval_s": float(comp[-max(1, budget // 10):].mean()),
        "recommend_s": t_rec, "loop_wall_s": loop_wall,
        "aborted": int(np.sum(np.array(status) != 0)), "faults_reset": faults,
        "best_observed_iae": float(np.min(costs)),
        "abort_reasons": _count(ev), "load_avg": os.getloadavg()[0],
        "machine": "AMD EPYC, 2 vCPU, AVX2+FMA, shared by 6 agents (compute times are upper bounds)",
    }


def _count(ev) -> dict:
    out: dict[str, int] = {}
    srv = ev.bench.server
    for r in srv.results.values():
        s = r.get("status", "")
        if s != "ok":
            out[s] = out.get(s, 0) + 1
    return out


def _ci(x) -> tuple[float, float]:
    """Mean and 95 % t half-width (nan for fewer than 2 values)."""
    from scipy import stats
    a = np.asarray(x, float)
    if a.size == 0:
        return math.nan, math.nan
    if a.size < 2:
        return float(a.mean()), math.nan
    return float(a.mean()), float(stats.t.ppf(0.975, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size))


def summarise(out: Path, reference: str = REFERENCE, quiet: bool = False) -> dict:
    """Tables of all runs found under ``out`` (one per budget); prints Markdown, returns the dict."""
    runs = [json.loads(p.read_text()) for p in sorted(out.glob("run-*.json"))]
    table: dict = {"reference": reference, "thesis": THESIS, "budgets": {}}
    lines: list[str] = []
    for budget in sorted({r["budget"] for r in runs}):
        by: dict[str, dict[int, dict]] = {}
        for r in runs:
            if r["budget"] == budget:
                by.setdefault(r["algorithm"], {})[r["seed"]] = r
        ref = by.get(reference, {})
        lines += [f"\n### Budget {budget}\n",
                  "| optimizer | seeds | learning time [h] mean [95 % CI] | overlapped [h] | compute/eval wall / CPU [s] "
                  f"| score IAE [m·s] mean [95 % CI] | median | Δ score vs {reference}, paired [95 % CI] "
                  f"| Δ learning time vs {reference} [h] | aborted/run |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        rows = {}
        for o, rs in sorted(by.items(), key=lambda kv: _ci([r["score_iae_mean"] for r in kv[1].values()])[0]):
            seeds = sorted(rs)
            lt = _ci([rs[s]["learning_time_s"] / 3600 for s in seeds])
            lo = _ci([rs[s]["learning_time_overlapped_s"] / 3600 for s in seeds])
            sc = _ci([rs[s]["score_iae_mean"] for s in seeds])
            med = float(np.median([rs[s]["score_iae_mean"] for s in seeds]))
            both = [s for s in seeds if s in ref]
            dsc = _ci([rs[s]["score_iae_mean"] - ref[s]["score_iae_mean"] for s in both]) if both and o != reference else (math.nan, math.nan)
            dlt = _ci([(rs[s]["learning_time_s"] - ref[s]["learning_time_s"]) / 3600 for s in both]) if both and o != reference else (math.nan, math.nan)
            cpe = float(np.mean([rs[s]["compute_per_eval_s"] for s in seeds]))
            cpc = float(np.mean([rs[s]["compute_cpu_per_eval_s"] for s in seeds]))
            ab = float(np.mean([rs[s]["aborted"] for s in seeds]))
            rows[o] = {"seeds": seeds, "learning_time_h": lt, "learning_time_overlapped_h": lo, "score_iae": sc,
                       "score_median": med, "delta_score_vs_ref": dsc, "delta_learning_time_h_vs_ref": dlt,
                       "paired_seeds": both, "compute_per_eval_s": cpe, "compute_cpu_per_eval_s": cpc,
                       "aborted_per_run": ab}
            def f(m, nd):
                return f"{m[0]:.{nd}f} [{m[0] - m[1]:.{nd}f}, {m[0] + m[1]:.{nd}f}]" if math.isfinite(m[1]) else (
                    f"{m[0]:.{nd}f}" if math.isfinite(m[0]) else "—")
            lines.append(f"| {o} | {len(seeds)} | {f(lt, 3)} | {lo[0]:.3f} | {cpe:.4f} / {cpc:.4f} | {f(sc, 5)} | {med:.5f} | "
                         f"{f(dsc, 5)} ({len(both)}) | {f(dlt, 3)} | {ab:.1f} |")
        table["budgets"][str(budget)] = rows
    text = "\n".join(lines)
    if not quiet:
        print(text)
    (out / "summary.json").write_text(json.dumps(table, indent=1))
    (out / "table.md").write_text(text + "\n")
    return table


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        elif part.strip():
            out.append(int(part))
    return out


def _job(args: tuple) -> dict:
    o, s, b, k, out = args
    import logging
    logging.getLogger("pamtune.bench").setLevel(logging.ERROR)  # aborted trials are counted, not logged
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        r = one_run(o, s, b, k, Path(tmp), progress=Path(out) / f"progress-{o}-{b}-{s}.json")
        r["wall_s"] = time.perf_counter() - t0
    (Path(out) / f"run-{r['algorithm']}-{b}-{s}.json").write_text(json.dumps(r, indent=1))
    return r


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--optimizers", default="default,sa,skopt,botorch,swoa",
                    help="comma list; 'default' = pamtune.optim.DEFAULT")
    ap.add_argument("--seeds", default="0-9", help="e.g. 0-9 or 0,3,5-7")
    ap.add_argument("--budgets", default="100,200,500")
    ap.add_argument("--k", type=int, default=10, help="re-runs of the recommended gains (>= 10 for the report)")
    ap.add_argument("--workers", type=int, default=1, help="parallel runs (processes)")
    ap.add_argument("--out", default="reports/virtual_bench")
    ap.add_argument("--quick", action="store_true", help="smoke test: " + json.dumps(QUICK))
    ap.add_argument("--summarise", metavar="DIR", help="only summarise the runs in DIR")
    ap.add_argument("--reference", default=REFERENCE, help="paired differences against this algorithm")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON")
    a = ap.parse_args(argv)
    if a.summarise:
        t = summarise(Path(a.summarise), a.reference, quiet=a.json)
        if a.json:
            print(json.dumps(t, indent=1))
        return 0
    if a.quick:
        a.optimizers, a.seeds, a.budgets, a.k = QUICK["optimizers"], QUICK["seeds"], QUICK["budgets"], QUICK["k"]
    try:
        budgets = [int(b) for b in a.budgets.split(",")]
        seeds = _seeds(a.seeds)
    except ValueError:
        print("error: --budgets and --seeds take integers (e.g. 100,200 and 0-9)", file=sys.stderr)
        return 2
    if a.k < 1 or a.workers < 1 or not budgets or min(budgets) < 1:
        print("error: --k, --workers and the budgets must be >= 1", file=sys.stderr)
        return 2
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    todo = []
    for o in a.optimizers.split(","):
        algo = resolve(o)
        for b in budgets:
            for s in seeds:
                if not (out / f"run-{algo}-{b}-{s}.json").exists():
                    todo.append((o, s, b, a.k, str(out)))
    print(f"{len(todo)} runs to do in {out} ({a.workers} workers)", file=sys.stderr, flush=True)
    done = 0
    try:
        with ProcessPoolExecutor(max_workers=a.workers) as pool:
            futs = [pool.submit(_job, t) for t in todo]
            for fu in as_completed(futs):
                r = fu.result()
                done += 1
                print(f"[{done}/{len(todo)}] {r['algorithm']} b{r['budget']} s{r['seed']}: learning time "
                      f"{r['learning_time_s'] / 3600:.3f} h, score IAE {r['score_iae_mean']:.5f}, "
                      f"compute/eval {r['compute_per_eval_s']:.3f} s, wall {r['wall_s']:.0f} s",
                      file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        print("interrupted: finished runs are kept; re-run the same command to resume", file=sys.stderr)
        return 130
    t = summarise(out, a.reference, quiet=a.json)
    if a.json:
        print(json.dumps(t, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
