"""The core commands as a user runs them: a real `pamtune` process, JSON out, clear errors."""
import json
import subprocess
import sys

import pytest

import pamtune


def run(*args, ok=True):
    p = subprocess.run([sys.executable, "-m", "pamtune", *args], capture_output=True, text=True, timeout=300)
    if ok:
        assert p.returncode == 0, p.stderr
    return p


def test_help_everywhere():
    out = run("--help").stdout
    for cmd in ("simulate", "params", "demo"):
        assert cmd in out
        assert "usage" in run(cmd, "--help").stdout


def test_simulate_json_and_plot(tmp_path):
    png, csv = tmp_path / "step.png", tmp_path / "step.csv"
    p = run("simulate", "thesis-table1", "--kp", "778.1981", "--ki", "33.0148", "--kd", "16.2071",
            "--duration", "1", "--plot", str(png), "--csv", str(csv), "--json")
    d = json.loads(p.stdout)
    assert d["gains"] == {"kp": 778.1981, "ki": 33.0148, "kd": 16.2071}
    direct = pamtune.simulate("thesis-table1", kp=778.1981, ki=33.0148, kd=16.2071, duration_s=1.0)
    assert d["metrics"]["iae"] == pytest.approx(direct.metrics["iae"], rel=1e-12)
    assert png.stat().st_size > 10_000
    header = next(ln for ln in csv.read_text().splitlines() if not ln.startswith("#")).split(",")
    assert "time_s" in header and "position_m" in header and "pressure_gauge_pa" in header


def test_simulate_config_file_and_overrides(tmp_path):
    cfg = tmp_path / "mine.toml"
    cfg.write_text('base = "thesis-table1"\n[supply]\ngauge_pressure_pa = 4e5\n[scenario]\nduration_s = 0.5\n')
    a = json.loads(run("simulate", str(cfg), "--json").stdout)
    b = json.loads(run("simulate", str(cfg), "--set", "supply.gauge_pressure_pa=6e5", "--json").stdout)
    assert a["metrics"]["max_pressure_pa"] < b["metrics"]["max_pressure_pa"] <= 6e5
    assert a["status"] == "ok"


@pytest.mark.parametrize("args,needle", [
    (("simulate", "nope.toml"), "config"),
    (("simulate", "--set", "valve.C=1"), "valve.C"),
    (("simulate", "--set", "muscle.turns=-3"), "muscle.turns"),
    (("simulate", "--set", "oops"), "SECTION.NAME=VALUE"),
    (("params", "show", "thesis-table1", "--section", "gases"), "--section"),
])
def test_errors_are_one_clear_line(args, needle):
    p = run(*args, ok=False)
    assert p.returncode == 2
    assert needle in p.stderr and "Traceback" not in p.stderr
    j = run(*args, "--json", ok=False)
    assert needle in json.loads(j.stdout)["error"]


def test_params_list_show_write_round_trip(tmp_path):
    names = [s["name"] for s in json.loads(run("params", "list", "--json").stdout)["sets"]]
    assert {"thesis-table1", "thesis-arm"} <= set(names)
    shown = json.loads(run("params", "show", "thesis-arm", "--json").stdout)
    units = {f["key"]: f["unit"] for f in shown["fields"]}
    assert units["load.inertia_kg_m2"] == "kg m^2"
    assert all(f["reason"] for f in shown["fields"] if f["key"] in ("supply.gauge_pressure_pa", "muscle.damping_n_s_per_m"))
    out = tmp_path / "arm.toml"
    run("params", "write", "thesis-arm", str(out))
    assert dict(pamtune.load_params(out)) == dict(pamtune.load_params("thesis-arm"))
    text = run("params", "show", "thesis-table1", "--reasons").stdout
    assert "why:" in text and "N s/m" in text


def test_demo_writes_a_report(tmp_path):
    out = tmp_path / "rep"
    d = json.loads(run("demo", "--out", str(out), "--steps", "thesis", "--json").stdout)
    readme = (out / "README.md").read_text()
    assert "Table 2" in readme and "778.2" in readme
    for f in d["files"].values():
        assert (out / f).is_file()
    assert len(d["facts"]["thesis_gains"]) == 8
    bad = run("demo", "--steps", "thesis,nothing", ok=False)
    assert bad.returncode == 2 and "steps" in bad.stderr
