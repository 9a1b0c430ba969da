"""``pamtune fit dynamic``: identify valve, damping and load parameters from recorded step
responses, with the batched simulator in the loop (see :mod:`pamtune.ident.dynamic`).

Example::

    pamtune fit dynamic examples/fit_dynamic/steps.csv --config examples/fit_dynamic/config.toml \\
        --fit valve.sonic_conductance_m3_per_s_pa,valve.critical_pressure_ratio,muscle.damping_n_s_per_m \\
        --window 0.15 --out fitted.toml --plot fit.png
"""
from __future__ import annotations

import argparse

from ._common import add_json_flag, print_json

DEFAULT_FIT = "valve.sonic_conductance_m3_per_s_pa,valve.critical_pressure_ratio,muscle.damping_n_s_per_m"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``dynamic`` sub-command to ``pamtune fit``."""
    s = sub.add_parser("dynamic", help="fit valve/damping/load parameters to recorded step responses",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("recording", nargs="+", help="CSV recording(s): time_s, setpoint, position "
                   "[, pressure_gauge_pa, u, experiment]; '# key = value' metadata lines")
    s.add_argument("--config", default="thesis-table1", help="parameter set or TOML config (default thesis-table1)")
    s.add_argument("--fit", default=DEFAULT_FIT, help=f"comma list of fields to identify (default {DEFAULT_FIT})")
    s.add_argument("--law", choices=("iso6358", "empirical"), help="valve flow law (default: the config's)")
    s.add_argument("--gains", metavar="KP,KI,KD", help="PID gains of the recording (default: CSV metadata, "
                   "then the config's [controller])")
    s.add_argument("--bound", action="append", default=[], metavar="NAME=LO:HI", help="search bounds (SI)")
    s.add_argument("--window", type=float, metavar="S", help="fit only up to S seconds after each step "
                   "(skips a final limit cycle; default: the whole record)")
    s.add_argument("--noise", type=float, metavar="STD", help="position noise RMS (default: metadata or estimate)")
    s.add_argument("--pressure-noise", type=float, metavar="PA", help="pressure noise RMS [Pa]")
    s.add_argument("--no-pressure", action="store_true", help="ignore a pressure column")
    s.add_argument("--loop-noise-samples", type=int, default=0, metavar="K",
                   help="re-simulate with the sensor noise in the loop: K realisations averaged, residuals weighted "
                   "by their spread (default 0: ideal sensor)")
    s.add_argument("--global", dest="n_global", type=int, metavar="N", help="global Latin-hypercube candidates")
    s.add_argument("--starts", type=int, default=3, help="local starts (default 3)")
    s.add_argument("--seed", type=int, default=0, help="seed of the global stage")
    s.add_argument("--threads", type=int, help="simulator threads (default: all cores)")
    s.add_argument("--out", metavar="TOML", help="write the fitted parameter set")
    s.add_argument("--plot", metavar="PNG", help="plot measured vs fitted responses")
    from .fit_rig import add_arguments as _rig_arguments   # --config RIG.toml: real rigs (issue 13)

    _rig_arguments(s)
    add_json_flag(s)
    s.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pamtune fit dynamic``."""
    from ..rigs.rig import is_rig_file

    if is_rig_file(args.config):   # a rig description: the real-rig path (pamtune.cli.fit_rig)
        from .fit_rig import run_rig

        return run_rig(args, DEFAULT_FIT)
    import sys

    from ..errors import ConfigError
    from ..ident import dynamic as dyn
    from ..params import load_params

    params = load_params(args.config)
    keys = [k.strip() for k in args.fit.split(",") if k.strip()]
    gains = None
    if args.gains:
        parts = args.gains.split(",")
        try:
            vals = [float(v) for v in parts]
        except ValueError:
            raise ConfigError("--gains", args.gains, "three numbers KP,KI,KD") from None
        if len(vals) != 3:
            raise ConfigError("--gains", args.gains, "three numbers KP,KI,KD")
        gains = dict(zip(("kp", "ki", "kd"), vals))
    bounds = {}
    for item in args.bound:
        if "=" not in item or ":" not in item.split("=", 1)[1]:
            raise ConfigError("--bound", item, "NAME=LO:HI")
        k, v = item.split("=", 1)
        a, b = v.split(":", 1)
        try:
            bounds[k.strip()] = (float(a), float(b))
        except ValueError:
            raise ConfigError(f"--bound {k}", v, "LO:HI numbers in SI units") from None
    for k in bounds:
        if k not in keys:
            raise ConfigError("--bound", k, "a field listed in --fit")
    if args.starts < 1:
        raise ConfigError("--starts", args.starts, "an integer >= 1")
    recs = [dyn.load_recording(r, unit=params.measurement_unit) for r in args.recording]
    from ..ident.verdict import check_recordings, dynamic_problems
    check_recordings(recs)  # before the work: a recording without a step identifies nothing
    progress = None if args.json or not sys.stderr.isatty() else (lambda m: print(m, file=sys.stderr))
    fit = dyn.fit_dynamic(recs, params, keys, law=args.law, seed=args.seed, gains=gains, bounds=bounds,
                          noise_std=args.noise, pressure_noise_std=args.pressure_noise,
                          use_pressure=not args.no_pressure, window_s=args.window,
                          loop_noise_samples=args.loop_noise_samples, n_global=args.n_global,
                          n_starts=args.starts, threads=args.threads, progress=progress)
    out = fit.to_dict()
    out["problems"] = dynamic_problems(fit)
    out["trusted"] = not out["problems"]
    out["recordings"] = list(args.recording)
    out["config"] = str(args.config)
    if args.plot:
        fit.plot(args.plot)
        out["plot"] = str(args.plot)
    if args.out:
        # a fit that cannot be trusted says so in the file too ([fit.verdict]): a later reader sees it
        out["out"] = str(fit.write_toml(args.out, source=",".join(args.recording), problems=out["problems"]))
    from .fit import report_problems
    if args.json:
        print_json(out)
        return report_problems("fit dynamic", out["problems"])
    unit = params.measurement_unit
    print(f"dynamic fit ({fit.law}) of {', '.join(args.recording)}: {len(fit._problem.experiments)} experiment(s), "
          f"{fit.n_residuals} residuals, {fit.n_simulations} simulations in {fit.n_calls} batches, {fit.wall_s:.1f} s")
    print(f"  {'parameter':38s} {'value':>12s} {'std err':>10s} {'initial':>12s}")
    for k, v in fit.estimates.items():
        tag = "  (at bound)" if k in fit.at_bound else ""
        print(f"  {k:38s} {v:12.5g} {fit.stderr[k]:10.2g} {fit.initial[k]:12.5g}{tag}")
    print(f"  rms position error {fit.rms['position']:.4g} {unit} = {fit.rms_pct['all']:.2f} % of the mean step"
          + (f"; pressure {fit.rms['pressure_pa']:.4g} Pa" if "pressure_pa" in fit.rms else "")
          + f"; reduced chi2 {fit.reduced_chi2:.3g} (noise {fit.sigma['position']:.3g} {unit}, {fit.sigma['position_source']})")
    if args.plot:
        print(f"  plot: {args.plot}")
    if args.out:
        print(f"  parameters: {out['out']}")
    return report_problems("fit dynamic", out["problems"])
