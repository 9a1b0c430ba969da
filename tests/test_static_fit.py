"""Static fitting: data loader errors, parameter recovery, real Festo map, CLI subprocesses."""
from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import pamtune

from pamtune.errors import ConfigError, DataError
from pamtune.ident import static_fit as sf
from pamtune.models.force_models import get_model

REPO = Path(__file__).resolve().parents[1]
SHARED_MAP = REPO.parent / "shared" / "data" / "festo_dmsp20_300_force_map.csv"
PACKAGED_MAP = REPO / "src" / "pamtune" / "data" / "festo_dmsp20_300_force_map.csv"


@pytest.fixture(scope="module")
def festo():
    return sf.packaged_festo_map()


def test_packaged_map_is_the_shared_reference_data(festo):
    assert len(festo) == 126 and festo.max_force_n == pytest.approx(1653.5)
    assert festo.pressures.size == 21 and festo.lengths.size == 6
    if SHARED_MAP.is_file():  # CI puts shared/ beside the clone
        assert SHARED_MAP.read_bytes() == PACKAGED_MAP.read_bytes()


# ---------------------------------------------------------------- loader errors
def _write(tmp_path, text, name="m.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, pattern", [
    ("gauge_pressure_pa,force_n\n1e5,10\n", r"missing column\(s\) muscle_length_m"),
    ("gauge_pressure_atm,muscle_length_m,force_n\n1,0.3,10\n", r"column 'gauge_pressure_atm': unknown pressure unit 'atm'"),
    ("gauge_pressure_pa,muscle_length_m,force_n\n1e5,0.3,10\n2e5,nan,20\n", r"row 3, column 'muscle_length_m': value 'nan' is not finite"),
    ("gauge_pressure_pa,muscle_length_m,force_n\n-1e5,0.3,10\n", r"row 2, column 'gauge_pressure_pa': negative pressure -100000"),
    ("gauge_pressure_pa,muscle_length_m,force_n\n1e5,0.3,ten\n", r"row 2, column 'force_n': non-numeric value 'ten'"),
    ("gauge_pressure_pa,muscle_length_m,force_n\n1e5,0.3\n", r"row 2, column 'force_n': missing value"),
    ("gauge_pressure_pa,muscle_length_m,force_n\n1e5,0,3\n", r"length 0 must be > 0"),
    ("gauge_pressure_pa,muscle_length_m,force_n\n", r"no data rows"),
    ("", r"empty file"),
])
def test_loader_errors_name_column_row_value(tmp_path, text, pattern):
    with pytest.raises(DataError, match=pattern):
        sf.load_force_map(_write(tmp_path, text))


def test_loader_converts_units(tmp_path):
    a = sf.load_force_map(_write(tmp_path, "gauge_pressure_bar,muscle_length_mm,force_kn\n2.5,296,0.5\n"))
    assert a.pressure_pa[0] == pytest.approx(2.5e5)
    assert a.length_m[0] == pytest.approx(0.296)
    assert a.force_n[0] == pytest.approx(500.0)


def test_selection_parsing(festo):
    eo = sf.parse_selection("every-other", festo, "pressure")
    assert set(np.unique(festo.pressure_pa[eo])) == set(festo.pressures[::2])
    eo1 = sf.parse_selection("every-other:1", festo, "pressure")
    assert not (eo & eo1).any() and (eo | eo1).all()
    low = sf.parse_selection("0..3.75bar", festo, "pressure")
    assert festo.pressure_pa[low].max() == 375000 and festo.pressure_pa[~low].min() == 450000
    two = sf.parse_selection("1.1bar, 675000", festo, "pressure")
    assert set(np.unique(festo.pressure_pa[two])) == {110000.0, 675000.0}
    ls = sf.parse_selection("0.25m..0.3m", festo, "length")
    assert festo.length_m[ls].min() == pytest.approx(0.25)
    with pytest.raises(ConfigError, match="one of the data's levels"):
        sf.parse_selection("1bar", festo, "pressure")


