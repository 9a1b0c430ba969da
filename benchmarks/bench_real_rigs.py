"""Real rigs (issue 13): cross-validation figures on the shared recordings, and a synthetic check.

Rig A (Festo DMSP-10-250 on a proportional regulator, staircase file): fit on cycle 1, validate on
cycles 2 and 4 (cycle 3 is a copy of cycle 2 and is dropped by the reader). Stroke predicted from
the measured pressure: nrmse overall and per branch, loop width at 2/3/4 bar; the same with a
hysteresis-free model (the baseline); pressure predicted from the command. Regulator: settling times
of the authors' fitted step responses (dead time + double exponential) against the measured ones.

Rig B (braided muscle on two PWM valves, AARL file): fit on the fill, validate on the vent: fill
pressure nrmse, vent initial dp/dt and 10-90 % time; what the fill cannot tell (the exhaust).

Synthetic: a staircase generated with hysteresis ON and fitted WITHOUT must show the misfit; a
transient generated with a slower exhaust than the rig assumes must show it in the vent.

    .venv/bin/python benchmarks/bench_real_rigs.py [--starts 2] [--json] [--quick]

Data: ``../shared/data/real`` relative to the repository (or ``PAMTUNE_REAL_DATA``).
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from pamtune.models.regulator import regulator_setpoint, settling_time_reading
from pamtune.rigs.fit import fit_rig, validate_rig
from pamtune.rigs.recording import read_recording
from pamtune.rigs.rig import load_rig
from pamtune.rigs.simulate import replay, replay_regulator

ROOT = Path(__file__).resolve().parents[1]
REAL = Path(os.environ.get("PAMTUNE_REAL_DATA", ROOT.parent / "shared" / "data" / "real"))
STAIR = REAL / "static_threshold_hysteresis_step_0p10v_settle_time_600ms_p_voltage_bar.csv"
SETTLE = REAL / "settling_time_10_cycl_ma_p_0.005V.csv"
AARL = REAL / "aarl_muscle_sensory_S001P001.TXT"
RIG_A = ROOT / "examples" / "real" / "dmsp10-regulator" / "rig.toml"
RIG_B = ROOT / "examples" / "real" / "aarl-pwm" / "rig.toml"


def _pct(a: float, b: float) -> float:
    return 100.0 * (a - b) / b


def rig_a(starts: int) -> dict:
    rig = load_rig(RIG_A)
    rec = read_recording(STAIR, rig.recording)
    out = {"notes": rec.notes}
    for label, r in (("hysteresis", rig), ("no hysteresis (baseline)", _no_hysteresis(rig))):
        t0 = time.perf_counter()
        f = fit_rig(r, rec, part="cycle:1", n_starts=starts)
        if label == "hysteresis":
            f_hyst = f
        res = {"fit_s": time.perf_counter() - t0, "estimates": f.estimates, "stderr": f.stderr,
               "verdicts": f.verdicts, "fit_nrmse": {k: v["nrmse"] for k, v in f.signals.items()}}
        for part in ("cycle:2", "cycle:4"):
            v = validate_rig(f.rig, rec, part=part)
            c = "cycle " + part.split(":")[1]
            res[c] = {"position_nrmse": v["signals"]["position"]["nrmse"],
                      "position_rmse_m": v["signals"]["position"]["rmse"],
                      "pressure_nrmse": v["signals"]["pressure"]["nrmse"],
                      "branches_nrmse": {b: x["nrmse"] for b, x in v["branches"][c].items()},
                      "loops_m": v["loops"][c]}
        out[label] = res
    out["regulator_settling"] = settling(f_hyst.rig)
    return out


def _no_hysteresis(rig):
    r = rig.with_values({})
    r.hysteresis = "none"
    r.unknowns = {k: b for k, b in rig.unknowns.items() if not k.startswith("hysteresis.")}
    return r


VP8_LSB_V = 5.0 / 1024.0   # the p[V] reading moves in steps of 0.0049 V (the staircase file's p[V] values)


def settling(rig) -> dict:
    """Settling times of the regulator model against the measured ones (file
    ``settling_time_10_cycl_ma_p_0.005V.csv``: alternating command steps 0.6 V <-> 8.28 V, LabVIEW at
    100 Hz; rows with u = 8.28 V are fills, u = 0.6 V vents; row 1 is a start-up timestamp).

    The model: the rig's regulator (static characteristic and dead band as fitted on the staircase,
    the authors' dead times and double exponentials up/down) driven by the *command* in volts; its
    gauge pressure seen as the Schmalz VP8 reading ``p[V] = (p[bar] + 1) / 0.9`` (the band is in
    sensor volts, not bar: 0.005 V = 0.0045 bar, one 0.0049 V step of the reading, 0.1 % of the
    5.2 V fill step). 0.6 V is at the regulator's dead band (fitted 0.58 V: target 0.01 bar, the
    vent ends at atmosphere); 8.28 V is below saturation (4.6 bar of 5.7).

    Criterion (re-examined in the session of the second pass, decided from the data description
    before any model was changed): the band is stated as an *absolute* 0.005 V on the 10-sample
    moving average of the reading (about one 0.0049 V step of the VP8 reading: the gauge's
    resolution, 0.1 % of the step); a 2 % / 5 % band (0.10 / 0.26 V) is not what the file says.
    What it is compared with: the file is an online log -- its row 1 is a raw LabVIEW tick count
    (1155817387 ms), which only a program that subtracts the time of the last event from the time
    its detector fired writes, and the steps alternate as soon as one settles -- so the detector
    could not know the final value. Chosen: the online stationarity reading ``rate`` of
    :func:`pamtune.models.regulator.settling_time_reading` (the moving average moves by at most
    0.005 V from one sample to the next, armed once it has moved by more). The offline standard
    reading (``final``: stays within 0.005 V of the final value; the first pass's choice) and
    ``deviation`` (a sample within 0.005 V of its moving average) are reported as alternatives.
    Each is computed on the smooth model reading and on the reading quantised to 0.0049 V steps.
    The model holds each command 10 s (the final value is the steady state).
    """
    raw = np.genfromtxt(SETTLE, delimiter=",", skip_header=1)[1:]        # row 1 is a timestamp
    fills, vents = raw[raw[:, 0] > 5, 1] / 1e3, raw[raw[:, 0] < 5, 1] / 1e3
    meas = {"fill": float(np.mean(fills)), "vent": float(np.mean(vents))}
    spread = {"fill": [float(fills.min()), float(fills.max()), float(np.std(fills, ddof=1)), int(fills.size)],
              "vent": [float(vents.min()), float(vents.max()), float(np.std(vents, ddof=1)), int(vents.size)]}
    dt, hold = 0.01, 10.0
    t = np.arange(0.0, 3 * hold, dt)
    u = np.where((t >= hold) & (t < 2 * hold), 8.28, 0.6)
    g = rig.get
    p0 = float(regulator_setpoint(0.6, g("regulator.dead_band_v"), g("regulator.gain_pa_per_v"), g("regulator.p_max_pa")))
    p = replay_regulator(rig, t, u, p0, staircase=False, period=None, dt=1e-3)
    smooth = (p / 1e5 + 1.0) / 0.9
    out = {"measured_s": meas, "measured_min_max_sd_n": spread,
           "reading_V": {"at 0.6 V": float(smooth[int(hold / dt) - 1]), "at 8.28 V": float(smooth[int(2 * hold / dt) - 1])}}
    crits = (("chosen: moving average moves <= 0.005 V per sample (online)", "rate"),
             ("alternative: moving average stays within 0.005 V of its final value (offline)", "final"),
             ("alternative: sample within 0.005 V of its 10-sample moving average (online)", "deviation"))
    for reading, v in (("smooth", smooth), ("quantised 0.0049 V", np.round(smooth / VP8_LSB_V) * VP8_LSB_V)):
        for name, rule in crits:
            res = {}
            for phase, k0 in (("fill", int(hold / dt)), ("vent", int(2 * hold / dt))):
                k1 = k0 + int(hold / dt)
                ts = settling_time_reading(t[k0:k1] - t[k0], v[k0:k1], rule, 10, 0.005)
                res[phase] = {"predicted_s": ts, "error_pct": _pct(ts, meas[phase])}
            out[f"{name} [{reading}]"] = res
        if reading == "smooth":   # how far the model's reading still is from its final value when the rig had settled
            ma = np.convolve(v, np.ones(10) / 10, mode="full")[:len(v)]
            out["model reading minus final at the measured settling time [V]"] = {
                ph: float(ma[k0 + int(round(meas[ph] / dt))] - ma[k0 + int(hold / dt) - 1])
                for ph, k0 in (("fill", int(hold / dt)), ("vent", int(2 * hold / dt)))}
    out["static_8.28V_bar"] = float(regulator_setpoint(8.28, g("regulator.dead_band_v"), g("regulator.gain_pa_per_v"),
                                                       g("regulator.p_max_pa"))) / 1e5
    return out


def settling_only() -> dict:
    """The settling section alone: the regulator's static characteristic fitted on cycle 1 (a few
    seconds), then :func:`settling`."""
    rig = load_rig(RIG_A)
    rec = read_recording(STAIR, rig.recording)
    f = fit_rig(rig, rec, part="cycle:1", names=["regulator.dead_band_v", "regulator.gain_pa_per_v", "regulator.p_max_pa"],
                n_starts=1)
    return {"static characteristic (cycle 1)": f.estimates, **settling(f.rig)}


EXHAUST = ("valves.exhaust_conductance_ratio", "valves.exhaust_max_flow_kg_per_s", "valves.exhaust_flow_exponent",
           "valves.exhaust_dead_time_s", "valves.exhaust_back_pressure_pa")


def _iso_exhaust(rig, back_pressure: bool):
    """The rig with an ISO 6358 exhaust (the fill valve's law and b, conductance ratio fitted)."""
    r = rig.with_values({"valves.exhaust_conductance_ratio": 1.0})
    r.exhaust_law = "iso6358"
    drop = ("valves.exhaust_max_flow_kg_per_s",) + (() if back_pressure else ("valves.exhaust_back_pressure_pa",))
    r.unknowns = {k: b for k, b in rig.unknowns.items() if k not in drop}
    r.unknowns["valves.exhaust_conductance_ratio"] = (0.05, 20.0)
    return r


def _vent_figures(v: dict) -> dict:
    vp = v["transients"]["vent"]["pressure"]
    return {"vent_initial_dpdt_pa_per_s": {"predicted": vp["predicted"]["initial_rate_per_s"],
                                           "measured": vp["measured"]["initial_rate_per_s"],
                                           "error_pct": _pct(vp["predicted"]["initial_rate_per_s"],
                                                             vp["measured"]["initial_rate_per_s"])},
            "vent_10_90_s": {"predicted": vp["predicted"]["rise_10_90_s"], "measured": vp["measured"]["rise_10_90_s"],
                             "error_pct": _pct(vp["predicted"]["rise_10_90_s"], vp["measured"]["rise_10_90_s"])},
            "vent_final_pa": {"predicted": vp["predicted"]["final"], "measured": vp["measured"]["final"]}}


def rig_b(starts: int) -> dict:
    """Rig B in two stages, each on the part of the recording that shows it: the fill valve, supply,
    load and spring on the fill; the exhaust (conductance ratio, dead time, back pressure) on the
    vent. Reported: the vent *predicted* from the fill alone (the exhaust at the rig file's start
    values), the vent and the whole trace with the exhaust fitted on the vent, and the exhaust fitted
    on the vent's first half predicting its second half (the only out-of-sample check of the
    exhaust's structure in the shared file)."""
    rig = load_rig(RIG_B)
    rec = read_recording(AARL, rig.recording)
    out = {}
    variants = [("fill iso6358 + rising creep, exhaust empirical exponent 1 + back pressure (the rig file)", rig)]
    fexp = rig.with_values({})
    fexp.unknowns = {**rig.unknowns, "valves.exhaust_flow_exponent": (0.3, 3.0)}
    variants.append(("exhaust empirical, exponent fitted", fexp))
    variants.append(("exhaust iso6358 + back pressure", _iso_exhaust(rig, True)))
    variants.append(("exhaust iso6358 to the atmosphere", _iso_exhaust(rig, False)))
    emp = rig.with_values({"valves.fill_max_flow_kg_per_s": 2e-4, "valves.flow_exponent": 1.0})
    emp.valve_law = "empirical"
    emp.unknowns = {k: b for k, b in rig.unknowns.items()
                    if k not in ("valves.fill_conductance_m3_per_s_pa", "valves.critical_pressure_ratio")}
    emp.unknowns.update({"valves.fill_max_flow_kg_per_s": (1e-6, 1e-1), "valves.flow_exponent": (0.3, 3.0)})
    variants.append(("fill empirical too (structure comparison)", emp))
    nc = rig.with_values({"creep.up_fraction": 0.0, "creep.down_fraction": 0.0})
    nc.unknowns = {k: b for k, b in rig.unknowns.items() if not k.startswith("creep.")}
    variants.append(("no creep (structure comparison)", nc))
    vent = rec.select("phase:vent")
    iv = np.nonzero(vent)[0]
    half = iv[0] + len(iv) // 2
    for label, r in variants:
        t0 = time.perf_counter()
        ex = [k for k in EXHAUST if k in r.unknowns]
        # all the rig's unknowns on the fill: the exhaust has no effect there, keeps its neutral start
        # values and an infinite standard error, so that the vent predicted from the fill says so
        f = fit_rig(r, rec, part="phase:fill", n_starts=starts)
        v0 = validate_rig(f.rig, rec, part="phase:vent")
        fv = fit_rig(f.rig, rec, part="phase:vent", names=ex, n_starts=starts)
        v = validate_rig(fv.rig, rec, part="phase:vent", reestimate=False)
        va = validate_rig(fv.rig, rec, part="all", reestimate=False)
        fh = fit_rig(f.rig, rec, part=f"rows:{iv[0]}:{half}", names=ex, n_starts=starts)
        vh = validate_rig(fh.rig, rec, part=f"rows:{half}:{iv[-1] + 1}", reestimate=False)
        res = {"fit_s": time.perf_counter() - t0, "estimates": {**f.estimates, **fv.estimates},
               "stderr": {**f.stderr, **fv.stderr}, "verdicts": {**f.verdicts, **fv.verdicts},
               "fill_nrmse": {k: x["nrmse"] for k, x in f.signals.items()},
               "vent predicted from the fill": {"nrmse": {k: x["nrmse"] for k, x in v0["signals"].items()},
                                                **_vent_figures(v0),
                                                "prediction_std_rms": {k: x["prediction_std_rms"]
                                                                       for k, x in v0["signals"].items()},
                                                "not_known_from_fit": v0["not_known_from_fit"]},
               "vent_nrmse": {k: x["nrmse"] for k, x in v["signals"].items()},
               **_vent_figures(v),
               "whole_trace_nrmse": {k: x["nrmse"] for k, x in va["signals"].items()},
               "exhaust from the vent's first half": {"estimates": fh.estimates,
                                                      "second_half_nrmse": {k: x["nrmse"] for k, x in vh["signals"].items()}},
               "reestimated_on_vent": v0["reestimated"]}
        out[label] = res
    # what the fill cannot know: the exhaust freed on the fill
    fr = rig.with_values(out[variants[0][0]]["estimates"])
    ex = [k for k in EXHAUST if k in rig.unknowns]
    fr = fr.with_values({k: rig.get(k) for k in ex})
    f = fit_rig(fr, rec, part="phase:fill", names=ex + ["valves.supply_pressure_pa"], n_starts=1)
    out["exhaust from the fill"] = {k: {"verdict": f.verdicts[k], "stderr": f.stderr[k]} for k in ex}
    return out


def synthetic(starts: int) -> dict:
    out = {}
    rig = load_rig(RIG_A)
    rec = read_recording(STAIR, rig.recording)
    truth = rig.with_values({"load.force_n": 200.0, "muscle.braid_angle_deg": 15.5, "muscle.beta_per_pa": 3.6e-7,
                             "muscle.bladder_force_n": 140.0, "muscle.bladder_length_m": 0.0066,
                             "muscle.bladder_stiffness_n_per_m": 5000.0, "hysteresis.radius_pa": 3.0e4,
                             "hysteresis.spread": 0.9})
    truth.outputs = ["position"]
    rng = np.random.default_rng(13)
    rec.signals["position"] = replay(truth, rec).signals["position"] + rng.normal(0, 0.1e-3, len(rec))
    for label, r in (("fitted with hysteresis (right structure)", truth), ("fitted WITHOUT hysteresis", _no_hysteresis(truth))):
        r = r.with_values({})
        r.outputs = ["position"]
        r.unknowns = {k: b for k, b in r.unknowns.items() if not k.startswith("regulator.")}
        f = fit_rig(r, rec, part="cycle:1", n_starts=starts)
        v = validate_rig(f.rig, rec, part="cycle:2,4")
        out[label] = {"fit_nrmse": f.signals["position"]["nrmse"], "validation_nrmse": v["signals"]["position"]["nrmse"],
                      "loop_3bar_m": {c: v["loops"][c]["3bar"] for c in v["loops"]}}
    # rig B: the vent of a rig whose exhaust passes half the flow the rig file assumes
    rb = load_rig(RIG_B)
    recb = read_recording(AARL, rb.recording)
    tb = rb.with_values({"load.force_n": 8.0, "load.stiffness_n_per_m": 900.0, "valves.supply_pressure_pa": 3.1e5,
                         "valves.fill_conductance_m3_per_s_pa": 2.5e-10, "valves.critical_pressure_ratio": 0.3,
                         "valves.dead_time_s": 0.06,
                         "valves.exhaust_max_flow_kg_per_s": 0.5 * rb.get("valves.exhaust_max_flow_kg_per_s")})
    sim = replay(tb, recb).signals
    recb.signals["pressure"], recb.signals["position"] = sim["pressure"], sim["position"]
    f = fit_rig(rb, recb, part="phase:fill", n_starts=starts)
    v = validate_rig(f.rig, recb, part="phase:vent", reestimate=False)
    out["valves: exhaust m_max half the rig file's recorded, the rig file's assumed"] = {
        "fill_nrmse": {k: x["nrmse"] for k, x in f.signals.items()},
        "vent_nrmse": {k: x["nrmse"] for k, x in v["signals"].items()}}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--starts", type=int, default=2, help="least-squares starts per fit (default 2)")
    ap.add_argument("--quick", action="store_true", help="one start per fit")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--settling-only", action="store_true", help="only the regulator settling section (seconds)")
    args = ap.parse_args()
    if not STAIR.exists() or not AARL.exists():
        print(f"shared recordings not found under {REAL} (set PAMTUNE_REAL_DATA)")
        return 2
    if args.settling_only:
        s = settling_only()
        if args.json:
            print(json.dumps(s, indent=1, default=float))
        else:
            _report_settling(s)
        return 0
    starts = 1 if args.quick else args.starts
    t0 = time.perf_counter()
    res = {"rig A": rig_a(starts), "rig B": rig_b(starts), "synthetic": synthetic(starts)}
    res["wall_s"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(res, indent=1, default=float))
        return 0
    _report(res)
    return 0


def _report(res: dict) -> None:
    a = res["rig A"]
    print("# Real rigs: cross-validation (benchmarks/bench_real_rigs.py)\n")
    print("## Rig A: DMSP-10-250 staircase, fit cycle 1, validate cycles 2 and 4\n")
    print("| model | cycle | stroke nrmse | up | down | loop 2 bar pred/meas [mm] | 3 bar | 4 bar | pressure nrmse |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label in ("hysteresis", "no hysteresis (baseline)"):
        for c in ("cycle 2", "cycle 4"):
            r = a[label][c]
            lp = r["loops_m"]
            cells = " | ".join(f"{1e3 * lp[k]['predicted_m']:.2f} / {1e3 * lp[k]['measured_m']:.2f}" for k in ("2bar", "3bar", "4bar"))
            print(f"| {label} | {c} | {100 * r['position_nrmse']:.2f} % | {100 * r['branches_nrmse']['up']:.2f} % | "
                  f"{100 * r['branches_nrmse']['down']:.2f} % | {cells} | {100 * r['pressure_nrmse']:.2f} % |")
    print(f"\nfit on cycle 1: {json.dumps({k: round(v, 6) for k, v in a['hysteresis']['fit_nrmse'].items()})}; "
          f"{a['hysteresis']['fit_s']:.0f} s")
    print("\nestimates (cycle 1):")
    for k, v in a["hysteresis"]["estimates"].items():
        print(f"- {k} = {v:.5g} +/- {a['hysteresis']['stderr'][k]:.2g}: {a['hysteresis']['verdicts'][k]}")
    _report_settling(a["regulator_settling"])
    b = res["rig B"]
    print("\n## Rig B: AARL PWM valves, fill valve fitted on the fill, exhaust on the vent\n")
    print("| valve model | fill p / s nrmse | vent p / s nrmse | vent dp/dt pred/meas [bar/s] | vent 10-90 % pred/meas [s] "
          "| whole trace p / s nrmse | vent 2nd half p / s (exhaust from 1st half) |")
    print("|---|---|---|---|---|---|---|")
    for label in [k for k in b if isinstance(b[k], dict) and "fill_nrmse" in b[k]]:
        r = b[label]
        for tag, x in (("vent predicted from the fill", r["vent predicted from the fill"]), ("exhaust fitted on the vent", r)):
            d, q = x["vent_initial_dpdt_pa_per_s"], x["vent_10_90_s"]
            vn = x["nrmse"] if "nrmse" in x else x["vent_nrmse"]
            whole = (f"{100 * r['whole_trace_nrmse']['pressure']:.1f} / {100 * r['whole_trace_nrmse']['position']:.1f} %"
                     if tag.startswith("exhaust") else "")
            sh = r["exhaust from the vent's first half"]["second_half_nrmse"]
            half = f"{100 * sh['pressure']:.1f} / {100 * sh['position']:.1f} %" if tag.startswith("exhaust") else ""
            print(f"| {label}, {tag} | {100 * r['fill_nrmse']['pressure']:.1f} / {100 * r['fill_nrmse']['position']:.1f} % | "
                  f"{100 * vn['pressure']:.1f} / {100 * vn['position']:.1f} % | "
                  f"{d['predicted'] / 1e5:.2f} / {d['measured'] / 1e5:.2f} ({d['error_pct']:+.0f} %) | "
                  f"{q['predicted']:.3f} / {q['measured']:.3f} ({q['error_pct']:+.0f} %) | {whole} | {half} |")
    r = b[[k for k in b if "(the rig file)" in k][0]]
    print("\nestimates (fill valve on the fill, exhaust on the vent; the rig file's structure):")
    for k, v in r["estimates"].items():
        print(f"- {k} = {v:.5g} +/- {r['stderr'][k]:.2g}: {r['verdicts'][k]}")
    print(f"\nexhaust from the vent's first half: {json.dumps(r['exhaust from the vent' + chr(39) + 's first half']['estimates'])}")
    for k, x in b["exhaust from the fill"].items():
        print(f"exhaust freed on the fill: {k}: {x['verdict']} (stderr {x['stderr']:.3g})")
    p = r["vent predicted from the fill"]
    print(f"vent predicted from the fill, the fit's own uncertainty (rms of 1 sigma): "
          f"{json.dumps({k: round(x, 6) for k, x in p['prediction_std_rms'].items()})}")
    for k, x in p["not_known_from_fit"].items():
        print(f"vent prediction if {k} (not known from the fill, kept {x['value']:g}) is off by {x['off_by']}: "
              f"rms change {json.dumps({s: round(y, 6) for s, y in x['rms_change_if_off'].items()})}")
    print("\n## Synthetic structural check\n")
    for k, v in res["synthetic"].items():
        print(f"- {k}: {json.dumps(v, default=float)}")
    print(f"\nwall {res['wall_s']:.0f} s")


def _report_settling(s: dict) -> None:
    mf, mv = s["measured_min_max_sd_n"]["fill"], s["measured_min_max_sd_n"]["vent"]
    print(f"\nregulator settling (authors' step-response constants, static characteristic fitted on cycle 1; "
          f"measured fill {s['measured_s']['fill']:.3f} s (min {mf[0]:.3f}, max {mf[1]:.3f}, sd {mf[2]:.3f}, n {mf[3]}), "
          f"vent {s['measured_s']['vent']:.3f} s (min {mv[0]:.3f}, max {mv[1]:.3f}, sd {mv[2]:.3f}, n {mv[3]}); "
          f"target within 15 %):")
    print(f"- model reading p[V]: {json.dumps({k: round(v, 4) for k, v in s['reading_V'].items()})}; "
          f"8.28 V -> {s['static_8.28V_bar']:.3f} bar")
    for name, r in s.items():
        if not (isinstance(r, dict) and "fill" in r and isinstance(r["fill"], dict) and "predicted_s" in r["fill"]):
            continue
        print(f"- {name}: fill {r['fill']['predicted_s']:.3f} s ({r['fill']['error_pct']:+.0f} %), "
              f"vent {r['vent']['predicted_s']:.3f} s ({r['vent']['error_pct']:+.0f} %)")
    k = "model reading minus final at the measured settling time [V]"
    print(f"- {k}: fill {s[k]['fill']:+.4f}, vent {s[k]['vent']:+.4f} (band +-0.005)")


if __name__ == "__main__":
    raise SystemExit(main())
