"""Bounds, units and labels belong to the parameter set (issue 10, item 15)."""
import json
import subprocess
import sys

import pytest

from pamtune.errors import ConfigError
from pamtune.params import available_sets, load_params
from pamtune.params.labels import field_rows, labels_for


def run(*args, ok=True):
    p = subprocess.run([sys.executable, "-m", "pamtune", *args], capture_output=True, text=True, timeout=600)
    if ok:
        assert p.returncode == 0, p.stderr
    return p


def test_each_set_resolves_its_own_labels_and_box():
    arm, t1 = labels_for(load_params("thesis-arm")), labels_for(load_params("thesis-table1"))
    assert arm.output_label == "angle [deg]" and t1.output_label == "position [m]"
    assert arm.objective_label("iae") == "IAE [deg s]" and t1.objective_label("ise") == "ISE [m^2 s]"
    assert arm.bounds == {"kp": (0.0, 0.01), "ki": (0.0, 0.002), "kd": (0.0, 0.004)}
    assert t1.bounds["kp"] == (0.0, 5000.0)
    assert not arm.thesis_gains and t1.thesis_gains
    # the set's gains lie inside its own box
    p = load_params("thesis-arm")
    for k, (lo, hi) in arm.bounds.items():
        assert lo <= p[f"controller.{k}"] <= hi


@pytest.mark.parametrize("name", available_sets())
def test_no_placeholder_units(name):
    """Every unit is resolved for the set: no `1/unit`, no `m or deg`."""
    for r in field_rows(load_params(name)):
        assert "unit" not in r["unit"] and " or " not in r["unit"], r


def test_arm_reasons_do_not_cite_table2():
    shown = json.loads(run("params", "show", "thesis-arm", "--json").stdout)
    f = {r["key"]: r for r in shown["fields"]}
    for k in ("controller.kp", "controller.ki", "controller.kd"):
        assert "Table 2" not in f[k]["reason"] and "random" in f[k]["reason"], f[k]
    assert f["controller.kp"]["unit"] == "1/deg" and f["controller.kd"]["unit"] == "s/deg"
    assert shown["labels"]["bounds"]["kp"] == [0.0, 0.01]
    t1 = {r["key"]: r for r in json.loads(run("params", "show", "thesis-table1", "--json").stdout)["fields"]}
    assert t1["controller.kp"]["unit"] == "1/m" and t1["scenario.setpoint"]["unit"] == "m"


def test_write_keeps_labels(tmp_path):
    out = tmp_path / "arm.toml"
    run("params", "write", "thesis-arm", str(out))
    a, b = labels_for(load_params(out)), labels_for(load_params("thesis-arm"))
    assert a == b


def test_user_box_and_bad_tables(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('base = "thesis-table1"\n[tuning]\nbounds = {kp = [0, 100], ki = [0, 10], kd = [0, 1]}\n')
    assert labels_for(load_params(cfg)).bounds["kp"] == (0.0, 100.0)
    cfg.write_text('base = "thesis-table1"\n[tuning]\nbounds = {kp = [5, 1]}\n')
    with pytest.raises(ConfigError, match="tuning.bounds.kp"):
        labels_for(load_params(cfg))
    cfg.write_text('base = "thesis-table1"\n[labels]\ncolour = "red"\n')
    with pytest.raises(ConfigError, match="labels.colour"):
        labels_for(load_params(cfg))


def test_tune_uses_the_sets_box():
    """`pamtune tune thesis-arm` without --bounds searches the arm's box (duty per degree), not
    the Table 1 box (kp up to 5000 per metre), and compares with no Table 1 gains."""
    d = json.loads(run("tune", "thesis-arm", "--budget", "6", "--batch", "6", "--duration", "0.5",
                       "--optimizer", "random", "--json").stdout)
    assert d["bounds"]["kp"] == [0.0, 0.01]
    assert 0.0 <= d["recommended"]["kp"] <= 0.01
    assert d["thesis"] == []


def test_tune_api_uses_the_sets_box():
    from pamtune.study import tune
    p = load_params("thesis-arm").replace({"scenario.duration_s": 0.5})
    r = tune(p, budget=4, batch=4, optimizer="random")
    assert r.to_dict()["bounds"]["kp"] == [0.0, 0.01]


def test_arm_demo_report_speaks_degrees(tmp_path):
    out = tmp_path / "rep"
    cfg = tmp_path / "arm.toml"
    cfg.write_text('base = "thesis-arm"\n[scenario]\nduration_s = 1.0\n')
    run("demo", "--config", str(cfg), "--out", str(out), "--steps", "thesis,spread")
    text = (out / "README.md").read_text()
    assert "angle [deg]" in text and "IAE [deg s]" in text
    assert "[m s]" not in text and "Table 1 model" not in text and "kp in [0, 5000]" not in text
    assert "kp in [0, 0.01] 1/deg" in text
