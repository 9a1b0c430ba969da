"""``pamtune plot``: draw a sweep's objective map (thesis fig. 41) with optimiser points on it."""
from __future__ import annotations

import argparse

from ._common import add_json_flag, print_json


def register(subparsers) -> None:
    """Add the ``plot`` sub-command."""
    p = subparsers.add_parser(
        "plot", help="heatmap of a sweep store, with the grid optimum and a study's points",
        description="Draw the objective over two axes of a sweep store (fig. 41 of the thesis), mark the grid "
                    "optimum (red circle) and overlay evaluated (grey) and recommended (black triangles) points. "
                    "A third swept axis becomes a grid of panels; fix further axes with --slice.",
        epilog="example: pamtune plot map.zarr --log --points trials.csv --recommended kp=812,ki=95 --out map.png")
    p.add_argument("store", help="Zarr store written by `pamtune sweep`")
    p.add_argument("--out", help="image file (default: the map's path with .png instead of .zarr)")
    p.add_argument("--slice", action="append", default=[], help="fix an axis: name=value (repeatable or comma list)")
    p.add_argument("--log", action="store_true", default=None,
                   help="logarithmic colour scale (default for integral objectives such as iae)")
    p.add_argument("--linear", dest="log", action="store_false", help="linear colour scale")
    p.add_argument("-x", help="axis on the horizontal direction (default: first swept axis)")
    p.add_argument("-y", help="axis on the vertical direction (default: second swept axis)")
    p.add_argument("--points", help="CSV of evaluated points with a header naming the axes (kp,ki[,...])")
    p.add_argument("--recommended", action="append", default=[],
                   help="a recommended point kp=..,ki=.. (repeatable)")
    p.add_argument("--study", help="study whose trials to overlay, as `pamtune tune --study` takes it: a SQLite "
                                    "file (runs.db) or an Optuna RDB URL")
    p.add_argument("--study-name", help="study name in --study")
    p.add_argument("--title", help="figure title")
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Draw the map; print the output path and the grid optimum."""
    from pathlib import Path

    import numpy as np

    from ..sweep.maps import load_study_points, open_map, parse_assignments, read_points_csv
    import sys
    m = open_map(args.store, warn=False)
    for note in m.notes:   # an unfinished sweep: say so, draw what there is
        print(f"pamtune plot: warning: {note}", file=sys.stderr)
    fixed: dict[str, float] = {}
    for s in args.slice:
        fixed.update(parse_assignments(s, "--slice"))
    if fixed:
        m = m.slice(**fixed)
    points: dict[str, np.ndarray] | None = None
    rec = [parse_assignments(r) for r in args.recommended]
    if args.points:
        points = read_points_csv(args.points)
    if args.study:
        spts, srec = load_study_points(args.study, args.study_name)
        points = spts if points is None else {k: np.concatenate([points.get(k, []), spts.get(k, [])])
                                              for k in set(points) & set(spts)}
        rec += srec
    x = args.x or (m.axes[0] if m.axes else None)
    y = args.y or next((a for a in m.axes if a != x), None)
    for label, pts in (("--points", points), ("--recommended", rec)):
        if pts and y is not None:
            have = set(pts) if isinstance(pts, dict) else set().union(*[set(r) for r in pts])
            miss = {x, y} - have
            if miss:
                from ..errors import ConfigError
                raise ConfigError(label, sorted(have), f"columns for the plotted axes {x} and {y}")
    out = args.out or str(Path(str(args.store).rstrip("/")).with_suffix("")) + ".png"
    m.plot(out, points=points, recommended=rec or None, log=args.log, x=args.x, y=args.y, title=args.title)
    d = {"out": out, **m.to_dict()}
    if args.json:
        print_json(d)
    else:
        opt = d["optimum"]
        print(f"wrote {out}: {m.objective} over {' x '.join(m.axes)}"
              + (", at " + ", ".join(f"{k}={v:g}" for k, v in m.constants.items()) if m.constants else ""))
        if opt:
            print("grid optimum: " + ", ".join(f"{k}={v:g}" for k, v in opt.items() if k != "index"))
    return 0
