"""``pamtune fit``: identify model parameters from measurements.

``pamtune fit static DATA.csv --model NAME`` fits a static force model to a measured
(pressure, length, force) map; ``--train-pressures`` / ``--train-lengths`` fit on a subset and
score the rest as held-out data.

A fit that cannot be trusted (fewer rows than parameters, unidentified parameters, unphysical
values; for ``fit dynamic`` also a recording without a step or a model that does not fit) is
reported on stderr and exits with status 3; its results are still printed and written.
"""
from __future__ import annotations

import argparse

from ._common import add_json_flag, print_json


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``fit`` command and its ``static`` (and ``dynamic``) sub-commands."""
    p = subparsers.add_parser("fit", help="identify model parameters from measured data",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="fit_kind", metavar="KIND")
    p.set_defaults(func=_no_kind, _fit_parser=p)

    s = sub.add_parser("static", help="fit a static force model to a force map",
                       description="Fit a static force model T(p, l) to a CSV force map with columns "
                       "gauge_pressure_pa, muscle_length_m, force_n (other units by suffix: _bar, _kpa, "
                       "_mm, _kn...). Rows with force 0 are slack: the model is penalised only if it "
                       "predicts tension there.")
    s.add_argument("data", help="CSV force map")
    s.add_argument("--model", default="elastic",
                   help="static force model (gaylord, tondu-lopez, klute-hannaford, elastic; default elastic)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--train-pressures", metavar="SEL",
                   help="pressures to fit on, the rest held out: comma list of levels ('1.1bar,2.5bar'), "
                   "ranges ('0..3.75bar') or 'every-other[:1]'")
    g.add_argument("--train-lengths", metavar="SEL", help="lengths to fit on (same syntax, e.g. '0.25m..0.3m')")
    s.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE", help="hold a parameter (SI)")
    s.add_argument("--free", action="append", default=[], metavar="NAME",
                   help="also fit a parameter that is fixed by default (e.g. rest_length_m of tondu-lopez)")
    s.add_argument("--bound", action="append", default=[], metavar="NAME=LO:HI", help="tighter bounds (SI)")
    s.add_argument("--starts", type=int, default=8, help="number of least-squares starts (default 8)")
    s.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    s.add_argument("--plot", metavar="PNG", help="plot measured vs model force (per pressure)")
    s.add_argument("--out", metavar="TOML", help="write the fitted parameters as TOML")
    add_json_flag(s)
    s.set_defaults(func=run)

    from .fit_dynamic import register as register_dynamic

    register_dynamic(sub)


def _no_kind(args: argparse.Namespace) -> int:
    args._fit_parser.print_help()
    return 0


def _float(text: str, field: str) -> float:
    from ..errors import ConfigError

    try:
        return float(text)
    except ValueError:
        raise ConfigError(field, text, "a number in SI units") from None


def run(args: argparse.Namespace) -> int:
    """Run ``pamtune fit static``."""
    from ..errors import ConfigError
    from ..ident import static_fit as sf
    from ..models.force_models import check_param_names, model_class, parse_param_assignments

    cls = model_class(args.model)
    data = sf.load_force_map(args.data)
    if args.train_pressures:
        train = sf.parse_selection(args.train_pressures, data, "pressure")
    elif args.train_lengths:
        train = sf.parse_selection(args.train_lengths, data, "length")
    else:
        train = None
    fixed = {k: _float(v, f"--fix {k}") for k, v in parse_param_assignments(args.fix, "--fix").items()}
    check_param_names(args.model, fixed, "--fix")
    check_param_names(args.model, args.free, "--free")
    bounds = {}
    for k, v in parse_param_assignments(args.bound, "--bound").items():
        if ":" not in v:
            raise ConfigError(f"--bound {k}", v, "LO:HI")
        a, b = v.split(":", 1)
        bounds[k] = (_float(a, f"--bound {k}"), _float(b, f"--bound {k}"))
    check_param_names(args.model, bounds, "--bound")
    if args.starts < 1:
        raise ConfigError("--starts", args.starts, "an integer >= 1")
    fit = sf.fit_static(args.model, data, train, fixed=fixed, free=args.free, bounds=bounds,
                        n_starts=args.starts, seed=args.seed)
    out = fit.to_dict()
    out["data"] = str(args.data)
    out["max_force_n"] = data.max_force_n
    out["n_train_rows"] = int(fit.train["n"])
    out["n_test_rows"] = int(fit.test.get("n", 0))
    if args.plot:
        out["plot"] = str(sf.plot_fit(fit.model, data, train, args.plot))
    if args.out:
        out["out"] = str(sf.write_params_toml(fit, args.out, source=str(args.data)))
    if args.json:
        print_json(out)
        return report_problems("fit static", fit.problems)
    print(f"model {fit.model.name} ({cls.summary}) on {args.data}: {out['n_train_rows']} training rows, "
          f"{out['n_test_rows']} held out; errors in % of max measured force {data.max_force_n:.1f} N")
    print(f"  {'parameter':28s} {'value':>14s} {'std err':>12s}")
    for k, v in fit.model.params.items():
        se = fit.stderr.get(k)
        tag = "" if k in fit.free else "  (fixed)"
        if k in fit.at_bound:
            tag = "  (at bound)"
        print(f"  {k:28s} {v:14.6g} {('' if se is None else f'{se:12.3g}'):>12s}{tag}")
    for name, m in (("train", fit.train), ("held-out", fit.test)):
        if m:
            print(f"  {name:9s} max {m['max_pct']:6.2f} %  rms {m['rms_pct']:6.2f} %  "
                  f"(max {m['max_abs_n']:.1f} N, {m['n']} rows, {m['slack_rows']} slack, "
                  f"largest tension predicted on a slack row {m['slack_violation_max_n']:.1f} N)")
    if args.plot:
        print(f"  plot: {out['plot']}")
    if args.out:
        print(f"  parameters: {out['out']}")
    return report_problems("fit static", fit.problems)


#: Exit status of a fit that ran but whose result cannot be trusted (2 is a usage/config error).
UNTRUSTED_EXIT = 3


def report_problems(command: str, problems: list[str]) -> int:
    """Print why a fit cannot be trusted on stderr (one line each); return the exit status."""
    import sys

    for msg in problems:
        print(f"pamtune {command}: result not trusted: {msg}", file=sys.stderr)
    return UNTRUSTED_EXIT if problems else 0
