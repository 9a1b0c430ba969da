"""The bbob-noisy suite (pamtune.optim.suites): noise streams, regret, statistics, wins, CLI."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pamtune.errors import ConfigError
from pamtune.optim import suites

ROOT = Path(__file__).resolve().parents[1]


def test_regret_is_zero_at_the_optimum_and_hand_computed_on_the_sphere():
    p = suites.BBOBNoisy(101, 1, 2, noise_seed=0)   # f101: sphere with moderate Gaussian noise
    assert p.xopt is not None and p.xopt.shape == (2,)
    assert p.regret(p.xopt[None, :])[0] == pytest.approx(0.0, abs=1e-12)
    x = p.xopt + np.array([0.5, -0.25])
    # f101's noise-free part is |x - xopt|^2 + f_opt: regret 0.25 + 0.0625
    assert p.regret(x[None, :])[0] == pytest.approx(0.3125, rel=1e-12)
    assert p.true(x[None, :])[0] == pytest.approx(p.fopt + 0.3125, rel=1e-12)
    assert p.fopt == pytest.approx(79.48)  # COCO instance 1 of f101 (pycma's table)
    for fid in (110, 122, 130):
        q = suites.BBOBNoisy(fid, 2, 3)
        assert q.regret(q.xopt[None, :])[0] == pytest.approx(0.0, abs=1e-9)


def test_noise_stream_is_private_paired_and_leaves_global_state_alone():
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    X = np.random.default_rng(0).uniform(-5, 5, (6, 3))
    a = suites.BBOBNoisy(101, 1, 3, noise_seed=[7, 101, 1, 3])
    b = suites.BBOBNoisy(101, 1, 3, noise_seed=[7, 101, 1, 3])
    c = suites.BBOBNoisy(101, 1, 3, noise_seed=[8, 101, 1, 3])
    ya = a.noisy(X)
    a.true(X)                               # the noise-free value draws nothing
    ya2 = a.noisy(X)
    assert np.array_equal(ya, b.noisy(X)), "same seed, same noise"
    assert np.array_equal(ya2, b.noisy(X)), "true() must not advance the noise stream"
    assert not np.array_equal(ya, c.noisy(X))
    assert not np.array_equal(ya, a.true(X)), "f101 is noisy"
    assert np.array_equal(np.random.get_state()[1], before), "global NumPy state untouched"


def test_log10_regret_floor():
    assert suites.log10_regret(0.25) == pytest.approx(np.log10(0.25))
    assert suites.log10_regret(-1e-15) == pytest.approx(-8.0)
    assert np.allclose(suites.log10_regret([0.0, 10.0]), [-8.0, 1.0])


def test_bootstrap_ci_and_paired_deltas():
    v, lo, hi = suites.bootstrap_ci(np.array([1.0, 2.0, 3.0, 10.0]), "median")
    assert v == 2.5 and lo <= v <= hi
    v, lo, hi = suites.bootstrap_ci(np.full(5, 3.0), "mean")
    assert (v, lo, hi) == (3.0, 3.0, 3.0)
    v, lo, hi = suites.bootstrap_ci(np.array([4.0]), "mean")
    assert v == 4.0 and np.isnan(lo) and np.isnan(hi)
    ref = {(101, 1, 2, s): float(s) for s in range(6)}
    a = {k: x + 1.0 for k, x in ref.items()}
    a[(999, 1, 2, 0)] = 50.0   # not common: ignored
    d = suites.paired_deltas(a, ref)
    assert d["common"] == 6 and d["d_median"] == pytest.approx(1.0) and d["d_mean"] == pytest.approx(1.0)
    assert d["d_median_ci"] == pytest.approx([1.0, 1.0]) and d["d_mean_ci"] == pytest.approx([1.0, 1.0])
    with pytest.raises(ConfigError):
        suites.bootstrap_ci(np.ones(3), "mode")


def _run(alg, fid, seed, lr, bm=20):
    return {"algorithm": alg, "fid": fid, "instance": 1, "dim": 2, "budget_mult": bm, "seed": seed,
            "log10_regret": [0.0, lr], "overhead_ms_per_eval": 1.0, "recommend_ms": 2.0, "rule": "r"}


def test_win_counts_and_summary_by_hand():
    runs = [_run("a", 101, 0, -2.0), _run("a", 101, 1, -1.0), _run("b", 101, 0, 0.0), _run("b", 101, 1, 1.0),
            _run("a", 102, 0, 1.0), _run("b", 102, 0, 1.0),             # a tie: both win
            _run("a", 103, 0, 5.0)]                                     # only a ran it: not counted
    wins, n = suites.win_counts(runs)
    assert n == 2 and wins == {"a": 2, "b": 1}
    rows = {r["algorithm"]: r for r in suites.summarise_bbob({"runs": runs}, reference="b")}
    assert rows["a"]["units"] == 4 and rows["a"]["median"] == pytest.approx(0.0)   # -2, -1, 1, 5
    assert rows["a"]["mean"] == pytest.approx(0.75)
    assert rows["b"]["median"] == pytest.approx(1.0) and rows["b"]["mean"] == pytest.approx(2 / 3)
    # paired on the 3 common units: a = (-2, -1, 1), b = (0, 1, 1): medians -1 vs 1
    assert rows["a"]["common"] == 3 and rows["a"]["d_median"] == pytest.approx(-2.0)
    assert rows["a"]["wins"] == 2 and rows["a"]["problems"] == 2
    md = suites.markdown_bbob(list(rows.values()), {"hebo": "not installed: needs hebo"}, "b")
    assert "| all | hebo | 0 | not installed: needs hebo" in md and "| 20·d | a | 4 |" in md


def test_run_one_records_the_noise_free_regret_of_its_own_recommendation(tmp_path):
    r = suites.run_one_bbob("swoa", 101, 1, 2, 10, seed=3)
    assert r["checkpoints"] == [20] and r["budget"] == 20 and len(r["regret"]) == 1
    p = suites.BBOBNoisy(101, 1, 2)
    assert r["regret"][0] == pytest.approx(p.regret(np.array([r["x_rec"]]))[0], rel=1e-12)
    assert r["log10_regret"][0] == pytest.approx(np.log10(max(r["regret"][0], 1e-8)))
    # journal resume: the second call runs nothing new and returns the same runs
    j = str(tmp_path / "runs.jsonl")
    a = suites.run_bbob_noisy(["swoa", "ncma"], [101, 102], [1], [2], [10], [0, 1], journal=j)
    assert len(a["runs"]) == 8
    n_lines = len(Path(j).read_text().splitlines())
    b = suites.run_bbob_noisy(["swoa", "ncma"], [101, 102], [1], [2], [10], [0, 1], journal=j)
    assert len(Path(j).read_text().splitlines()) == n_lines
    assert [x["regret"] for x in a["runs"]] == [x["regret"] for x in b["runs"]]
    paths = suites.plot_ecdf(a, str(tmp_path))
    assert paths and Path(paths[0]).stat().st_size > 1000


def test_variants_and_validation():
    assert suites.split_variant("ncma:recommend=model/popsize_factor=3") == \
        ("ncma", {"recommend": "model", "popsize_factor": 3})
    assert suites.parse_int_list("1-3,5", "--instances", 1) == [1, 2, 3, 5]
    with pytest.raises(ConfigError) as e:
        suites.parse_int_list("x", "--dims", 2)
    assert e.value.field == "--dims"
    with pytest.raises(ConfigError) as e:
        suites.run_bbob_noisy(["swoa"], functions=[99])
    assert e.value.field == "--functions"
    with pytest.raises(ConfigError) as e:
        suites.run_bbob_noisy(["nope"], functions=[101])
    assert e.value.field == "--algorithms"
    with pytest.raises(ConfigError):
        suites.BBOBNoisy(101, 0, 2)


def test_script_reports_one_line_errors():
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_bbob_noisy.py"),
                        "--functions", "131", "--algorithms", "swoa"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().count("\n") == 0 and "--functions" in p.stderr
