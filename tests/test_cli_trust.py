"""Results that cannot be trusted are flagged, physical limits are checked, and commands fit
together (issue 10, items 18 and 19). Real `pamtune` processes."""
import json
import tomllib
import subprocess
import sys

import pytest

from pamtune.ident import static_fit as sf
from pamtune.params import load_params


def run(*args):
    return subprocess.run([sys.executable, "-m", "pamtune", *args], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def sim_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("sim") / "step.csv"
    p = run("simulate", "--duration", "0.3", "--csv", str(path))
    assert p.returncode == 0, p.stderr
    return path


def test_fit_static_underdetermined_and_unphysical(tmp_path):
    """3 rows for the 7 parameters of the elastic model: the fit interpolates (0 % error, std
    errors ~1e-17, a negative bladder stiffness); it must say so and exit non-zero."""
    data = sf.packaged_festo_map()
    rows = [i for i in range(len(data.force_n)) if data.force_n[i] > 0][19:80:20]
    csv = tmp_path / "few.csv"
    csv.write_text("gauge_pressure_pa,muscle_length_m,force_n\n" + "".join(
        f"{float(data.pressure_pa[i])!r},{float(data.length_m[i])!r},{float(data.force_n[i])!r}\n" for i in rows))
    p = run("fit", "static", str(csv), "--model", "elastic")
    assert p.returncode == 3, p.stderr
    assert "underdetermined: 3 training rows for 7 free parameters" in p.stderr
    assert "Traceback" not in p.stderr
    out = tmp_path / "fit.toml"
    j = run("fit", "static", str(csv), "--model", "elastic", "--json", "--out", str(out))
    d = json.loads(j.stdout)
    assert j.returncode == 3 and d["trusted"] is False and d["rank_deficient"] is True
    assert all(v is None for v in d["stderr"].values())  # NaN -> null: no fake 1e-17
    rec = tomllib.loads(out.read_text())["fit"]
    assert rec["trusted"] is False and any("underdetermined" in m for m in rec["problems"])


def test_fit_static_good_fit_is_trusted():
    data = sf.packaged_festo_map()
    fit = sf.fit_static("elastic", data, sf.parse_selection("every-other", data, "pressure"), n_starts=2)
    assert fit.trusted, fit.problems
    assert fit.model.params["bladder_stiffness_n_per_m"] >= 0


def test_unphysical_sign_is_flagged():
    """A fit forced to a negative bladder stiffness (bounds) is flagged although it has rows to spare."""
    data = sf.packaged_festo_map()
    fit = sf.fit_static("elastic", data, bounds={"bladder_stiffness_n_per_m": (-2000.0, -1000.0)}, n_starts=1)
    assert any("unphysical bladder_stiffness_n_per_m" in m for m in fit.problems)


def test_simulate_csv_is_a_recording_fit_dynamic_reads(sim_csv):
    """`simulate --csv` writes units, %.9g numbers and the columns `fit dynamic` reads; fitting
    the damping on it gives back the simulated value."""
    text = sim_csv.read_text()
    lines = text.splitlines()
    assert "# unit = m" in lines and "# kp = 800.0" in lines
    assert any(ln.startswith("# columns: time_s [s]") for ln in lines)
    header = next(ln for ln in lines if not ln.startswith("#"))
    assert header.startswith("time_s,setpoint_m,position_m,pressure_gauge_pa,u")
    cells = [c for ln in lines[lines.index(header) + 1:] for c in ln.split(",")]
    assert len(cells) > 1000 and all(c == "nan" or f"{float(c):.9g}" == c for c in cells)  # %.9g, not 19 digits
    p = run("fit", "dynamic", str(sim_csv), "--fit", "muscle.damping_n_s_per_m", "--starts", "1", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["estimates"]["muscle.damping_n_s_per_m"] == pytest.approx(100.0, rel=1e-4)
    assert d["trusted"] and d["problems"] == []


def test_fit_dynamic_without_a_step_is_refused(sim_csv, tmp_path):
    """The set-point never changes: refused before any simulation, one line, exit 2."""
    bad = tmp_path / "nostep.csv"
    bad.write_text("".join(ln + "\n" for ln in sim_csv.read_text().splitlines()
                           if not ln.startswith("0,") and "step_time_s" not in ln))
    p = run("fit", "dynamic", str(bad), "--fit", "muscle.damping_n_s_per_m")
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert "no set-point step" in p.stderr and p.stdout == ""


def test_fit_dynamic_model_that_does_not_fit_is_flagged(tmp_path):
    """Recorded at 3 bar, fitted with 6 bar and only the valve time free: chi-square ~1e5."""
    csv = tmp_path / "three_bar.csv"
    assert run("simulate", "--duration", "0.3", "--set", "supply.gauge_pressure_pa=3e5", "--csv", str(csv)).returncode == 0
    out = tmp_path / "fitted.toml"
    p = run("fit", "dynamic", str(csv), "--fit", "valve.switching_time_s", "--noise", "2e-5", "--starts", "1",
            "--out", str(out))
    assert p.returncode == 3, p.stderr
    assert "does not explain the recording" in p.stderr and "Traceback" not in p.stderr
    verdict = load_params(out).extra["fit"]["verdict"]  # the written set says so too, and still loads
    assert verdict["trusted"] is False and verdict["problems"]


@pytest.mark.parametrize("args,needle", [
    (("simulate", "--setpoint", "5"), "L/sqrt(3)"),
    (("simulate", "--set", "scenario.setpoint=5"), "scenario.setpoint"),
    (("simulate", "thesis-arm", "--setpoint", "400"), "deg"),
    (("design", "--force", "200N@20%", "--pressure-max", "600bar", "--stroke", "25%", "--length-max", "0.3m"),
     "16 bar"),
])
def test_physical_limits(args, needle):
    p = run(*args)
    assert p.returncode == 2 and needle in p.stderr and p.stderr.count("\n") == 1, p.stderr


def test_unreachable_setpoints_in_schedule_and_tune(tmp_path):
    p = run("schedule", "thesis-table1", "--setpoints", "0.01,5")
    assert p.returncode == 2 and "--setpoints" in p.stderr and p.stderr.count("\n") == 1, p.stderr
    cfg = tmp_path / "far.toml"
    cfg.write_text('base = "thesis-table1"\n[scenario]\nsetpoint = 0.5\n')
    p = run("tune", str(cfg), "--budget", "2")
    assert p.returncode == 2 and "scenario.setpoint" in p.stderr and p.stderr.count("\n") == 1, p.stderr
