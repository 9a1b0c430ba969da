"""The noisy benchmark (thesis 7.4, eq. 7.8-7.9) and `pamtune benchmark noisy`."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pamtune.optim.benchmark import (PROBLEMS, THESIS_MINIMA, checkpoints_for, j1, j2, run_one,
                                     summarise, true_minimum)

ROOT = Path(__file__).resolve().parents[1]
PY = str(ROOT / ".venv" / "bin" / "python") if (ROOT / ".venv" / "bin" / "python").exists() else sys.executable


def test_functions_match_eq_7_8_and_7_9():
    a, b = 0.3, -2.0
    assert j1(np.array([[a, b]]))[0] == pytest.approx(a * a + b * b + 4 * np.sin(a) + 10 * np.sin(b))
    x = np.array([[0.3, -2.0, 1.1, 4.0]])
    assert j2(x)[0] == pytest.approx(j1(x[:, :2])[0] + j1(x[:, 2:])[0]), "J2 is J1 twice"
    assert PROBLEMS["J1"].noise_sd == 5.0 and PROBLEMS["J2"].noise_sd == 10.0


@pytest.mark.parametrize("name", ["J1", "J2"])
def test_true_minima_match_thesis(name):
    x, f = true_minimum(name)
    assert f == pytest.approx(THESIS_MINIMA[name], abs=1e-3)
    assert np.all(np.abs(x) <= 5)
    assert f <= PROBLEMS[name].f(np.random.default_rng(0).uniform(-5, 5, (20000, PROBLEMS[name].dim))).min()


def test_run_one_scores_recommendation_not_observations():
    r = run_one("random", "J1", 30, seed=1)
    assert r["checkpoints"] == checkpoints_for(30) == [10, 20, 30]
    assert len(r["regret"]) == 3 and all(v >= -1e-9 for v in r["regret"])
    fstar = true_minimum("J1")[1]
    assert r["regret"][-1] == pytest.approx(j1(np.array([r["x_rec"]]))[0] - fstar)
    assert r["overhead_ms_per_eval"] > 0 and r["rule"] == "gp-mean-evaluated"


def test_paired_seeds_share_the_noise_stream():
    """Same seed -> same noise draws: with the same points asked, the same observations."""
    a = run_one("random", "J1", 20, seed=4)
    b = run_one("random", "J1", 20, seed=4)
    c = run_one("random", "J1", 20, seed=5)
    assert a["min_observed"] == b["min_observed"] != c["min_observed"]


def test_summary_has_ci_and_paired_delta():
    runs = [run_one(a, "J1", 20, s) for a in ("random", "swoa") for s in range(3)]
    rows = summarise({"runs": runs})
    r = next(x for x in rows if x["algorithm"] == "random")
    lo, hi = r["regret_ci"]
    assert lo <= r["regret_mean"] <= hi and "delta_vs_ref" in r


def test_cli_benchmark_noisy_json(tmp_path):
    cmd = [PY, "-m", "pamtune", "benchmark", "noisy", "--budgets", "30", "--seeds", "2",
           "--algorithms", "random,swoa", "--json", "--out", str(tmp_path)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    rows = out["summary"]
    assert {(r["problem"], r["algorithm"]) for r in rows} == {
        (pr, a) for pr in ("J1", "J2") for a in ("random", "swoa")}
    for r in rows:
        assert r["seeds"] == 2 and r["budget"] == 30
        assert np.isfinite(r["min_obs_mean"]) and r["regret_mean"] >= 0
    assert (tmp_path / "table.md").read_text().startswith("| problem")
    assert all(Path(p).exists() and p.endswith(".png") for p in out["plots"])


def test_cli_rejects_bad_arguments():
    p = subprocess.run([PY, "-m", "pamtune", "benchmark", "noisy", "--budgets", "0", "--json"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 2 and "--budgets" in json.loads(p.stdout)["error"]
    p = subprocess.run([PY, "-m", "pamtune", "benchmark", "noisy", "--algorithms", "x"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 2 and "--algorithms" in p.stderr and "swoa" in p.stderr
