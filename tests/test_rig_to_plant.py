"""A fitted rig as a tunable plant (issue 13 item 5): the mapping onto the regulator plants, and
``pamtune tune FITTED.toml`` / ``pamtune simulate FITTED.toml`` as real processes."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pamtune.errors import ConfigError
from pamtune.plants.regulator import equilibrium_length
from pamtune.rigs.rig import load_rig
from pamtune.rigs.simulate import equilibrium_table
from pamtune.rigs.to_plant import load_rig_params, rig_plant_mapping

ROOT = Path(__file__).resolve().parents[1]
REAL = Path(os.environ.get("PAMTUNE_REAL_DATA", ROOT.parent / "shared" / "data" / "real"))
STAIR = REAL / "static_threshold_hysteresis_step_0p10v_settle_time_600ms_p_voltage_bar.csv"
RIG_A = ROOT / "examples" / "real" / "dmsp10-regulator" / "rig.toml"
RIG_B = ROOT / "examples" / "real" / "aarl-pwm" / "rig.toml"
need_real = pytest.mark.skipif(not STAIR.exists(), reason="shared real recordings not present")


def _gaylord_rig(tmp_path: Path, hysteresis: bool = True, spring: float = 0.0) -> Path:
    """Rig A's description with a Gaylord muscle and fitted-looking values (no recording needed)."""
    text = RIG_A.read_text()
    head = text.split("[muscle]")[0]
    body = f"""[muscle]
model = "gaylord"
rest_length_m = 0.25
rest_diameter_m = 0.010
braid_angle_deg = 22.0
braid_stiffness_n_per_m = 3.0e4

[load]
force_n = 180.0
stiffness_n_per_m = {spring}

[hysteresis]
kind = "{'prandtl-ishlinskii' if hysteresis else 'none'}"
radius_pa = 4.0e4
spread = 0.6
plays = 8

[creep]
up_fraction = 0.2
up_tau_s = 1.0

[regulator]
dead_band_v = 0.55
gain_pa_per_v = 6.1e4
p_max_pa = 5.6e5
up_dead_time_s = 0.05
up_tau_fast_s = 0.06
up_tau_slow_s = 0.7
up_weight_fast = 0.9
down_dead_time_s = 0.09
down_tau_fast_s = 0.08
down_tau_slow_s = 1.1
down_weight_fast = 0.6

[unknowns]
"load.force_n" = [1.0, 2000.0]
"""
    p = tmp_path / "fitted_gaylord.toml"
    p.write_text(head + body)
    return p


def test_gaylord_rig_maps_exactly(tmp_path):
    path = _gaylord_rig(tmp_path)
    m = rig_plant_mapping(path)
    p = m.params
    assert m.plant == "hysteretic-muscle" and m.base == "hysteretic-dmsp10"
    assert m.projection == {}                       # same muscle model: nothing projected
    for k, v in (("regulator.dead_band_v", 0.55), ("regulator.gain_pa_per_v", 6.1e4), ("regulator.p_max_pa", 5.6e5),
                 ("regulator.up_dead_time_s", 0.05), ("regulator.down_tau_slow_s", 1.1),
                 ("regulator.down_weight_fast", 0.6), ("hysteresis.radius_pa", 4e4), ("hysteresis.spread", 0.6),
                 ("muscle.rest_length_m", 0.25), ("muscle.braid_stiffness_n_per_m", 3e4)):
        assert p[k] == pytest.approx(v), k
    assert p["load.mass_kg"] == pytest.approx(180.0 / 9.81)
    rig = load_rig(path)
    l0, L, n = rig.geometry()
    assert p["muscle.thread_length_m"] == pytest.approx(L) and p["muscle.turns"] == pytest.approx(n)
    # the plant's quasi-static stroke is the rig's (same equation, two implementations)
    pg, l_rig = equilibrium_table(rig, 5.6e5, 50)
    l_pl = equilibrium_length(pg, 180.0, L, n, l0, 3e4)
    assert np.max(np.abs(l_pl - l_rig)) < 1e-7
    # the set's controller, scenario and tuning box are kept; creep is said to be missing
    assert p["scenario.setpoint"] == 0.02 and p["controller.rate_hz"] == 1000.0
    assert p.extra["tuning"]["bounds"]["kp"] == [0.0, 300.0]
    assert any("creep" in s for s in m.not_represented)
    assert p.extra["fitted_rig"]["plant"] == "hysteretic-muscle"


