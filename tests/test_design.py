"""Muscle sizing: designs meet their own requirements, nothing-fits names the binding one, MRI."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import pamtune
from pamtune.design import sizing
from pamtune.design.materials import MRI_CLASSES, catalogue, zone4_reasons
from pamtune.errors import ConfigError
from pamtune.models.geometry import diameter

REPO = Path(__file__).resolve().parents[1]


def _req(**kw):
    base = dict(force_n=200.0, force_contraction=0.2, pressure_max_pa=6e5, length_max_m=0.3,
                stroke=0.25, diameter_max_m=0.03)
    base.update(kw)
    return sizing.Requirements(**base)


@pytest.mark.parametrize("model", ["gaylord", "klute-hannaford"])
def test_designs_meet_their_requirements_when_re_evaluated(model):
    req = _req()
    res = sizing.design(req, model=model, top=5)
    assert res.feasible and len(res.designs) == 5
    for d in res.designs:
        m = sizing.candidate_model(d, model)  # the scalar StaticForceModel, not the search code
        l0 = d["rest_length_m"]
        assert l0 <= req.length_max_m
        assert float(m.force(req.pressure_max_pa, l0 * (1 - req.force_contraction))) >= req.force_n * (1 - 1e-6)
        # at the required stroke the muscle still pulls the load
        assert float(m.force(req.pressure_max_pa, l0 * (1 - req.stroke))) >= req.stroke_load_n * (1 - 1e-6)
        # envelope: diameter at free contraction (zero tension at p_max)
        lg = np.linspace(0.3 * l0, l0, 20001)
        l_free = lg[np.argmax(m.force(req.pressure_max_pa, lg) > 0)]
        g = d["muscle"]
        d_env = float(diameter(l_free, g["thread_length_m"], g["turns"]))
        assert d_env <= req.diameter_max_m * 1.001
        # geometry is self-consistent: L cos(theta0) = l0 and pi D0 n = L sin(theta0)
        th = math.radians(d["rest_braid_angle_deg"])
        assert g["thread_length_m"] * math.cos(th) == pytest.approx(l0)
        assert math.pi * d["rest_diameter_m"] * g["turns"] == pytest.approx(g["thread_length_m"] * math.sin(th))
        assert d["braid_safety_factor"] >= req.safety_factor
        assert g["braid_stiffness_n_per_m"] > 0


def test_ranking_by_size_and_margin():
    by_size = sizing.design(_req(), top=10).designs
    env = [d["envelope_diameter_m"] for d in by_size]
    assert env == sorted(env)
    by_margin = sizing.design(_req(), top=10, rank="margin").designs
    mg = [d["force_margin"] for d in by_margin]
    assert mg == sorted(mg, reverse=True)


def test_absolute_stroke_searches_rest_lengths():
    res = sizing.design(_req(stroke=None, stroke_m=0.06, length_max_m=0.4), top=3)
    assert res.feasible
    for d in res.designs:
        assert d["stroke_under_load_m"] >= 0.06 * (1 - 1e-6)
    assert min(d["rest_length_m"] for d in res.designs) < 0.4


def test_stroke_beyond_ideal_limit_names_it():
    res = sizing.design(_req(stroke=0.45))
    assert not res.feasible and res.designs == []
    assert any("exceeds the ideal McKibben limit 42.3 %" in b for b in res.binding)


def test_stroke_below_limit_but_unreachable_under_load():
    res = sizing.design(_req(stroke=0.40, diameter_max_m=None))
    assert not res.feasible
    msg = [b for b in res.binding if b.startswith("stroke:")]
    assert msg and "< required 40.0 %" in msg[0]
    best = float(msg[0].split("is ")[1].split(" %")[0])
    assert 30 < best < 40


def test_diameter_binds():
    res = sizing.design(_req(diameter_max_m=0.012))
    assert not res.feasible
    assert any(b.startswith("diameter:") for b in res.binding), res.binding


def test_force_binds():
    res = sizing.design(_req(force_n=5000.0, stroke=0.1, load_n=100.0))
    assert not res.feasible
    assert any(b.startswith("force:") for b in res.binding), res.binding
    # force and stroke under the same 5 kN load: the pair binds and both are reported
    res = sizing.design(_req(force_n=5000.0, stroke=0.1))
    assert not res.feasible
    assert "force + stroke" in res.binding[0]
    assert any(b.startswith("force:") for b in res.binding) and any(b.startswith("stroke:") for b in res.binding)


def test_mri_zone4_rejects_conductive_and_ferromagnetic_parts():
    res = sizing.design(_req(mri_zone4=True), fitting="brass")
    assert not res.feasible
    assert any("fitting" in b and "conductive" in b for b in res.binding)
    assert sizing.design(_req(mri_zone4=False), fitting="brass").feasible
    res = sizing.design(_req(mri_zone4=True))
    assert res.feasible
    for d in res.designs:
        assert set(d["mri_classes"].values()) == {"MR Safe"}
    assert "fitting:stainless-17-4ph" in res.rejected_materials
    assert "ferromagnetic" in res.rejected_materials["fitting:stainless-17-4ph"]
    assert "braid:carbon" in res.rejected_materials


def test_catalogue_consistency():
    cat = catalogue()
    assert {"nylon", "aramid", "fibreglass", "pet"} <= set(cat["braid"])
    assert {"latex", "silicone"} <= set(cat["bladder"])
    assert {"pom", "peek", "nylon", "aluminium", "brass"} <= set(cat["fitting"])
    for role in cat.values():
        for m in role.values():
            assert m.mri_class in MRI_CLASSES
            if m.ferromagnetic:
                assert m.mri_class == "MR Unsafe"
            if m.conductive or m.ferromagnetic:
                assert m.mri_class != "MR Safe" and zone4_reasons(m)
            else:
                assert m.mri_class == "MR Safe" and not zone4_reasons(m)


def test_bad_requirements():
    with pytest.raises(ConfigError, match="--stroke"):
        _req(stroke=1.5)
    with pytest.raises(ConfigError, match="--model"):
        sizing.design(_req(), model="tondu-lopez")
    with pytest.raises(ConfigError, match="--fitting"):
        sizing.design(_req(), fitting="wood")


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "pamtune", *args], capture_output=True, text=True,
                          cwd=REPO, timeout=120)


def test_cli_design_json_plot_and_toml(tmp_path):
    png, toml = tmp_path / "chart.png", tmp_path / "m.toml"
    r = _cli("design", "--force", "200N@20%", "--pressure-max", "6bar", "--stroke", "25%",
             "--length-max", "0.3m", "--diameter-max", "30mm", "--mri-zone4", "--top", "3",
             "--plot", str(png), "--out", str(toml), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["feasible"] and len(out["designs"]) == 3
    assert png.stat().st_size > 10_000
    doc = tomllib.loads(toml.read_text())
    assert set(doc["muscle"]) == {"rest_length_m", "initial_length_m", "thread_length_m", "turns",
                                  "braid_stiffness_n_per_m"}
    assert doc["muscle"] == pytest.approx(out["designs"][0]["muscle"])
    # the written file is a parameter set every other command can load
    p = pamtune.load_params(toml)
    assert p["muscle.turns"] == pytest.approx(doc["muscle"]["turns"]) and p["supply.gauge_pressure_pa"] == 6e5


@pytest.mark.parametrize("model", ["gaylord", "klute-hannaford"])
def test_design_meets_its_requirements_when_simulated(model, tmp_path):
    """Closed-loop simulation of the written design, supply at p_max, hanging the required load
    (200 N) and asked for an unreachable contraction (the fill valve saturates): the muscle must
    settle at a contraction of at least the required stroke (25 %) and force contraction (20 %).
    The simulator's muscle is eq. 3.10 plus braid stiffness (no bladder), so for ``gaylord`` its
    equilibrium is the design's own predicted stroke; the bladder of ``klute-hannaford`` only
    shortens the stroke, so there the simulation is an upper bound."""
    req = _req()
    res = sizing.design(req, model=model, top=1)
    d = res.designs[0]
    p = pamtune.load_params(sizing.write_design_toml(res, tmp_path / "m.toml")).replace({
        "load.mass_kg": req.stroke_load_n / 9.8, "load.gravity_m_per_s2": 9.8, "load.spring_n_per_m": 0.0,
        "muscle.damping_n_s_per_m": 2000.0, "controller.kp": 1e3, "controller.ki": 0.0, "controller.kd": 0.0})
    l0 = d["rest_length_m"]
    r = pamtune.simulate(p, duration_s=3.0, setpoint=0.45 * l0)
    assert r.status == "ok"
    y = r.signals["y"]
    assert abs(y[-1] - y[-100]) < 1e-5                                        # settled
    assert r.signals["pressure_gauge_pa"][-1] == pytest.approx(req.pressure_max_pa, rel=1e-3)
    assert y[-1] / l0 >= max(req.stroke, req.force_contraction)
    if model == "gaylord":
        assert y[-1] == pytest.approx(d["stroke_under_load_m"], abs=2e-4)
    else:
        assert y[-1] >= d["stroke_under_load_m"]


def test_cli_design_nothing_fits():
    r = _cli("design", "--force", "200N@20%", "--pressure-max", "6bar", "--stroke", "45%",
             "--length-max", "0.3m")
    assert r.returncode == 1
    assert "exceeds the ideal McKibben limit 42.3 %" in r.stdout
    r = _cli("design", "--force", "200 parsecs", "--pressure-max", "6bar", "--length-max", "0.3m", "--json")
    assert r.returncode == 2 and json.loads(r.stdout)["type"] == "ConfigError"
