"""``pamtune benchmark``: benchmarks with their own sub-commands.

``pamtune benchmark noisy`` runs the thesis's noisy benchmark (Tables 4-5: J1, J2) for pamtune's
optimisers and the peer baselines, and reports the thesis's metric (minimum observed noisy value)
next to the honest one (noise-free regret at the recommended point, 95 % CI over paired seeds).

Adding a sub-benchmark: write ``_register_<name>(sub)`` that adds a parser with
``set_defaults(func=...)`` and list it in :data:`SUB_BENCHMARKS`.
"""
from __future__ import annotations

import argparse
from typing import Any, Callable

from ..errors import ConfigError
from ._common import add_json_flag, print_json


def _int_list(text: str, field: str) -> list[int]:
    try:
        vals = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ConfigError(field, text, "comma-separated integers >= 1") from None
    if not vals or any(v < 1 for v in vals):
        raise ConfigError(field, text, "comma-separated integers >= 1")
    return vals


def run_noisy(args: argparse.Namespace) -> int:
    """Run ``pamtune benchmark noisy``."""
    import os
    import sys

    from ..io import write_json
    from ..optim.benchmark import load_journal, markdown_table, plot_regret, run_benchmark, summarise

    if args.suite == "bbob-noisy":  # COCO f101-f130 (pamtune.optim.suites, area: optimisers)
        from ..optim.suites import run_from_args

        return run_from_args(argparse.Namespace(
            algorithms=args.algorithms or "random,swoa,ncma,cma,ng-tbpsa,ng-ngopt,optuna-tpe",
            functions=args.functions, instances=args.instances, dims=args.dims,
            budgets=args.budgets or "20,100", workers=args.workers, reference=args.reference,
            seeds=f"{args.seed_start}-{args.seed_start + (args.seeds or 1) - 1}", slow=[],
            out=args.out, summarise_only=args.summarise_only, json=args.json))
    args.budgets = args.budgets or "100,500"

    if args.algorithms:
        algs = [a.strip() for a in args.algorithms.split(",") if a.strip()]
    else:
        algs = default_algorithms(args.full)
    if args.seeds is None:
        args.seeds = FULL_SEEDS if args.full else QUICK_SEEDS
    budgets = _int_list(args.budgets, "--budgets")
    problems = [p.strip() for p in args.problems.split(",") if p.strip()]
    if args.seeds < 1:
        raise ConfigError("--seeds", args.seeds, "an integer >= 1")
    if args.slow_seeds < 1:
        raise ConfigError("--slow-seeds", args.slow_seeds, "an integer >= 1")
    if args.workers < 1:
        raise ConfigError("--workers", args.workers, "an integer >= 1")
    if args.out:
        os.makedirs(args.out, exist_ok=True)
    # a bar on a terminal; without one (a log, a pipe, CI) or with --json, lines with the ETA on stderr
    if args.no_progress:
        progress: bool | str = False
    elif args.progress or (sys.stderr.isatty() and not args.json):
        progress = "bar"
    else:
        progress = "log"
    if args.summarise_only:
        if not args.out:
            raise ConfigError("--summarise-only", True, "together with --out DIR holding runs.jsonl")
        res = load_journal(os.path.join(args.out, "runs.jsonl"), algs, budgets, problems,
                           range(args.seed_start, args.seed_start + args.seeds))
    else:
        res = run_benchmark(algs, budgets, args.seeds, problems=problems, slow_seeds=args.slow_seeds,
                            workers=args.workers, progress=progress, batch=args.batch,
                            seed_start=args.seed_start,
                            journal=os.path.join(args.out, "runs.jsonl") if args.out else None)
    rows = summarise(res, reference=args.reference)
    table = markdown_table(rows, reference=args.reference)
    res["config"]["protocol"] = "full" if args.full else "quick"
    out: dict[str, Any] = {"config": res["config"], "true_minima": res["true_minima"],
                           "summary": rows}
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        write_json({**out, "runs": res["runs"]}, os.path.join(args.out, "results.json"), indent=1)
        with open(os.path.join(args.out, "table.md"), "w") as fh:
            fh.write(table + "\n")
        out["plots"] = plot_regret(rows, args.out)
        out["out"] = args.out
    if args.json:
        print_json(out)
    else:
        tm = res["true_minima"]
        print("true minima (dense optimisation): " + ", ".join(
            f"{k}* = {v['f']:.4f} (thesis {v['thesis_f']})" for k, v in tm.items()))
        print(table)
        if args.out:
            print(f"wrote {args.out}/results.json, table.md and {len(out['plots'])} plot(s)")
    return 0


def default_algorithms(full: bool = False) -> list[str]:
    """The algorithms ``pamtune benchmark noisy`` runs without ``--algorithms``: every available
    one with ``--full``; otherwise every one but the slow Bayesian-optimisation peers
    (:data:`pamtune.optim.benchmark.SLOW_ALGORITHMS`)."""
    from ..optim import available
    from ..optim.benchmark import SLOW_ALGORITHMS
    return [a for a in available() if (a not in ("optuna-gp", "botorch") or _has_torch())
            and (full or a not in SLOW_ALGORITHMS)]


