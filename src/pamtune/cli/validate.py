"""``pamtune validate FITTED.toml RECORDING``: replay a recording that was not fitted through a
fitted rig and score the prediction.

Per output signal: RMSE, ``nrmse`` (RMSE / measured range), the largest error and the unit (SI);
for staircases the hysteresis loop width predicted vs measured at 2, 3 and 4 bar and the error of
each branch; for transients the 10-90 % times, initial rates and final values per phase. The rig's
``[per_recording]`` parameters (at most two) are re-estimated on this recording first and named in
the output (``--no-reestimate``: keep them as fitted). Example::

    pamtune validate fitted.toml ../shared/data/real/static_threshold_hysteresis_step_0p10v_settle_time_600ms_p_voltage_bar.csv \\
        --part cycle:2,4 --json
"""
from __future__ import annotations

import argparse
import math

from ._common import add_json_flag, print_json


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``validate`` command."""
    s = sub.add_parser("validate", help="score a fitted rig on a recording it was not fitted on",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("fitted", help="fitted rig TOML (pamtune fit dynamic ... --config RIG.toml --out FITTED.toml)")
    s.add_argument("recording", help="recording in the rig's format")
    s.add_argument("--part", metavar="SEL", help="rows to score: all, cycle:N[,M], phase:fill|vent, rows:A:B")
    s.add_argument("--sample-period", type=float, metavar="S", help="settle time of a quasi-static recording [s] when it "
                   "differs from the rig file's recording.sample_period_s (e.g. a staircase with 1000 ms settles)")
    s.add_argument("--no-reestimate", action="store_true", help="keep the per-recording parameters as fitted")
    s.add_argument("--plot", metavar="PNG", help="plot measured vs predicted")
    add_json_flag(s)
    s.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pamtune validate``."""
    from ..errors import ConfigError
    from ..rigs.fit import plot_replay, validate_rig
    from ..rigs.recording import read_recording, with_sample_period
    from ..rigs.rig import is_rig_file, load_rig

    if not is_rig_file(args.fitted):
        raise ConfigError("FITTED", args.fitted, "a fitted rig TOML file (with a [recording] table)")
    rig = load_rig(args.fitted)
    rec = read_recording(args.recording, with_sample_period(rig.recording, args.sample_period))
    res = validate_rig(rig, rec, part=args.part, reestimate=not args.no_reestimate)
    pred, mask = res.pop("_pred"), res.pop("_mask")
    res["fitted"] = str(args.fitted)
    res["fitted_on"] = {k: rig.fitted.get(k) for k in ("recording", "part")} if rig.fitted else None
    if args.plot:
        plot_replay(args.plot, rig, rec, mask, pred, f"{rig.name}: validation on {rec.path} ({res['part']})")
        res["plot"] = str(args.plot)
    if args.json:
        print_json(res)
        return 0
    print(f"validation of {rig.name} ({args.fitted}) on {rec.path} ({res['part']})")
    for n in res["notes"]:
        print(f"  note: {n}")
    for k, v in res["reestimated"].items():
        print(f"  re-estimated on this recording: {k} = {v['value']:.5g} {v['unit']} (fitted {v['fitted_value']:.5g}; {v['verdict']})")
    if res["fixed"]:
        print(f"  fixed as fitted: {', '.join(res['fixed'])}")
    for s, e in res["signals"].items():
        print(f"  {s:9s} rmse {e['rmse']:.4g} {e['unit']}  nrmse {100 * e['nrmse']:.2f} %  max {e['max_abs']:.4g} {e['unit']}"
              f"  (the fit's own uncertainty: {e['prediction_std_rms']:.3g} {e['unit']} rms)")
    for k, v in res["not_known_from_fit"].items():
        eff = ", ".join(f"{s} {x:.3g} {res['signals'][s]['unit']}" for s, x in v["rms_change_if_off"].items())
        print(f"  not known from the fitted recording: {k} = {v['value']:.4g} (kept); off by {v['off_by']} it "
              f"changes this prediction by {eff} rms")
    for c, lv in res.get("loops", {}).items():
        txt = ", ".join(f"{k} {1e3 * v['predicted_m']:.2f} vs {1e3 * v['measured_m']:.2f} mm" for k, v in lv.items()
                        if not math.isnan(v["measured_m"]))
        br = res["branches"][c]
        print(f"  {c}: loop width predicted vs measured {txt}; nrmse up {100 * br['up']['nrmse']:.2f} %, "
              f"down {100 * br['down']['nrmse']:.2f} %")
    for ph, d in res.get("transients", {}).items():
        for s, f in d.items():
            m, p = f["measured"], f["predicted"]
            print(f"  {ph} {s}: 10-90 % {p['rise_10_90_s']:.3f} vs {m['rise_10_90_s']:.3f} s, initial rate "
                  f"{p['initial_rate_per_s']:.4g} vs {m['initial_rate_per_s']:.4g} {f['unit']}/s, final "
                  f"{p['final']:.4g} vs {m['final']:.4g} {f['unit']} (predicted vs measured)")
    if args.plot:
        print(f"  plot: {args.plot}")
    return 0
