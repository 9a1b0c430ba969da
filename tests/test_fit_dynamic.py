"""Dynamic identification (pamtune.ident.dynamic, `pamtune fit dynamic`)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pamtune
from pamtune.errors import ConfigError, DataError
from pamtune.ident.dynamic import fit_dynamic, load_recording, parse_recording, simulate_experiments, simulate_recording

FIT = ["valve.sonic_conductance_m3_per_s_pa", "valve.critical_pressure_ratio", "muscle.damping_n_s_per_m"]
TRUE = {"valve.sonic_conductance_m3_per_s_pa": 5e-9, "valve.critical_pressure_ratio": 0.3,
        "muscle.damping_n_s_per_m": 150.0}


@pytest.fixture(scope="module")
def prior():
    # The recordings here come from an off-phase-first PWM driver (pwm.start_phase = "off"): with
    # the default on-phase start the loop's PWM limit cycle near the set-point is chaotic and the
    # same experiment recovers the damping only within ~15 % (docs/identification.md).
    return pamtune.load_params("thesis-table1").replace({"controller.rate_hz": 1000.0, "pwm.start_phase": "off"})


# Experiment design: three up-steps from the vented muscle and three down-steps from rest at a
# contraction. The critical pressure ratio b only acts in subsonic flow; the down-steps exhaust
# towards atmosphere (pressure ratio -> 1). With PWM toggles rounded to the step (kernel before
# da1537e) up-steps alone left b up to 8.8 % off; see docs/identification.md for both kernels.
SETPOINTS = [0.01, 0.02, 0.03, 0.01, 0.005, 0.0]
INITIAL = [None, None, None, 0.03, 0.025, 0.02]


@pytest.fixture(scope="module")
def recording_text(prior):
    # 20 um RMS position noise (capacitive sensor), 2 kPa pressure noise, seed 1
    return simulate_recording(prior.replace(TRUE), setpoints=SETPOINTS, initial_ys=INITIAL, step_time_s=0.05,
                              duration_s=0.3, noise_std=20e-6, pressure_noise_std=2e3, noise_in_loop=False, seed=1)


@pytest.fixture(scope="module")
def fitted(prior, recording_text):
    return fit_dynamic(parse_recording(recording_text), prior, FIT, seed=0, window_s=0.15)


def test_recovers_valve_and_damping_within_5pct(fitted):
    for k, v in TRUE.items():
        est, se = fitted.estimates[k], fitted.stderr[k]
        # the target ...
        assert abs(est / v - 1) < 0.05, (k, est, v)
        # ... and the truth inside the fit's own uncertainty (a conservative bound: Newey-West
        # plus PWM-jitter roughness), which itself resolves the parameter to better than 5 %
        assert abs(est - v) < 2.0 * se, (k, est, v, se)
        assert se / v < 0.05, (k, se, v)
        # the textbook white-residual error is smaller than the honest one
        assert fitted.stderr_iid[k] < se
    # the fit starts away from the truth (the configured 4e-9, 0.38, 100) ...
    assert abs(fitted.initial["muscle.damping_n_s_per_m"] / 150 - 1) > 0.3
    # ... and ends at the noise level
    assert fitted.reduced_chi2 < 2.0
    assert fitted.rms_pct["all"] < 1.0
    assert all(np.isfinite(s) and s > 0 for s in fitted.stderr.values())
    d = fitted.to_dict()
    json.dumps(d)
    assert d["n_simulations"] > 100 and d["n_simulator_calls"] < d["n_simulations"] / 10


def test_spring_recovered_with_position_only(prior):
    true = prior.replace({"load.spring_n_per_m": 450.0, "muscle.damping_n_s_per_m": 150.0})
    txt = simulate_recording(true, setpoints=[0.02, 0.03], duration_s=0.25, noise_std=20e-6, noise_in_loop=False, seed=3)
    f = fit_dynamic(parse_recording(txt), prior, ["load.spring_n_per_m", "muscle.damping_n_s_per_m"], seed=0,
                    window_s=0.15, n_starts=2)
    assert abs(f.estimates["load.spring_n_per_m"] / 450 - 1) < 0.05
    assert abs(f.estimates["muscle.damping_n_s_per_m"] / 150 - 1) < 0.05


def test_noise_inside_the_loop_needs_realisations_and_spread_weights(prior):
    # the controller saw 5 um of sensor noise (kd at 1 kHz amplifies it): an ideal-sensor
    # re-simulation cannot explain the record (reduced chi2 >> 1); K realisations in the loop with
    # residuals weighted by their spread do, and recover the damping
    txt = simulate_recording(prior.replace({"muscle.damping_n_s_per_m": 150.0}), setpoints=[0.02, 0.01],
                             initial_ys=[None, 0.03], step_time_s=0.02, duration_s=0.15, noise_std=5e-6,
                             noise_in_loop=True, seed=2)
    rec = parse_recording(txt)
    kw = dict(seed=0, window_s=0.1, n_starts=1, max_iter=8)
    ideal = fit_dynamic(rec, prior, ["muscle.damping_n_s_per_m"], **kw)
    loop = fit_dynamic(rec, prior, ["muscle.damping_n_s_per_m"], loop_noise_samples=4, **kw)
    assert ideal.reduced_chi2 > 5.0
    assert loop.reduced_chi2 < 2.0
    c, se = loop.estimates["muscle.damping_n_s_per_m"], loop.stderr["muscle.damping_n_s_per_m"]
    assert abs(c / 150.0 - 1) < 0.02 and abs(c - 150.0) < 2.0 * se


def test_per_instance_load_fields_take_effect(prior):
    n = 3
    inputs = {"load.spring_n_per_m": np.array([100.0, 300.0, 1000.0]), "scenario.setpoint": np.full(n, 0.02)}
    rec, status = simulate_experiments(prior, inputs, initial_y=np.full(n, np.nan), duration_s=0.2, record_every=10)
    y_end = rec[:, -1, 3]
    assert np.all(status < 3) and len(set(np.round(y_end, 9))) == 3
    # the middle instance equals the parameter set's own simulation
    r = pamtune.simulate(prior, duration_s=0.2, setpoint=0.02)
    assert abs(r.y[-1] - y_end[1]) < 1e-12


def test_output_toml_loads_and_simulates(fitted, tmp_path):
    path = fitted.write_toml(tmp_path / "fitted.toml", source="test")
    p = pamtune.load_params(path)
    for k, v in fitted.estimates.items():
        assert p[k] == pytest.approx(v, rel=1e-12)
    assert p.extra["fit"]["kind"] == "dynamic"
    r = pamtune.simulate(p, duration_s=0.2)
    assert r.status == "ok" and r.metrics["iae"] > 0
    fig = fitted.plot(tmp_path / "fit.png")
    assert (tmp_path / "fit.png").stat().st_size > 1000 and fig is not None


GOOD = "# kp = 800\nexperiment,time_s,setpoint,position\n0,0.0,0,0\n0,0.001,0.02,0\n0,0.002,0.02,0.001\n"


@pytest.mark.parametrize("text, match", [
    ("time_s,setpoint\n0,0\n", "missing column"),
    ("time_s,setpoint,position\n0,0,0\n0.001,0.02,nan\n0.002,0.02,0\n", "not finite"),
    ("time_s,setpoint,position\n0,0,0\n0.001,0.02,\n0.002,0.02,0\n", "missing value"),
    ("time_s,setpoint,position\n-0.001,0,0\n0.001,0.02,0\n0.002,0.02,0\n", "negative time"),
    ("time_s,setpoint,position\n0,0,0\n0.002,0.02,0\n0.001,0.02,0\n", "not strictly increasing"),
    ("time_s,setpoint,position_furlong\n0,0,0\n0.001,0.02,0\n0.002,0.02,0\n", "unknown position unit 'furlong'"),
    ("time_h,setpoint,position\n0,0,0\n0.001,0.02,0\n0.002,0.02,0\n", "unknown time unit 'h'"),
    ("time_s,setpoint,position,pressure_gauge_atm\n0,0,0,0\n", "unknown pressure unit 'atm'"),
    ("time_s,setpoint,position,pressure_gauge_bar\n0,0,0,0\n0.001,0.02,0,-1.5\n0.002,0.02,0,0\n",
     "row 3, column 'pressure_gauge_bar': gauge pressure -150000 Pa is below vacuum"),
    ("time_s,setpoint,position\n0,0,0\n0.001,0.02,abc\n0.002,0.02,0\n", "not a number"),
    ("# only metadata\n", "no header"),
    ("time_s,setpoint,position\n", "no data rows"),
])
def test_bad_recordings(text, match):
    with pytest.raises(DataError, match=match):
        parse_recording(text)


def test_recording_units_and_experiments(tmp_path):
    rec = parse_recording(GOOD)
    assert rec.experiments[0].gains == {"kp": 800.0} and rec.unit == "m"
    mm = parse_recording("time_ms,setpoint_mm,position_mm\n0,0,0\n1,20,0\n2,20,1\n")
    e = mm.experiments[0]
    assert e.t[1] == pytest.approx(1e-3) and e.final_setpoint == pytest.approx(0.02)
    assert e.step_time_s == pytest.approx(0.5e-3)
    with pytest.raises(DataError, match="deg"):
        parse_recording("time_s,setpoint_deg,position_deg\n0,83,83\n1,90,83\n2,90,84\n", unit="m")
    with pytest.raises(DataError, match="no such file"):
        load_recording(tmp_path / "missing.csv")


def test_bad_fit_arguments(prior):
    rec = parse_recording(GOOD)
    with pytest.raises(ConfigError, match="empirical_s"):
        fit_dynamic(rec, prior, ["valve.empirical_f"])
    with pytest.raises(ConfigError, match="iso6358"):
        fit_dynamic(rec, prior, ["valve.empirical_m_max_kg_per_s"])
    with pytest.raises(ConfigError, match="load"):
        fit_dynamic(rec, prior, ["load.inertia_kg_m2"])


def test_cli_subprocess_json(tmp_path):
    root = Path(__file__).resolve().parents[1]
    p = pamtune.load_params("thesis-table1").replace({"controller.rate_hz": 1000.0, "pwm.start_phase": "off", **TRUE})
    csv_path = tmp_path / "steps.csv"
    simulate_recording(p, setpoints=[0.02, 0.03], duration_s=0.25, noise_std=30e-6, noise_in_loop=False, seed=5,
                       path=csv_path)
    cfg = tmp_path / "cfg.toml"
    cfg.write_text('base = "thesis-table1"\n[controller]\nrate_hz = 1000.0\n[pwm]\nstart_phase = "off"\n')
    out = tmp_path / "fitted.toml"
    cmd = [sys.executable, "-m", "pamtune", "fit", "dynamic", str(csv_path), "--config", str(cfg),
           "--fit", "valve.sonic_conductance_m3_per_s_pa,muscle.damping_n_s_per_m", "--window", "0.15",
           "--starts", "2", "--out", str(out), "--json"]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=root, timeout=300)
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert abs(d["estimates"]["muscle.damping_n_s_per_m"] / 150 - 1) < 0.05
    assert abs(d["estimates"]["valve.sonic_conductance_m3_per_s_pa"] / 5e-9 - 1) < 0.05
    assert pamtune.load_params(out)["muscle.damping_n_s_per_m"] == pytest.approx(d["estimates"]["muscle.damping_n_s_per_m"])
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,setpoint\n0,0\n")
    res = subprocess.run(cmd[:5] + [str(bad), "--json"], capture_output=True, text=True, cwd=root, timeout=120)
    assert res.returncode == 2 and json.loads(res.stdout)["type"] == "DataError"