# ---------------------------------------------------------------- recovery on synthetic data
def _synthetic(model, noise_n, seed=1, p=None, l=None):
    rng = np.random.default_rng(seed)
    p = np.linspace(0.5e5, 6e5, 12) if p is None else p
    l = np.linspace(0.23, 0.296, 8) if l is None else l
    P, Lg = (a.ravel() for a in np.meshgrid(p, l, indexing="ij"))
    F = model.force(P, Lg) + noise_n * rng.standard_normal(P.size)
    F = np.where(model.force(P, Lg) > 0, np.maximum(F, 0.0), 0.0)
    return sf.ForceMap(P, Lg, F, "synthetic")


@pytest.mark.parametrize("name, truth, fixed, rtol", [
    ("gaylord", dict(thread_length_m=0.36, turns=2.0, rest_length_m=0.3), {}, 2e-3),
    ("elastic", dict(thread_length_m=0.355, turns=2.05, rest_length_m=0.3, beta_per_pa=-4e-8,
                     bladder_force_n=300.0, bladder_length_m=0.009, bladder_stiffness_n_per_m=500.0), {}, 0.05),
    ("klute-hannaford", dict(thread_length_m=0.34, turns=2.1, rest_length_m=0.3, wall_thickness_m=1.5e-3,
                             c10_pa=3e5, c01_pa=6e5), {}, 0.05),
    ("tondu-lopez", dict(rest_radius_m=0.015, rest_braid_angle_deg=30.0, rest_length_m=0.3, k0=1.2,
                         k_a=2.0, k_p_pa=1.5e5), {}, 0.05),
])
def test_fit_recovers_known_parameters(name, truth, fixed, rtol):
    model = get_model(name, **truth)
    data = _synthetic(model, noise_n=0.5)
    fit = sf.fit_static(name, data, fixed={"rest_length_m": 0.3} if name in ("gaylord", "tondu-lopez") else None,
                        n_starts=8)
    for k in fit.free:
        assert fit.model[k] == pytest.approx(truth[k], rel=rtol), (k, fit.model[k], truth[k], fit.stderr[k])
        # the truth lies within a few standard errors of the estimate
        assert abs(fit.model[k] - truth[k]) < 5 * fit.stderr[k] + 1e-12 * abs(truth[k]), k
    assert fit.train["rms_n"] < 1.0


def test_standard_errors_match_monte_carlo_spread():
    truth = get_model("gaylord", thread_length_m=0.36, turns=2.0, rest_length_m=0.3)
    est, ses = [], []
    for seed in range(25):
        fit = sf.fit_static("gaylord", _synthetic(truth, noise_n=5.0, seed=seed), n_starts=1)
        est.append([fit.model["thread_length_m"], fit.model["turns"]])
        ses.append([fit.stderr["thread_length_m"], fit.stderr["turns"]])
    spread = np.std(est, axis=0, ddof=1)
    mean_se = np.mean(ses, axis=0)
    assert np.all(spread / mean_se > 0.6) and np.all(spread / mean_se < 1.6), (spread, mean_se)


def test_slack_rows_are_an_inequality():
    truth = get_model("gaylord", thread_length_m=0.36, turns=2.0, rest_length_m=0.3)
    data = _synthetic(truth, noise_n=0.0, l=np.linspace(0.18, 0.3, 9))
    m = sf.error_metrics(truth, data)
    assert m["max_abs_n"] == pytest.approx(0.0, abs=1e-9) and m["slack_rows"] > 0
    # a model that pulls where the muscle was slack is penalised on the slack rows
    stronger = truth.with_params(thread_length_m=0.32)
    m2 = sf.error_metrics(stronger, data, data.slack)
    assert m2["slack_violation_max_n"] > 0 and m2["max_abs_n"] == pytest.approx(m2["slack_violation_max_n"])
    # ... and a weaker one (slack where the data is slack) is not
    assert sf.error_metrics(truth.with_params(thread_length_m=0.38), data, data.slack)["max_abs_n"] == 0.0


# ---------------------------------------------------------------- real Festo map
FESTO_BOUND_PCT = 5.0  # target of issue 5: held-out max error within 5 % of the max force


