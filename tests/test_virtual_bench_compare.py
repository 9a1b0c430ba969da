"""benchmarks/bench_virtual_bench.py (issue 14 item 4): the learning-time accounting of one real
run on the offline virtual bench, the K re-runs of its recommendation, and the paired summary."""
from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load():
    spec = importlib.util.spec_from_file_location("bench_virtual_bench", ROOT / "benchmarks" / "bench_virtual_bench.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_one_run_accounts_experiments_resets_and_compute(tmp_path):
    vb = _load()
    r = vb.one_run("random", seed=3, budget=3, k_rescore=2, workdir=tmp_path)
    assert r["algorithm"] == "random" and len(r["score_iae"]) == 2
    # the experiments are the thesis's 5 s tests, each reset waits >= 2 s (simulated clock)
    assert r["experiment_s"] == pytest.approx(3 * 5.0, abs=3 * 0.05)
    assert r["reset_s"] >= 3 * 2.0 - 1e-9
    total = r["experiment_s"] + r["reset_s"] + r["compute_s"]
    assert r["learning_time_s"] == pytest.approx(total, rel=1e-9)
    assert r["learning_time_overlapped_s"] <= r["learning_time_s"] + 1e-9
    assert r["compute_s"] > 0 and math.isfinite(r["score_iae_mean"])
    assert r["score_iae_mean"] == pytest.approx(np.mean(r["score_iae"]))
    assert set(r["recommended"]) == {"kp", "ki", "kd"}
    lo, hi = np.array(list(vb.BOUNDS.values())).T
    assert np.all(np.array(list(r["recommended"].values())) >= lo)
    assert np.all(np.array(list(r["recommended"].values())) <= hi)


def test_summary_pairs_seeds_against_the_reference(tmp_path):
    vb = _load()
    rng = np.random.default_rng(0)
    score = {("skopt", s): 1e-3 + 1e-4 * rng.random() for s in range(4)}
    score.update({("ncma", s): 0.9e-3 + 1e-4 * rng.random() for s in range(5)})
    for (alg, s), v in score.items():
        rec = {"optimizer": alg, "algorithm": alg, "seed": s, "budget": 100, "score_iae_mean": v,
               "learning_time_s": 700.0 + (300.0 if alg == "skopt" else 1.0) + s,
               "learning_time_overlapped_s": 700.0, "compute_per_eval_s": 0.01,
               "compute_cpu_per_eval_s": 0.01, "aborted": 0}
        (tmp_path / f"run-{alg}-100-{s}.json").write_text(json.dumps(rec))
    t = vb.summarise(tmp_path, "skopt", quiet=True)
    row = t["budgets"]["100"]["ncma"]
    d = np.array([score[("ncma", s)] - score[("skopt", s)] for s in range(4)])   # seed 4 unpaired
    half = 3.182446305284263 * d.std(ddof=1) / 2.0                                # t(0.975, 3) / sqrt(4)
    assert row["paired_seeds"] == [0, 1, 2, 3]
    assert row["delta_score_vs_ref"][0] == pytest.approx(d.mean())
    assert row["delta_score_vs_ref"][1] == pytest.approx(half)
    assert row["delta_learning_time_h_vs_ref"][0] == pytest.approx(-299.0 / 3600)
    assert (tmp_path / "table.md").read_text().count("| ncma |") == 1
