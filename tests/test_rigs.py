"""Real rigs (issue 13): recording reader, rig physics against closed forms, fit recovery, the
structural-misfit check, and the CLI on the shared real recordings."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pamtune.errors import ConfigError, DataError
from pamtune.models import creep, hysteresis as hy, regulator
from pamtune.rigs.fit import fit_rig, loop_widths, transient_figures, validate_rig
from pamtune.rigs.recording import RecordingSpec, read_recording, with_sample_period
from pamtune.rigs.rig import load_rig, rig_from_dict
from pamtune.rigs.simulate import replay, replay_regulator

ROOT = Path(__file__).resolve().parents[1]
REAL = Path(os.environ.get("PAMTUNE_REAL_DATA", ROOT.parent / "shared" / "data" / "real"))
STAIR = REAL / "static_threshold_hysteresis_step_0p10v_settle_time_600ms_p_voltage_bar.csv"
AARL = REAL / "aarl_muscle_sensory_S001P001.TXT"
RIG_A = ROOT / "examples" / "real" / "dmsp10-regulator" / "rig.toml"
RIG_B = ROOT / "examples" / "real" / "aarl-pwm" / "rig.toml"
need_real = pytest.mark.skipif(not STAIR.exists() or not AARL.exists(), reason="shared real recordings not present")


def _spec(cols, **kw):
    return RecordingSpec.from_dict({"columns": cols, **kw})


# --------------------------------------------------------------------------------------- reader
def test_reader_unit_tricks(tmp_path):
    f = tmp_path / "r.txt"
    f.write_text("MS, t (s), PWMi, PWMe, Pressure (Psi), p[V], Displacement (mm), len\n"
                 "1 ,  6920 ,  0 ,  0 ,  6.28 ,  0.5 ,  0.00 , 1.0\n"
                 "1 ,  6939 ,  190 ,  0 ,  14.5 ,  2.0 ,  1.50 , 2.0\n"
                 "1 ,  6958 ,  0 ,  255 ,  0 ,  7.4 ,  -0.25 , 0.5\n")
    spec = _spec({
        "time": {"column": "t (s)", "unit": "ms"},
        "valve_fill": {"column": "PWMi", "unit": "pwm255"},
        "valve_exhaust": {"column": "PWMe", "unit": "pwm255"},
        "pressure": {"column": "p[V]", "scale": 0.9, "offset": -1.0, "clip_min": 0.0, "unit": "bar"},
        "position": {"column": "Displacement (mm)", "unit": "mm", "reference": "contraction"},
    })
    rec = read_recording(f, spec)
    np.testing.assert_allclose(rec.signals["time"], [0.0, 0.019, 0.038])              # ms, zeroed
    np.testing.assert_allclose(rec.signals["valve_fill"], [0, 190 / 255, 0])
    np.testing.assert_allclose(rec.signals["valve_exhaust"], [0, 0, 1.0])
    np.testing.assert_allclose(rec.signals["pressure"], [0.0, 0.8e5, 5.66e5])        # VP8 law, clipped at 0
    np.testing.assert_allclose(rec.signals["position"], [0.0, 1.5e-3, -0.25e-3])
    # psi, absolute pressure, a length column read as contraction, a sign flip
    spec2 = _spec({"time": {"column": "t (s)", "unit": "ms"},
                   "pressure": {"column": "Pressure (Psi)", "unit": "psi", "reference": "absolute"},
                   "position": {"column": "len", "unit": "mm", "reference": "length-change"}})
    rec2 = read_recording(f, spec2)
    assert rec2.signals["pressure"][0] == pytest.approx(6.28 * 6894.757293168 - 101325.0)
    np.testing.assert_allclose(rec2.signals["position"], [-1e-3, -2e-3, -0.5e-3])
    spec3 = _spec({"time": {"column": "t (s)", "unit": "ms"},
                   "position": {"column": "len", "unit": "mm", "sign": -1}})
    np.testing.assert_allclose(read_recording(f, spec3).signals["position"], [-1e-3, -2e-3, -0.5e-3])


def test_reader_bad_mappings(tmp_path):
    f = tmp_path / "r.csv"
    f.write_text("a,b\n1,2\n3,x\n")
    with pytest.raises(DataError, match=r"column 'c'.*signal 'pressure'.*\['a', 'b'\]"):
        read_recording(f, _spec({"time": "a", "pressure": {"column": "c", "unit": "bar"}}))
    with pytest.raises(DataError, match=r"line 3, column 'b': 'x' is not a number"):
        read_recording(f, _spec({"time": "a", "pressure": {"column": "b", "unit": "bar"}}))
    with pytest.raises(ConfigError, match=r"recording.columns.pressure.unit.*'furlong'.*psi"):
        _spec({"time": "a", "pressure": {"column": "b", "unit": "furlong"}})
    with pytest.raises(ConfigError, match=r"recording.columns.speed"):
        _spec({"time": "a", "speed": "b"})
    with pytest.raises(ConfigError, match=r"recording.sample_period_s"):
        _spec({"pressure": {"column": "b", "unit": "bar"}})           # no time, no sample period
    g = tmp_path / "g.csv"
    g.write_text("a,b\n1,2\n0.5,3\n")
    with pytest.raises(DataError, match=r"line 3, column 'a': time 0.5 does not increase"):
        read_recording(g, _spec({"time": "a", "pressure": {"column": "b", "unit": "bar"}}))
    h = tmp_path / "h.csv"
    h.write_text("a,b\n1,2\n2\n")
    with pytest.raises(DataError, match=r"line 3: 1 fields, expected 2"):
        read_recording(h, _spec({"time": "a", "pressure": {"column": "b", "unit": "bar"}}))
    with pytest.raises(DataError, match=r"not a whole number of cycles"):
        read_recording(_write(tmp_path / "c.csv", "u,p\n" + "1,1\n" * 5),
                       _spec({"pressure": {"column": "p", "unit": "bar"}}, sample_period_s=1.0, cycles={"rows": 2}))
    with pytest.raises(DataError, match="cannot read"):
        read_recording(tmp_path / "missing.csv", _spec({"time": "a"}))


def _write(p, text):
    p.write_text(text)
    return p


def test_duplicate_cycles_dropped_and_named(tmp_path):
    rows = ["u,p"] + ["0,0", "1,1", "2,2"] + ["0,0", "1,1.1", "2,2"] + ["0,0", "1,1.1", "2,2"]
    f = _write(tmp_path / "s.csv", "\n".join(rows) + "\n")
    rec = read_recording(f, _spec({"command": "u", "pressure": {"column": "p", "unit": "bar"}}, sample_period_s=0.6,
                                  cycles={"rows": 3, "drop_duplicates": True}))
    assert rec.cycles == [1, 2] and rec.dropped_cycles == {3: 2}
    assert any("cycle 3" in n and "copy of cycle 2" in n for n in rec.notes)
    np.testing.assert_allclose(rec.signals["time"], np.arange(6) * 0.6)
    with pytest.raises(ConfigError, match="copy of cycle 2"):
        rec.select("cycle:3")
    assert rec.select("cycle:2").sum() == 3
    # automatic split where the command is back at its minimum: cycles of any length
    g = _write(tmp_path / "a.csv", "u,p\n" + "\n".join(["0,0", "1,1", "0.5,1", "0,0", "0.5,0.5", "1,1", "2,2", "1,1",
                                                          "0,0", "1,1", "0.5,1"]) + "\n")
    ra = read_recording(g, _spec({"command": "u", "pressure": {"column": "p", "unit": "bar"}}, sample_period_s=0.6,
                                 cycles={"rows": "auto", "drop_duplicates": True}))
    assert ra.dropped_cycles == {3: 1} and list(ra.cycle) == [1, 1, 1, 2, 2, 2, 2, 2]
    spec = _spec({"command": "u", "pressure": {"column": "p", "unit": "bar"}}, sample_period_s=0.6)
    np.testing.assert_allclose(read_recording(f, with_sample_period(spec, 1.5)).signals["time"][:3], [0, 1.5, 3.0])
    with pytest.raises(ConfigError, match="--sample-period"):
        with_sample_period(spec, 0.0)
    # the settle time written in the file name, as rig A's files do; the command line wins over it
    named = _write(tmp_path / "stairs_settle_time_1000ms_x.csv", "u,p\n0,0\n1,1\n")
    spec_n = _spec({"command": "u", "pressure": {"column": "p", "unit": "bar"}}, sample_period_s=0.6,
                   sample_period_from_name={"pattern": "settle_time_([0-9.]+)ms", "unit": "ms"})
    rn = read_recording(named, spec_n)
    assert rn.sample_period_s == 1.0 and rn.signals["time"][1] == 1.0 and "file name" in rn.notes[-1]
    assert read_recording(named, with_sample_period(spec_n, 0.25)).signals["time"][1] == 0.25
    assert read_recording(f, spec_n).sample_period_s == 0.6        # no match: the rig file's value


@need_real
def test_real_files_read_as_they_are():
    a = read_recording(STAIR, load_rig(RIG_A).recording)
    assert a.cycles == [1, 2, 4] and len(a) == 606 and a.dropped_cycles == {3: 2}
    raw = np.genfromtxt(STAIR, delimiter=",", skip_header=1)
    # the VP8 law applied to p[V] gives the file's own p[bar] column
    np.testing.assert_allclose(a.signals["pressure"][:202] / 1e5, raw[:202, 3], atol=1e-9)
    b = read_recording(AARL, load_rig(RIG_B).recording)
    assert len(b) == 203 and b.signals["time"][-1] == pytest.approx((10816 - 6920) * 1e-3)
    assert b.signals["pressure"].max() == pytest.approx(45.93 * 6894.757293168)
    ph = b.phases()
    assert set(ph) == {"fill", "vent"} and (ph == "vent").sum() == 52


# -------------------------------------------------------------------------------------- physics
def test_regulator_static_dead_band_and_saturation():
    u = np.array([0.0, 0.5, 0.6, 1.6, 9.0, 11.0])
    np.testing.assert_allclose(regulator.regulator_setpoint(u, 0.6, 6e4, 5e5), [0, 0, 0, 6e4, 5e5, 5e5])


def test_regulator_step_is_dead_time_plus_double_exponential():
    rig = load_rig(RIG_A)
    g = rig.get
    t = np.arange(0, 4.0, 0.01)
    u = np.where(t >= 0.5, 5.6, 0.6)                     # 0 -> 3 bar at t = 0.5 s
    p = replay_regulator(rig, t, u, 0.0, staircase=False, period=None, dt=1e-4)
    target = float(regulator.regulator_setpoint(5.6, g("regulator.dead_band_v"), g("regulator.gain_pa_per_v"),
                                                g("regulator.p_max_pa")))
    y = regulator.regulator_step_response(t - 0.5, g("regulator.up_dead_time_s"), g("regulator.up_tau_fast_s"),
                                          g("regulator.up_tau_slow_s"), g("regulator.up_weight_fast"))
    np.testing.assert_allclose(p / target, y, atol=2e-3)   # the dead time is resolved to half a 0.1 ms step
    # down step: the down constants
    u2 = np.where(t >= 0.5, 0.6, 5.6)
    p2 = replay_regulator(rig, t, u2, target, staircase=False, period=None, dt=1e-4)
    y2 = regulator.regulator_step_response(t - 0.5, g("regulator.down_dead_time_s"), g("regulator.down_tau_fast_s"),
                                           g("regulator.down_tau_slow_s"), g("regulator.down_weight_fast"))
    np.testing.assert_allclose(1 - p2 / target, y2, atol=2e-3)


def test_creep_step_closed_form():
    dt, a, tau = 0.01, 0.19, 1.0
    c, s_eq = 0.0, 1e-3
    out = []
    for _ in range(300):
        c, s = creep.creep_step(c, s_eq, dt, a, tau, 0.07, 0.5)
        out.append(s)
    t = dt * np.arange(1, 301)
    np.testing.assert_allclose(out, s_eq * (1 - a * np.exp(-t / tau)), rtol=1e-12)


def test_play_and_pi_properties():
    # one play: backlash of width 2r
    x = np.array([0.0, 1.0, 2.0, 1.5, 1.0, 0.0])
    y, _ = hy.pi_operator(x, [0.5], [1.0])
    np.testing.assert_allclose(y, [0.0, 0.5, 1.5, 1.5, 1.5, 0.5])
    radii, w = hy.pi_radii(0.3, 0.8, 8)
    assert w.sum() == pytest.approx(1.0)
    # rate independence: refining the monotone segments changes nothing at the turning points
    turns = np.array([0.0, 2.0, 0.5, 1.5, 0.2, 3.0])
    coarse, _ = hy.pi_operator(turns, radii, w)
    fine_x = np.concatenate([np.linspace(a, b, 37)[:-1] for a, b in zip(turns[:-1], turns[1:])] + [turns[-1:]])
    fine, _ = hy.pi_operator(fine_x, radii, w)
    np.testing.assert_allclose(fine[::36], coarse, atol=1e-12)
    # the loop closes: a periodic input gives a periodic output after the first period
    per = np.concatenate([np.linspace(0, 2, 20), np.linspace(2, 0, 20)[1:]])
    out, _ = hy.pi_operator(np.tile(per, 3), radii, w)
    n = len(per)
    np.testing.assert_allclose(out[n:2 * n], out[2 * n:3 * n], atol=1e-12)
    # wiping out: a minor loop inside is forgotten once the input passes the previous maximum
    a, _ = hy.pi_operator(np.array([0.0, 2.0, 0.8, 1.6, 0.9, 2.5, 1.0]), radii, w)
    b, _ = hy.pi_operator(np.array([0.0, 2.0, 2.5, 1.0]), radii, w)
    np.testing.assert_allclose(a[-2:], b[-2:], atol=1e-12)
    # descending branch above the ascending one (a loop of positive width)
    up, _ = hy.pi_operator(np.linspace(0, 2, 41), radii, w)
    dn, _ = hy.pi_operator(np.concatenate([np.linspace(0, 2, 41), np.linspace(2, 0, 41)[1:]]), radii, w)
    assert dn[40 + 20] > up[20]


def test_transient_figures_of_an_exponential():
    t = np.linspace(0, 5, 5001)
    f = transient_figures(t, 1 - np.exp(-t))
    Y = 1 - math.exp(-5.0)                                   # the change from the first to the last sample
    t_at = lambda frac: -math.log(1 - frac * Y)              # noqa: E731 - crossing of frac of the change
    assert f["rise_10_90_s"] == pytest.approx(t_at(0.9) - t_at(0.1), rel=1e-5)
    assert f["initial_rate_per_s"] == pytest.approx(0.2 * Y / (t_at(0.3) - t_at(0.1)), rel=1e-5)
    assert f["final"] == pytest.approx(Y) and f["initial"] == 0.0
    w = loop_widths(np.array([0, 1, 2, 3, 2, 1, 0.0]) * 1e5 + 1e5, np.array([0, 1, 2, 3, 2.5, 1.5, 0.5]))
    assert w["2bar"] == pytest.approx(0.5) and w["3bar"] == pytest.approx(0.5)


# ------------------------------------------------------------------------------- fit (synthetic)
def _synthetic_staircase(true_changes, hysteresis_on=True):
    rig = load_rig(RIG_A)
    truth = rig.with_values(true_changes)
    if not hysteresis_on:
        truth.hysteresis = "none"
    rec = read_recording(STAIR, rig.recording)
    rec.signals["position"] = replay(truth, rec).signals["position"]
    return rig, truth, rec


TRUE_A = {"load.force_n": 180.0, "muscle.braid_angle_deg": 16.0, "muscle.bladder_force_n": 120.0,
          "muscle.bladder_length_m": 0.007, "muscle.bladder_stiffness_n_per_m": 4000.0,
          "muscle.beta_per_pa": 3e-7, "hysteresis.radius_pa": 2.5e4, "hysteresis.spread": 0.7}


@need_real
def test_fit_recovers_known_parameters_of_a_staircase(tmp_path):
    rig, truth, rec = _synthetic_staircase(TRUE_A)
    names = ["load.force_n", "muscle.braid_angle_deg", "hysteresis.radius_pa", "hysteresis.spread"]
    start = rig.with_values({**TRUE_A, "load.force_n": 120.0, "muscle.braid_angle_deg": 20.0,
                             "hysteresis.radius_pa": 4e4, "hysteresis.spread": 0.3})
    start.outputs = ["position"]
    fit = fit_rig(start, rec, part="cycle:1", names=names, n_starts=1)
    for k in names:
        assert fit.estimates[k] == pytest.approx(TRUE_A[k], rel=2e-3), k
    assert fit.signals["position"]["nrmse"] < 1e-4
    # validation on a cycle not fitted: the structure is right, so it predicts it
    v = validate_rig(fit.rig, rec, part="cycle:4")
    assert v["signals"]["position"]["nrmse"] < 1e-3
    # the fitted rig file round-trips: the same prediction from the written TOML
    path = tmp_path / "fitted.toml"
    fit.write_toml(str(path))
    again = load_rig(path)
    assert again.fitted["part"] == "cycle:1" and set(again.fitted["estimates"]) == set(names)
    np.testing.assert_allclose(replay(again, rec).signals["position"], replay(fit.rig, rec).signals["position"],
                               rtol=0, atol=1e-12)


@need_real
def test_structural_misfit_is_shown_not_hidden():
    """Recorded with hysteresis, fitted without: the fit cannot produce a loop, and says so."""
    rig, truth, rec = _synthetic_staircase(TRUE_A)
    names = ["load.force_n", "muscle.braid_angle_deg", "muscle.bladder_force_n", "muscle.bladder_length_m",
             "muscle.bladder_stiffness_n_per_m", "muscle.beta_per_pa"]
    wrong = rig.with_values(TRUE_A)
    wrong.hysteresis = "none"
    wrong.outputs = ["position"]
    fit = fit_rig(wrong, rec, part="cycle:1", names=names, n_starts=1)
    v = validate_rig(fit.rig, rec, part="cycle:2")
    loops = v["loops"]["cycle 2"]["3bar"]
    assert loops["measured_m"] > 3e-3 and abs(loops["predicted_m"]) < 0.2 * loops["measured_m"]
    assert v["signals"]["position"]["nrmse"] > 0.02                  # well above the right structure's ~0
    right = rig.with_values(TRUE_A)
    right.outputs = ["position"]
    assert validate_rig(right, rec, part="cycle:2")["signals"]["position"]["nrmse"] < 1e-3


@need_real
def test_fit_recovers_valve_rig_and_flags_the_unidentifiable():
    rig = load_rig(RIG_B)
    true = {"load.force_n": 8.0, "load.stiffness_n_per_m": 900.0, "valves.supply_pressure_pa": 3.1e5,
            "valves.fill_conductance_m3_per_s_pa": 2.5e-10, "valves.critical_pressure_ratio": 0.3,
            "valves.dead_time_s": 0.06}
    rec = read_recording(AARL, rig.recording)
    sim = replay(rig.with_values(true), rec).signals
    rec.signals["pressure"], rec.signals["position"] = sim["pressure"], sim["position"]
    names = ["load.force_n", "load.stiffness_n_per_m", "valves.supply_pressure_pa",
             "valves.fill_conductance_m3_per_s_pa", "valves.dead_time_s"]
    start = rig.with_values({**true, "load.force_n": 5.0, "load.stiffness_n_per_m": 500.0,
                             "valves.supply_pressure_pa": 3.5e5, "valves.fill_conductance_m3_per_s_pa": 4e-10,
                             "valves.dead_time_s": 0.03})
    fit = fit_rig(start, rec, part="phase:fill", names=names, n_starts=1)
    for k in names:
        assert fit.estimates[k] == pytest.approx(true[k], rel=1e-2), k
    # the exhaust valve does not act during the fill: not identifiable from it, and said so
    ex = "valves.exhaust_max_flow_kg_per_s"
    f2 = fit_rig(start.with_values(true), rec, part="phase:fill", names=["valves.supply_pressure_pa", ex], n_starts=1)
    assert "not identifiable" in f2.verdicts[ex]
    assert math.isinf(f2.stderr[ex])      # the uncertainty says so too
    assert f2.estimates[ex] == rig.get(ex)
    # ... and the validation on the vent says what it matters for
    v = validate_rig(f2.rig, rec, part="phase:vent", reestimate=False)
    eff = v["not_known_from_fit"][ex]["rms_change_if_off"]
    assert eff["pressure"] > 0.05 * np.ptp(rec.signals["pressure"][rec.select("phase:vent")])
    assert math.isfinite(v["signals"]["pressure"]["prediction_std_rms"])
    assert f2.verdicts["valves.supply_pressure_pa"] == "identified"


def test_rig_description_errors(tmp_path):
    base = {"recording": {"columns": {"time": "t", "pressure": {"column": "p", "unit": "bar"},
                                      "position": {"column": "s", "unit": "mm"}}},
            "plant": {"drive": "pressure", "outputs": ["position"]},
            "muscle": {"model": "gaylord", "rest_length_m": 0.2, "braid_angle_deg": 20.0, "rest_diameter_m": 0.01}}
    rig_from_dict(base)
    with pytest.raises(ConfigError, match="plant.drive"):
        rig_from_dict({**base, "plant": {"drive": "valves"}})          # no valve columns mapped
    with pytest.raises(ConfigError, match="plant.drive.*'warp'"):
        rig_from_dict({**base, "plant": {"drive": "warp"}})
    with pytest.raises(ConfigError, match="unknowns.load.mass"):
        rig_from_dict({**base, "unknowns": {"load.mass": [0, 1]}})
    with pytest.raises(ConfigError, match=r"unknowns.load.force_n.*lower < upper"):
        rig_from_dict({**base, "unknowns": {"load.force_n": [5, 1]}})
    with pytest.raises(ConfigError, match="per_recording.names"):
        rig_from_dict({**base, "unknowns": {"load.force_n": [0, 1]},
                       "per_recording": {"names": ["load.force_n", "load.stiffness_n_per_m", "gas.temperature_k"]}})
    with pytest.raises(ConfigError, match="muscle.colour"):
        rig_from_dict({**base, "muscle": {**base["muscle"], "colour": 1.0}})


# ------------------------------------------------------------------------------------------ CLI
def _pamtune(*args, cwd):
    return subprocess.run([sys.executable, "-m", "pamtune", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


@need_real
def test_cli_fit_and_validate_rig_a_end_to_end(tmp_path):
    fitted = tmp_path / "fitted.toml"
    r = _pamtune("fit", "dynamic", STAIR, "--config", RIG_A, "--part", "cycle:1", "--starts", "1", "--fit",
                 "load.force_n,muscle.braid_angle_deg,hysteresis.radius_pa,regulator.gain_pa_per_v,regulator.dead_band_v",
                 "--out", fitted, "--json", cwd=tmp_path)
    out = json.loads(r.stdout)
    assert r.returncode == (3 if out["problems"] else 0), r.stderr      # exit 3: not trusted, with reasons
    assert out["trusted"] == (not out["problems"])
    assert set(out["estimates"]) == set(out["stderr"]) == set(out["verdicts"])
    assert out["correlations"]["load.force_n"]["muscle.braid_angle_deg"] == pytest.approx(
        out["correlations"]["muscle.braid_angle_deg"]["load.force_n"])
    assert any("cycle 3" in n for n in out["notes"])
    assert fitted.exists()
    plot = tmp_path / "v.png"
    r = _pamtune("validate", fitted, STAIR, "--part", "cycle:2,4", "--json", "--plot", plot, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    v = json.loads(r.stdout)
    for s, unit in (("position", "m"), ("pressure", "Pa")):
        assert set(v["signals"][s]) >= {"rmse", "nrmse", "max_abs", "unit"} and v["signals"][s]["unit"] == unit
    assert v["signals"]["position"]["nrmse"] < 0.1
    assert set(v["loops"]) == {"cycle 2", "cycle 4"} and set(v["loops"]["cycle 2"]) == {"2bar", "3bar", "4bar"}
    assert v["reestimated"] == {} and "load.force_n" in v["fixed"]
    assert plot.stat().st_size > 1000
    # a dropped duplicate cycle: one line, exit 2, no traceback
    r = _pamtune("validate", fitted, STAIR, "--part", "cycle:3", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "copy of cycle 2" in r.stderr


@need_real
def test_cli_rig_b_fill_then_vent_with_per_recording_unknown(tmp_path):
    fitted = tmp_path / "b.toml"
    r = _pamtune("fit", "dynamic", AARL, "--config", RIG_B, "--part", "phase:fill", "--starts", "1", "--fit",
                 "load.force_n,load.stiffness_n_per_m,valves.supply_pressure_pa,valves.fill_conductance_m3_per_s_pa",
                 "--out", fitted, "--json", cwd=tmp_path)
    out = json.loads(r.stdout)
    assert r.returncode == (3 if out["problems"] else 0), r.stderr
    # the whole rig file's unknowns: the exhaust cannot be known from the fill -> not trusted, exit 3
    r2 = _pamtune("fit", "dynamic", AARL, "--config", RIG_B, "--part", "phase:fill", "--starts", "1",
                  "--fit", "valves.supply_pressure_pa,valves.exhaust_max_flow_kg_per_s", cwd=tmp_path)
    assert r2.returncode == 3 and "valves.exhaust_max_flow_kg_per_s is not identifiable" in r2.stderr
    assert "Traceback" not in r2.stderr
    r = _pamtune("validate", fitted, AARL, "--part", "phase:vent", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    v = json.loads(r.stdout)
    assert list(v["reestimated"]) == ["valves.supply_pressure_pa"]
    vent = v["transients"]["vent"]["pressure"]
    assert vent["measured"]["initial_rate_per_s"] < 0 and vent["predicted"]["rise_10_90_s"] > 0
    assert set(v["signals"]) == {"pressure", "position"}
    assert v["signals"]["pressure"]["prediction_std_rms"] >= 0
    # the exhaust (in the rig's unknowns) was not fitted on --fit's list: stays as the rig file says
    assert v["not_known_from_fit"] == {}


def test_cli_bad_rig_mapping_is_one_line(tmp_path):
    rec = _write(tmp_path / "r.csv", "t,p\n0,1\n1,2\n")
    rig = _write(tmp_path / "rig.toml", '[recording]\ncolumns = { time = "t", pressure = { column = "P", unit = "bar" }, '
                 'position = { column = "s", unit = "mm" } }\n[plant]\ndrive = "pressure"\n'
                 '[muscle]\nrest_length_m = 0.2\nbraid_angle_deg = 20.0\nrest_diameter_m = 0.01\n'
                 '[unknowns]\n"load.force_n" = [0.0, 10.0]\n')
    r = _pamtune("fit", "dynamic", rec, "--config", rig, cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "column 'P'" in r.stderr and "['t', 'p']" in r.stderr
    r = _pamtune("fit", "dynamic", rec, "--config", rig, "--window", "0.1", cwd=tmp_path)   # a flag of the other path
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--window" in r.stderr
