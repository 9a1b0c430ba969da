"""``pamtune fit dynamic RECORDING --config RIG.toml``: the real-rig path of ``fit dynamic``.

When ``--config`` is a rig description (a TOML file with a ``[recording]`` table, see
``docs/real_rigs.md``), ``pamtune fit dynamic`` reads the recording as the rig says, replays its
inputs through the rig model and estimates the rig's ``[unknowns]`` (or those named by ``--fit``),
with standard errors, correlations and a verdict per parameter; like every fit it exits 3, with the
reasons on stderr, when the result cannot be trusted (an unknown the recording does not identify,
a fitted signal above 10 % nrmse). Example::

    pamtune fit dynamic ../shared/data/real/static_threshold_hysteresis_step_0p10v_settle_time_600ms_p_voltage_bar.csv \\
        --config examples/real/dmsp10-regulator/rig.toml --part cycle:1 --out fitted.toml --plot fit.png
"""
from __future__ import annotations

import argparse

from ._common import print_json


def add_arguments(s: argparse.ArgumentParser) -> None:
    """Options only the rig path uses (added to ``pamtune fit dynamic``)."""
    s.add_argument("--part", metavar="SEL", help="rig recordings: rows to fit: all, cycle:N[,M], phase:fill|vent, rows:A:B")
    s.add_argument("--sample-period", type=float, metavar="S", help="rig recordings: settle time of a quasi-static "
                   "recording [s] (overrides the rig file's recording.sample_period_s)")


def run_rig(args: argparse.Namespace, default_fit: str) -> int:
    """Fit a rig description's unknowns to one recording."""
    import sys

    from ..errors import ConfigError
    from ..rigs.fit import fit_rig, plot_replay
    from ..rigs.recording import read_recording, with_sample_period
    from ..rigs.rig import load_rig
    from ..rigs.simulate import replay

    unused = {"--law": args.law, "--gains": args.gains, "--bound": args.bound or None, "--window": args.window,
              "--noise": args.noise, "--pressure-noise": args.pressure_noise, "--global": args.n_global,
              "--threads": args.threads, "--loop-noise-samples": args.loop_noise_samples or None,
              "--no-pressure": args.no_pressure or None}
    for flag, val in unused.items():
        if val is not None:
            raise ConfigError(flag, val, "not used with a rig description (--config RIG.toml): set bounds in its "
                              "[unknowns], the valve law in [valves], outputs in [plant]")
    if len(args.recording) != 1:
        raise ConfigError("recording", args.recording, "one recording per rig fit")
    rig = load_rig(args.config)
    names = None if args.fit == default_fit else [k.strip() for k in args.fit.split(",") if k.strip()]
    rec = read_recording(args.recording[0], with_sample_period(rig.recording, getattr(args, "sample_period", None)))
    progress = None if args.json or not sys.stderr.isatty() else (lambda m: print(m, file=sys.stderr))
    fit = fit_rig(rig, rec, part=getattr(args, "part", None), names=names, n_starts=args.starts, seed=args.seed,
                  progress=progress)
    out = fit.to_dict()
    out["config"] = str(args.config)
    if args.plot:
        mask = rec.select(getattr(args, "part", None))
        plot_replay(args.plot, fit.rig, rec, mask, replay(fit.rig, rec, mask).signals,
                    f"{rig.name}: fit on {rec.path} ({fit.part})")
        out["plot"] = str(args.plot)
    if args.out:
        out["out"] = fit.write_toml(args.out)
    from .fit import report_problems

    if args.json:
        print_json(out)
        return report_problems("fit dynamic", out["problems"])
    print(f"rig fit of {rig.name} on {rec.path} ({fit.part}): {fit.n_residuals} residuals, "
          f"{fit.n_simulations} replays, {fit.wall_s:.1f} s")
    for n in fit.notes:
        print(f"  note: {n}")
    print(f"  {'parameter':40s} {'value':>12s} {'std err':>10s} {'unit':>10s}  verdict")
    for k, v in fit.estimates.items():
        print(f"  {k:40s} {v:12.5g} {fit.stderr[k]:10.2g} {out['units'][k]:>10s}  {fit.verdicts[k]}")
    for s, e in fit.signals.items():
        print(f"  {s}: rmse {e['rmse']:.4g} {e['unit']}, nrmse {100 * e['nrmse']:.2f} %, max {e['max_abs']:.4g} {e['unit']}")
    if args.plot:
        print(f"  plot: {args.plot}")
    if args.out:
        print(f"  fitted rig: {out['out']}")
    return report_problems("fit dynamic", out["problems"])   # exit 3 when the fit cannot be trusted
