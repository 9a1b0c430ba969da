"""``pamtune schedule``: a gain-scheduling table over the muscle's range, and its report."""
from __future__ import annotations

import argparse
import os
import sys

from ._common import add_json_flag, print_json


def register(subparsers) -> None:
    """Add the ``schedule`` sub-command."""
    p = subparsers.add_parser(
        "schedule", help="tune a gain-scheduling table (steps between operating points) and compare it",
        description="Tune PID gains for each step between operating points (contraction and extension) with any "
                    "pamtune optimiser, write the table (CSV, TOML) and a report (Markdown, PNG) comparing the "
                    "scheduled gains with the best single gain set on steps across the range, including steps "
                    "not in the table.",
        epilog="example: pamtune schedule thesis-table1 --setpoints 0.005,0.01,0.015,0.02,0.025,0.03 "
               "--optimizer swoa --budget 300 --objective iae --bounds kp=0:5000,ki=0:4000,kd=0:20 --out table")
    p.add_argument("config", help="parameter-set name or TOML config (its [schedule] table gives defaults)")
    p.add_argument("--setpoints", help="operating points (outputs, comma separated), e.g. 0.005,0.01,0.02")
    p.add_argument("--pairs", choices=["all", "adjacent"], help="steps: every ordered pair (default) or adjacent "
                                                                 "pairs in both directions")
    p.add_argument("--optimizer", help="optimiser name (default swoa; see `pamtune benchmark` / pamtune.optim)")
    p.add_argument("--budget", type=int, help="evaluations per step (default 300)")
    p.add_argument("--objective", help="objective (default iae)")
    p.add_argument("--bounds", help="gain box kp=lo:hi,ki=lo:hi,kd=lo:hi (default the thesis's 0:5000,0:4000,0:20)")
    p.add_argument("--batch", type=int, help="points per optimiser per round (default 10)")
    p.add_argument("--seed", type=int, help="seed (default 0)")
    p.add_argument("--duration", type=float, help="override scenario.duration_s [s]")
    p.add_argument("--eval-points", help="operating points for the comparison (default: table points + midpoints)")
    p.add_argument("--no-joint", action="store_true", help="do not tune the single best gain set (no comparison)")
    p.add_argument("--out", default="reports/schedule",
                   help="output directory for the table and report (default reports/schedule)")
    add_json_flag(p)
    p.set_defaults(func=run)


def _floats(text, field):
    from ..errors import ConfigError
    if isinstance(text, (list, tuple)):
        return [float(v) for v in text]
    try:
        return [float(s) for s in str(text).split(",") if s.strip()]
    except ValueError:
        raise ConfigError(field, text, "numbers separated by commas") from None


def run(args: argparse.Namespace) -> int:
    """Tune, write the table and the report."""
    from ..errors import ConfigError
    from ..params import load_params
    from ..sweep.schedule import compare_schedule, tune_schedule, write_report, write_table
    params = load_params(args.config)
    if args.duration is not None:
        params = params.replace({"scenario.duration_s": args.duration})
    tab = dict(params.extra.get("schedule", {}) or {})
    known = {"setpoints", "pairs", "optimizer", "budget", "objective", "bounds", "batch", "seed", "eval_points",
             "options", "noisy"}
    for k in tab:
        if k not in known:
            raise ConfigError(f"schedule.{k}", tab[k], "keys of [schedule]: " + ", ".join(sorted(known)), params.source)

    def pick(v, k, d=None):
        return v if v is not None else tab.get(k, d)
    sp = pick(args.setpoints, "setpoints")
    if sp is None:
        raise ConfigError("--setpoints", None, "operating points, e.g. --setpoints 0.005,0.01,0.02")
    from ..params.labels import check_setpoint
    for v in _floats(sp, "--setpoints"):  # every operating point must be reachable
        check_setpoint(params, v, "--setpoints")
    ev = pick(args.eval_points, "eval_points")
    for v in (_floats(ev, "--eval-points") if ev is not None else []):
        check_setpoint(params, v, "--eval-points")
    progress = not args.json and sys.stderr.isatty() or bool(os.environ.get("PAMTUNE_PROGRESS"))
    res = tune_schedule(params, _floats(sp, "--setpoints"), pairs=pick(args.pairs, "pairs", "all"),
                        optimizer=pick(args.optimizer, "optimizer", "swoa"), budget=pick(args.budget, "budget", 300),
                        objective=pick(args.objective, "objective", "iae"), bounds=pick(args.bounds, "bounds"),
                        seed=pick(args.seed, "seed", 0), batch=pick(args.batch, "batch", 10), joint=not args.no_joint,
                        noisy=bool(tab.get("noisy", False)), options=tab.get("options"), progress=progress)
    files = write_table(res, args.out)
    out: dict = {"out": args.out, "files": files, "rows": len(res.steps), "pairs": res.pairs,
                 "optimizer": res.optimizer, "budget": res.budget, "objective": res.objective,
                 "wall_s": res.wall_s, "simulations": res.simulations, "load_average": list(os.getloadavg()),
                 "table": res.table().rows()}
    if not args.no_joint:
        cmp = compare_schedule(params, res, _floats(ev, "--eval-points") if ev is not None else None)
        files.update(write_report(params, res, cmp, args.out))
        out["single_gains"] = [float(v) for v in res.single_gains]
        out["summary"] = cmp["summary"]
        out["eval_steps"] = cmp["n_steps"]
    if args.json:
        print_json(out)
    else:
        print(f"{len(res.steps)} steps ({res.pairs} pairs) tuned with {res.optimizer}, {res.budget} evaluations each, "
              f"in {res.wall_s:.1f} s; table: {files['csv']}, {files['toml']}")
        if "summary" in out:
            for n, s in out["summary"].items():
                extra = f", wins vs single {s['wins_vs_single']}/{out['eval_steps']}" if "wins_vs_single" in s else ""
                print(f"  {n:22s} mean {res.objective} {s['mean']:.4g}, worst {s['max']:.4g}{extra}")
            print(f"report: {files['report']}")
    return 0
