"""``pamtune design``: size a McKibben muscle from an application's requirements.

Example::

    pamtune design --force 200N@20% --pressure-max 6bar --stroke 25% --length-max 0.3m \\
        --diameter-max 30mm --mri-zone4 --plot chart.png --out muscle.toml

searches rest braid angle, rest diameter (and rest length for an absolute stroke; bladder wall
thickness and material with ``--model klute-hannaford``), picks braid/bladder/fitting materials
from the catalogue, ranks the designs that meet every requirement and, when none does, names
the requirement that binds.
"""
from __future__ import annotations

import argparse

from ._common import add_json_flag, print_json


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``design`` command."""
    p = subparsers.add_parser("design", help="size a muscle from force/stroke/pressure requirements",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--force", required=True, metavar="F@EPS",
                   help="required force at a contraction, at the maximum pressure, e.g. 200N@20%% (no @: at 0 %%)")
    p.add_argument("--pressure-max", required=True, help="maximum gauge pressure, e.g. 6bar")
    p.add_argument("--stroke", help="required contraction under the load, e.g. 25%% (fraction of rest length) "
                   "or 60mm (absolute)")
    p.add_argument("--load", help="load during the stroke (default: the --force value), e.g. 150N")
    p.add_argument("--length-max", required=True, help="longest rest length allowed, e.g. 0.3m")
    p.add_argument("--diameter-max", help="largest diameter allowed at free contraction, e.g. 30mm")
    p.add_argument("--mri-zone4", action="store_true",
                   help="MRI zone IV: reject conductive and ferromagnetic materials (thesis ch. 2)")
    p.add_argument("--model", default="gaylord", help="force model: gaylord (default) or klute-hannaford")
    p.add_argument("--braid", help="force a braid material (nylon, pet, aramid, fibreglass, carbon)")
    p.add_argument("--bladder", help="force a bladder material (latex, silicone)")
    p.add_argument("--fitting", help="force a fitting material (pom, peek, nylon, aluminium, brass, stainless-316, ...)")
    p.add_argument("--safety-factor", type=float, default=3.0, help="on the braid threads' strength (default 3)")
    p.add_argument("--rank", default="size", help="rank by size (default) or margin")
    p.add_argument("--top", type=int, default=5, help="number of designs listed (default 5)")
    p.add_argument("--plot", metavar="PNG", help="sizing chart of the best design (force vs contraction)")
    p.add_argument("--out", metavar="TOML", help="write the best design's [muscle] fragment as TOML")
    add_json_flag(p)
    p.set_defaults(func=run)


def parse_force_spec(text: str) -> tuple[float, float]:
    """``"200N@20%"`` -> (200.0, 0.2); ``"200N"`` -> (200.0, 0.0)."""
    from ..units import parse_quantity

    f, _, e = text.partition("@")
    return parse_quantity(f, "force", "--force"), (parse_quantity(e, "fraction", "--force") if e else 0.0)


def parse_stroke(text: str) -> tuple[float | None, float | None]:
    """``"25%"`` -> (0.25, None); ``"60mm"`` -> (None, 0.06)."""
    from ..errors import ConfigError
    from ..units import parse_quantity

    t = text.strip()
    if t.endswith("%"):
        return parse_quantity(t, "fraction", "--stroke"), None
    try:
        return None, parse_quantity(t, "length", "--stroke")
    except ConfigError:
        raise ConfigError("--stroke", text, "a contraction in % (25%) or a length (60mm)") from None


def run(args: argparse.Namespace) -> int:
    """Run ``pamtune design``."""
    from ..design import sizing
    from ..errors import ConfigError
    from ..units import parse_quantity

    force, eps = parse_force_spec(args.force)
    stroke, stroke_m = parse_stroke(args.stroke) if args.stroke else (None, None)
    if args.top < 1:
        raise ConfigError("--top", args.top, "an integer >= 1")
    req = sizing.Requirements(
        force_n=force, force_contraction=eps,
        pressure_max_pa=parse_quantity(args.pressure_max, "pressure", "--pressure-max"),
        length_max_m=parse_quantity(args.length_max, "length", "--length-max"),
        stroke=stroke, stroke_m=stroke_m,
        load_n=parse_quantity(args.load, "force", "--load") if args.load else None,
        diameter_max_m=parse_quantity(args.diameter_max, "length", "--diameter-max") if args.diameter_max else None,
        mri_zone4=args.mri_zone4, safety_factor=args.safety_factor)
    res = sizing.design(req, model=args.model, braid=args.braid, bladder=args.bladder,
                        fitting=args.fitting, top=args.top, rank=args.rank)
    out = res.to_dict()
    if res.feasible and args.plot:
        out["plot"] = str(sizing.plot_chart(res, args.plot))
    if res.feasible and args.out:
        out["out"] = str(sizing.write_design_toml(res, args.out))
    if args.json:
        print_json(out)
        return 0 if res.feasible else 1
    print(f"pamtune design ({res.model}): {res.n_candidates} candidates, {res.n_feasible} meet every requirement")
    for k, v in res.rejected_materials.items():
        print(f"  rejected for MRI zone IV: {k} - {v}")
    if not res.feasible:
        print("  nothing fits:")
        for b in res.binding:
            print(f"    - {b}")
        return 1
    print(f"  {'#':>2} {'l0 mm':>6} {'D0 mm':>6} {'th0 deg':>7} {'env mm':>7} {'F@eps N':>8} {'margin':>7} "
          f"{'stroke %':>8} {'SF':>5}  materials (braid/bladder/fitting)")
    for i, d in enumerate(res.designs):
        print(f"  {i + 1:>2} {1000 * d['rest_length_m']:6.1f} {1000 * d['rest_diameter_m']:6.1f} "
              f"{d['rest_braid_angle_deg']:7.1f} {1000 * d['envelope_diameter_m']:7.1f} "
              f"{d['force_at_contraction_n']:8.1f} {100 * d['force_margin']:6.1f}% "
              f"{100 * d['stroke_under_load']:8.1f} {d['braid_safety_factor']:5.1f}  "
              f"{d['braid']}/{d['bladder']}/{d['fitting']}")
    m = res.designs[0]["muscle"]
    print("  [muscle] " + ", ".join(f"{k} = {v:.6g}" for k, v in m.items()))
    if "plot" in out:
        print(f"  chart: {out['plot']}")
    if "out" in out:
        print(f"  TOML: {out['out']}")
    return 0