def _has_torch() -> bool:
    import importlib.util

    return importlib.util.find_spec("torch") is not None


#: Seeds of the default (quick) protocol and of ``--full`` (the thesis's 20 repetitions).
QUICK_SEEDS, FULL_SEEDS = 10, 20

_NOISY_EPILOG = """\
protocols (measured on the 2-core development machine, AMD EPYC, AVX2):
  default  every fast optimiser (no Bayesian optimisation), J1 and J2, budgets 100 and 500,
           10 seeds: with the 13 of the measurement 520 runs, 205 CPU-seconds: about 3.5 min on
           an idle core, 14.5 min with 2 cores shared at load 10; fast runs first, progress and
           ETA on stderr
  --full   the thesis's Tables 4-5 protocol: every optimiser with 20 seeds, plus the Bayesian
           peers (skopt, optuna-gp, botorch, smac) on 3 seeds: about 1 100 runs, many hours (one skopt run
           of 100 evaluations alone: 171 CPU-s, 8 min at load 7); resumable with --out DIR

examples:
  pamtune benchmark noisy --out reports/noisy            # the quick protocol
  pamtune benchmark noisy --full --workers 2 --out reports/noisy-full
  pamtune benchmark noisy --algorithms swoa,random --budgets 100 --seeds 5
"""


def _register_noisy(sub: Any) -> None:
    p = sub.add_parser("noisy", help="thesis Tables 4-5: J1/J2 with Gaussian noise, honest regret (minutes; "
                       "--full: hours)",
                       description="Run the noisy J1/J2 benchmark (thesis eq. 7.8-7.9, box [-5, 5]) "
                       "and report the minimum observed noisy value (thesis metric) and the "
                       "noise-free regret at each algorithm's recommended point (95 % CI).",
                       epilog=_NOISY_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--full", action="store_true",
                   help="the thesis's full protocol: also the slow Bayesian-optimisation peers, "
                   f"{FULL_SEEDS} seeds (hours); default: the quick protocol (minutes)")
    p.add_argument("--algorithms", default=None,
                   help="comma-separated names (default: every fast one; with --full every available one)")
    p.add_argument("--suite", default="thesis", choices=["thesis", "bbob-noisy"],
                   help="thesis: J1/J2 (default); bbob-noisy: COCO f101-f130, regret at the "
                   "recommendation, bootstrap CIs, wins, ECDF (pamtune.optim.suites)")
    p.add_argument("--functions", default="101-130", help="bbob-noisy: function numbers (101-130)")
    p.add_argument("--instances", default="1", help="bbob-noisy: COCO instances, e.g. 1-3")
    p.add_argument("--dims", default="2", help="bbob-noisy: dimensions, e.g. 2,3,5")
    p.add_argument("--budgets", default=None, help="comma-separated evaluation budgets (default "
                   "100,500); with --suite bbob-noisy multiples of d (default 20,100)")
    p.add_argument("--seeds", type=int, default=None,
                   help=f"paired seeds per algorithm (default {QUICK_SEEDS}; {FULL_SEEDS} with --full)")
    p.add_argument("--seed-start", type=int, default=0,
                   help="first seed (default 0); report on seeds not used for development")
    p.add_argument("--slow-seeds", type=int, default=3,
                   help="seeds for the slow Bayesian-optimisation peers (default 3)")
    p.add_argument("--problems", default="J1,J2", help="comma-separated: J1, J2")
    p.add_argument("--batch", type=int, default=1, help="points per ask (default 1)")
    p.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    p.add_argument("--reference", default="swoa", help="algorithm for the paired Δ column")
    p.add_argument("--out", default=None, help="directory for runs.jsonl (resumable journal), results.json, "
                   "table.md, PNG plots")
    p.add_argument("--summarise-only", action="store_true",
                   help="run nothing: summarise the runs already in OUT/runs.jsonl (those matching "
                   "--algorithms/--budgets/--problems/--seed-start/--seeds)")
    p.add_argument("--progress", action="store_true", help="force the progress bar (default: a bar on a "
                   "terminal, lines with the time left on stderr otherwise)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar or progress lines")
    add_json_flag(p)
    p.set_defaults(func=run_noisy)


#: Sub-benchmarks: name -> registrar(sub_subparsers).
SUB_BENCHMARKS: dict[str, Callable[[Any], None]] = {"noisy": _register_noisy}


def register(subparsers: Any) -> None:
    """Add ``benchmark`` and its sub-benchmarks to the ``pamtune`` parser."""
    p = subparsers.add_parser("benchmark", help="benchmarks (noisy optimisers, ...)",
                              description="Benchmarks; each has its own sub-command.")
    sub = p.add_subparsers(dest="benchmark", metavar="BENCHMARK")
    for reg in SUB_BENCHMARKS.values():
        reg(sub)
    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])