def test_without_hysteresis_the_regulator_plant_and_spring_is_reported(tmp_path):
    m = rig_plant_mapping(_gaylord_rig(tmp_path, hysteresis=False, spring=500.0))
    assert m.plant == "regulator-muscle" and m.base == "regulator-dmsp10"
    assert any("spring" in s for s in m.not_represented)


def test_elastic_rig_is_projected_with_its_residual():
    m = rig_plant_mapping(RIG_A)       # the shipped (unfitted) description: an elastic muscle model
    pr = m.projection
    assert pr["rig_model"] == "elastic"
    assert set(pr["fields"]) == {"muscle.thread_length_m", "muscle.turns", "muscle.braid_stiffness_n_per_m"}
    # the projection is far better than copying the geometry, and its error is reported, not hidden
    assert pr["rms_m"] < 0.25 * pr["direct_mapping_rms_m"]
    assert 0.0 < pr["rms_m"] <= pr["max_m"]
    rig = load_rig(RIG_A)
    pg, l_rig = equilibrium_table(rig, rig.get("regulator.p_max_pa"), 121)
    p = m.params
    l_pl = equilibrium_length(pg, rig.get("load.force_n"), p["muscle.thread_length_m"], p["muscle.turns"],
                              0.25, p["muscle.braid_stiffness_n_per_m"])
    e = (l_pl[0] - l_pl) - (l_rig[0] - l_rig)
    assert math.sqrt(np.mean(e ** 2)) == pytest.approx(pr["rms_m"], rel=1e-6)


def _pressure_rig(tmp_path: Path) -> Path:
    text = RIG_A.read_text().replace('drive = "regulator"', 'drive = "pressure"').replace(
        'outputs = ["position", "pressure"]', 'outputs = ["position"]')
    p = tmp_path / "pressure_rig.toml"
    p.write_text(text)
    return p


def test_unmappable_drive_and_unreachable_setpoint(tmp_path):
    with pytest.raises(ConfigError, match="plant.drive"):
        rig_plant_mapping(_pressure_rig(tmp_path))
    with pytest.raises(ConfigError, match="scenario.setpoint"):
        load_rig_params(_gaylord_rig(tmp_path), {"scenario.setpoint": 0.5})


def test_valve_rig_maps_onto_pam_valves(tmp_path):
    m = rig_plant_mapping(RIG_B)          # the shipped rig B description (its start values)
    p, rig = m.params, load_rig(RIG_B)
    assert m.plant == "pam-valves" and p["load.type"] == "mass_spring"
    l0, L, n = rig.geometry()
    W, kl, kb = rig.get("load.force_n"), rig.get("load.stiffness_n_per_m"), rig.get("muscle.braid_stiffness_n_per_m")
    assert p["muscle.thread_length_m"] == pytest.approx(L) and p["muscle.turns"] == pytest.approx(n)
    assert p["supply.gauge_pressure_pa"] == rig.get("valves.supply_pressure_pa")
    assert p["valve.sonic_conductance_m3_per_s_pa"] == rig.get("valves.fill_conductance_m3_per_s_pa")
    assert p["valve.critical_pressure_ratio"] == rig.get("valves.critical_pressure_ratio")
    # vented equilibrium: braid stretch holds the load; the weight is the rig's load at that length
    l_init = p["muscle.initial_length_m"]
    assert kb * (l_init - l0) == pytest.approx(W + kl * (l0 - l_init), rel=1e-9)
    assert p["load.mass_kg"] * p["load.gravity_m_per_s2"] == pytest.approx(W + kl * (l0 - l_init), rel=1e-12)
    assert p["load.spring_n_per_m"] == kl
    # Table 1's 20 mm is out of this rig's reach: half the reachable stroke, and it says so
    assert 0.0 < p["scenario.setpoint"] < m.reachable_stroke_m < 0.02
    assert p["scenario.setpoint"] == pytest.approx(0.5 * m.reachable_stroke_m)
    assert any("dead time" in x for x in m.not_represented)      # rig B's 50 ms start value
    assert any("no [fitted] table" in x for x in m.notes)         # an unfitted description says so
    assert p.extra["labels"]["thesis_gains"] is False
    emp = tmp_path / "emp.toml"
    emp.write_text(RIG_B.read_text().replace("[valves]\n", '[valves]\nlaw = "empirical"\n'))
    with pytest.raises(ConfigError, match="valves.law"):
        rig_plant_mapping(emp)


