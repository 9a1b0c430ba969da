"""COCO bbob-noisy (f101-f130) benchmark of pamtune's optimisers and the peers (issue 14).

Regret = noise-free f at each algorithm's OWN recommendation minus f_opt (never the minimum
observed value); median and mean log10 regret with 95 % bootstrap CIs over (problem, seed) units
(paired: every algorithm sees the same noise stream for the same seed), win counts per problem,
ECDF plots and ask+tell / recommend compute.  Budgets are multiples of the dimension.  Develop
on some instances/dimensions/seeds and report on others; say which in the report.

Examples::

    # development set (defaults were chosen on it)
    OPENBLAS_NUM_THREADS=1 nice .venv/bin/python benchmarks/bench_bbob_noisy.py \
        --algorithms random,swoa,cma,ng-tbpsa --instances 1-3 --dims 2,3,5 --seeds 0 \
        --budgets 20,100 --workers 2 --out /tmp/bbob_dev
    # held-out report
    ... --instances 4,5 --dims 4,6 --seeds 100,101 --out benchmarks/results/bbob_noisy/heldout

A peer whose library is not installed is listed as "not installed" in the table, not dropped.
The same runs are available as ``pamtune benchmark noisy --suite bbob-noisy``.
"""
from __future__ import annotations

import argparse
import sys

from pamtune.errors import ConfigError
from pamtune.optim import suites


def build_parser(p: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """Arguments of the benchmark (shared with ``pamtune benchmark noisy --suite bbob-noisy``)."""
    p = p or argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algorithms", default="random,swoa,cma,ng-tbpsa,ng-ngopt,optuna-tpe")
    p.add_argument("--functions", default="101-130", help="COCO function numbers, e.g. 101-130")
    p.add_argument("--instances", default="1", help="COCO instances, e.g. 1-3")
    p.add_argument("--dims", default="2", help="dimensions, e.g. 2,3,5")
    p.add_argument("--budgets", default="20,100", help="budgets as multiples of d (20,100)")
    p.add_argument("--seeds", default="0", help="seeds, e.g. 0-4 (paired across algorithms)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--reference", default=None, help="algorithm for the paired Δ column")
    p.add_argument("--slow", action="append", default=[],
                   help="ALG=FUNCS: run an expensive algorithm on these functions only (repeatable)")
    p.add_argument("--out", default=None, help="directory: runs.jsonl journal, results.json, table.md, PNGs")
    p.add_argument("--summarise-only", action="store_true", help="summarise OUT/runs.jsonl, run nothing")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return suites.run_from_args(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
