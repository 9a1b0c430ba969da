"""``pamtune demo``: the main job (the thesis's Table 1 system end to end, under a minute)."""
from __future__ import annotations

import argparse

from ._common import add_json_flag, print_json


def register(sub: argparse._SubParsersAction) -> None:
    from ..report.demo import STEPS
    p = sub.add_parser("demo", help="run the main demo and write a report folder",
                       description="Simulate the thesis's Table 1 system with its published gains and a spread "
                                   "of alternatives, tune it with several optimisers, draw a coarse objective map, "
                                   "and write PNG figures plus README.md into a report folder.")
    p.add_argument("--out", default="reports/demo", help="report folder (default reports/demo)")
    p.add_argument("--config", default="thesis-table1", help="parameter set or TOML config")
    p.add_argument("--steps", default=",".join(STEPS), help="comma-separated steps among " + ", ".join(STEPS))
    p.add_argument("--budget", type=int, default=150, help="evaluations per optimiser in the tuning step")
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError
    from ..report.demo import run_demo

    if args.budget < 1:
        raise ConfigError("--budget", args.budget, "a positive number of evaluations")
    steps = tuple(s.strip() for s in args.steps.split(",") if s.strip())
    rep = run_demo(args.out, args.config, steps=steps, progress=not args.json,
                   tuning={"budget": args.budget})
    if args.json:
        print_json(rep.to_dict())
        return 0
    print(f"pamtune demo: report written to {rep.out_dir}/README.md ({rep.timings_s['total']:.1f} s)")
    for k, v in rep.files.items():
        print(f"  {k:22s} {rep.out_dir / v}")
    return 0