def _pamtune(*args, cwd):
    return subprocess.run([sys.executable, "-m", "pamtune", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=400)


def _tune_and_simulate(fitted: Path, tmp_path: Path) -> dict:
    r = _pamtune("tune", fitted, "--budget", "30", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["evaluations"] == 30 and out["failed"] < 30
    assert out["bounds"] == {"kp": [0.0, 300.0], "ki": [0.0, 1000.0], "kd": [0.0, 5.0]}    # the set's box
    assert out["fitted_rig"]["plant"] in ("hysteretic-muscle", "regulator-muscle")
    assert math.isfinite(out["noise_free_objective"]) and out["thesis"] == []
    g = out["recommended"]
    r = _pamtune("simulate", fitted, "--kp", g["kp"], "--ki", g["ki"], "--kd", g["kd"], "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["metrics"]["iae"] == pytest.approx(out["noise_free_objective"], rel=1e-9)   # the same plant
    return out


def test_cli_tune_a_fitted_rig_file(tmp_path):
    out = _tune_and_simulate(_gaylord_rig(tmp_path), tmp_path)
    assert out["fitted_rig"]["projection"] == {}


@need_real
def test_cli_fit_then_tune_rig_a_end_to_end(tmp_path):
    fitted = tmp_path / "fitted_a.toml"
    r = _pamtune("fit", "dynamic", STAIR, "--config", RIG_A, "--part", "cycle:1", "--starts", "1", "--out", fitted,
                 cwd=tmp_path)
    assert r.returncode in (0, 3), r.stderr
    assert "trusted = " in fitted.read_text()          # the verdict travels with the file
    out = _tune_and_simulate(fitted, tmp_path)
    assert out["fitted_rig"]["projection"]["rig_model"] == "elastic"
    assert out["fitted_rig"]["projection"]["rms_m"] < 0.003


@need_real
def test_cli_fit_then_tune_rig_b_says_the_fit_is_not_trusted(tmp_path):
    aarl = REAL / "aarl_muscle_sensory_S001P001.TXT"
    fitted = tmp_path / "fitted_b.toml"
    r = _pamtune("fit", "dynamic", aarl, "--config", RIG_B, "--part", "phase:fill", "--starts", "1", "--out", fitted,
                 cwd=tmp_path)
    assert r.returncode == 3                                   # rig B's fill cannot tell everything
    r = _pamtune("tune", fitted, "--budget", "30", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["fitted_rig"]["plant"] == "pam-valves" and out["fitted_rig"]["fit_trusted"] is False
    assert out["bounds"] == {"kp": [0.0, 5000.0], "ki": [0.0, 4000.0], "kd": [0.0, 20.0]} and out["thesis"] == []
    r = _pamtune("tune", fitted, "--budget", "30", cwd=tmp_path)
    assert "NOT trusted" in r.stdout


def test_cli_errors_are_one_line(tmp_path):
    r = _pamtune("simulate", _gaylord_rig(tmp_path), "--setpoint", "0.5", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--setpoint" in r.stderr
    r = _pamtune("tune", _pressure_rig(tmp_path), "--budget", "5", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "plant.drive" in r.stderr
    r = _pamtune("tune", _gaylord_rig(tmp_path), "--budget", "5", "--noise", "0.001", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--noise" in r.stderr


def test_demo_real_section_is_skipped_without_the_data(tmp_path, monkeypatch):
    from pamtune.report.demo import run_demo

    monkeypatch.setenv("PAMTUNE_REAL_DATA", str(tmp_path / "nowhere"))
    rep = run_demo(tmp_path / "demo", steps=("real",), progress=False)
    text = (tmp_path / "demo" / "README.md").read_text()
    assert "From a real recording to tuned gains" in text and "Skipped" in text
    assert "skipped" in rep.facts["real_rig"]


@need_real
def test_demo_real_section_fits_validates_and_tunes(tmp_path, monkeypatch):
    from pamtune.report.demo import run_demo

    monkeypatch.setenv("PAMTUNE_REAL_DATA", str(REAL))
    rep = run_demo(tmp_path / "demo", steps=("real",), progress=False)
    f = rep.facts["real_rig"]
    assert f["validation_position_nrmse"] < 0.03            # issue 13's target, on a cycle not fitted
    assert f["trusted"] and f["plant"] == "hysteretic-muscle"
    assert math.isfinite(f["iae_tuned"]) and math.isfinite(f["iae_own"])
    assert (tmp_path / "demo" / "real_rig.png").stat().st_size > 10_000
    assert "Skipped" not in (tmp_path / "demo" / "README.md").read_text()