@pytest.mark.parametrize("name", ["klute-hannaford", "elastic"])
@pytest.mark.parametrize("split", ["every-other", "0..3.75bar"])
def test_festo_held_out_pressures_within_bound(festo, name, split):
    train = sf.parse_selection(split, festo, "pressure")
    fit = sf.fit_static(name, festo, train, n_starts=8)
    assert fit.test["n"] == int((~train).sum()) > 0
    assert fit.test["max_pct"] < FESTO_BOUND_PCT, fit.test
    assert fit.train["max_pct"] < FESTO_BOUND_PCT, fit.train
    # sanity against the catalogue: ~1500 N rated at 6 bar, ~25 % maximum stroke
    f6 = float(fit.model.force(6e5, festo.length_m.max()))
    assert 1200 < f6 < 1800
    lg = np.linspace(0.15, 0.3, 3001)
    l_zero = lg[np.argmax(fit.model.force(6e5, lg) > 0)]
    assert 0.18 < (0.3 - l_zero) / 0.3 < 0.32


def test_ideal_cylinder_is_clearly_worse_on_festo(festo):
    train = sf.parse_selection("every-other", festo, "pressure")
    g = sf.fit_static("gaylord", festo, train)
    e = sf.fit_static("elastic", festo, train)
    assert g.test["max_pct"] > 2 * e.test["max_pct"]


# ---------------------------------------------------------------- CLI as a subprocess
def _cli(*args):
    return subprocess.run([sys.executable, "-m", "pamtune", *args], capture_output=True, text=True,
                          cwd=REPO, timeout=120)


@pytest.mark.parametrize("name", ["gaylord", "tondu-lopez", "klute-hannaford", "elastic"])
def test_cli_fit_static_json(name):
    r = _cli("fit", "static", str(PACKAGED_MAP), "--model", name, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["model"] == name and set(out["free"]) <= set(out["params"])
    assert out["train"]["n"] == 126 and out["test"] == {}
    if name in ("klute-hannaford", "elastic"):
        assert out["train"]["max_pct"] < FESTO_BOUND_PCT


def test_cli_fit_static_split_plot_and_toml(tmp_path):
    png, toml = tmp_path / "fit.png", tmp_path / "p.toml"
    r = _cli("fit", "static", str(PACKAGED_MAP), "--model", "elastic", "--train-pressures", "every-other",
             "--plot", str(png), "--out", str(toml))
    assert r.returncode == 0, r.stderr
    assert "held-out" in r.stdout
    assert png.stat().st_size > 10_000
    doc = tomllib.loads(toml.read_text())
    assert doc["fit"]["kind"] == "static" and doc["fit"]["model"] == "elastic"
    assert doc["fit"]["errors"]["test_max_pct"] < FESTO_BOUND_PCT
    assert set(doc["muscle"]) == {"rest_length_m", "initial_length_m", "thread_length_m", "turns"}
    # the TOML reproduces the model
    m = get_model("elastic", **doc["fit"]["params"])
    assert m.force(6.75e5, 0.296) == pytest.approx(1653.5, rel=0.05)
    # ... and is a parameter set the other commands load and simulate
    p = pamtune.load_params(toml)
    assert p["muscle.thread_length_m"] == pytest.approx(doc["muscle"]["thread_length_m"])
    assert p.extra["fit"]["model"] == "elastic"
    assert pamtune.simulate(p, duration_s=0.2, setpoint=0.01).status == "ok"


def test_cli_bad_file_is_one_clear_error(tmp_path):
    bad = _write(tmp_path, "gauge_pressure_pa,muscle_length_m,force_n\n-3,0.3,1\n")
    r = _cli("fit", "static", str(bad), "--json")
    assert r.returncode == 2
    err = json.loads(r.stdout)
    assert err["type"] == "DataError" and "negative pressure" in err["error"]
    r = _cli("fit", "static", str(PACKAGED_MAP), "--model", "nope")
    assert r.returncode == 2 and "--model" in r.stderr and r.stderr.count("\n") == 1
