"""``pamtune params``: list, show and export parameter sets."""
from __future__ import annotations

import argparse

from ._common import add_json_flag, print_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("params", help="list, show or export parameter sets",
                       description="List the shipped parameter sets, show one with units and the reason "
                                   "for each default, or write one as a TOML config to start from.")
    ps = p.add_subparsers(dest="params_command", metavar="ACTION")
    a = ps.add_parser("list", help="names of the shipped parameter sets")
    add_json_flag(a)
    s = ps.add_parser("show", help="a parameter set with units, docs and reasons")
    s.add_argument("name", help="a shipped set name or a TOML config path")
    s.add_argument("--section", help="only this section (e.g. valve)")
    s.add_argument("--reasons", action="store_true", help="also print why each default was chosen")
    add_json_flag(s)
    w = ps.add_parser("write", help="write a parameter set as a complete TOML config")
    w.add_argument("name", help="a shipped set name or a TOML config path")
    w.add_argument("out", help="output .toml path")
    add_json_flag(w)
    p.set_defaults(func=run, _parser=p)


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError
    from ..params.spec import SECTIONS
    from ..plants import PlantParams, available_sets as plant_sets, load as load_params   # any plant's set

    action = args.params_command
    if action is None:
        args._parser.print_help()
        return 0
    if action == "list":
        names = list(plant_sets())   # the classic sets (data/params) and the plant sets (plants/sets)
        if args.json:
            print_json({"sets": [{"name": n, "description": load_params(n).extra.get("meta", {}).get("description", "")}
                                 for n in names]})
        else:
            for n in names:
                print(f"{n:20s} {load_params(n).extra.get('meta', {}).get('description', '')}")
        return 0
    from ._common import load_config
    p = load_config(args.name)
    if isinstance(p, PlantParams):
        SECTIONS = tuple(dict.fromkeys(f.section for f in p.plant.fields))
    if action == "write":
        from pathlib import Path
        from ..params.labels import extra_toml
        Path(args.out).write_text(p.to_toml() + extra_toml(p))
        if args.json:
            print_json({"written": args.out, "name": p.name})
        else:
            print(f"wrote {args.out}")
        return 0
    from ..params.labels import field_rows, labels_for
    rows = field_rows(p)
    if args.section:
        if args.section not in SECTIONS:
            raise ConfigError("--section", args.section, "one of " + ", ".join(SECTIONS))
        rows = [r for r in rows if r["key"].split(".")[0] == args.section]
    if args.json:
        print_json({"name": p.name, "source": p.source, "labels": labels_for(p).to_dict(), "fields": rows})
        return 0
    lab = labels_for(p)
    print(f"parameter set {p.name!r} ({p.source}): {lab.system}")
    print(f"output: {lab.output_label}; default tuning bounds {lab.bounds_text()}"
          + (f" ({lab.bounds_reason})" if lab.bounds_reason else ""))
    if isinstance(p, PlantParams):
        print(f"plant {p.plant.name!r}: {p.plant.description} (docs/plants.md)")
    else:
        from ..params.labels import output_range
        lo, hi = output_range(p)
        print(f"reachable set-points (muscle geometry): ({lo:.6g}, {hi:.6g}] {lab.unit}")
    section = None
    for r in rows:
        sec = r["key"].split(".")[0]
        if sec != section:
            section = sec
            print(f"\n[{sec}]")
        val = r["value"] if isinstance(r["value"], str) else f"{r['value']:.6g}"
        print(f"  {r['key'].split('.', 1)[1]:28s} {val:>14s} {r['unit']:12s} {r['doc']}")
        if args.reasons and r["reason"]:
            print(f"  {'':28s} {'':14s} {'':12s} why: {r['reason']}")
    return 0
