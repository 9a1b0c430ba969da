"""Robust objectives: mean / worst case / quantile of an objective over Monte Carlo plant samples
and sensor noise, simulated as extra batch instances."""
from __future__ import annotations

import numpy as np
import pytest

import pamtune
from pamtune.errors import ConfigError
from pamtune.sweep.robust import (RobustObjective, reduce_costs, robust_evaluate, robust_from_config,
                                  sample_uncertainty)

UNC = {"muscle.damping_n_s_per_m": ("uniform", 50.0, 400.0), "supply.gauge_pressure_pa": ("normal", 6e5, 5e4)}
X = np.array([[300.0, 10.0, 1.0], [1500.0, 200.0, 5.0], [300.0, 10.0, 1.0]])


@pytest.fixture(scope="module")
def p():
    return pamtune.load_params("thesis-table1").replace({"scenario.duration_s": 0.4})


def test_sample_costs_are_the_simulator_on_the_sampled_plants(p):
    r, C = robust_evaluate(p, X, samples=5, uncertainty=UNC, reduce="mean", seed=7, return_samples=True)
    assert C.shape == (3, 5) and r.shape == (3,)
    draws = sample_uncertainty(UNC, 5, 7)
    for i, (kp, ki, kd) in enumerate(X):
        b = pamtune.simulate_batch(p, objective="iae", kp=kp, ki=ki, kd=kd, n=5, inputs=draws)
        np.testing.assert_allclose(C[i], b.cost, rtol=1e-12)
    # the samples matter, and every gain set meets the same plants (rows 0 and 2 are the same gains)
    assert np.ptp(C[0]) > 0
    np.testing.assert_array_equal(C[0], C[2])
    np.testing.assert_allclose(r, C.mean(axis=1), rtol=1e-12)
    worst = robust_evaluate(p, X, samples=5, uncertainty=UNC, reduce="max", seed=7)
    np.testing.assert_allclose(worst, C.max(axis=1), rtol=1e-12)
    assert np.all(worst >= r)
    q = robust_evaluate(p, X, samples=5, uncertainty=UNC, reduce="q50", seed=7)
    np.testing.assert_allclose(q, np.sort(C, axis=1)[:, 2], rtol=1e-12)
    # split into several batches: same numbers
    r_small = robust_evaluate(p, X, samples=5, uncertainty=UNC, reduce="mean", seed=7, max_batch=5)
    np.testing.assert_allclose(r_small, r, rtol=1e-12)
    # another seed, other plants
    assert not np.allclose(robust_evaluate(p, X, samples=5, uncertainty=UNC, seed=8), r)


def test_sensor_noise_samples(p):
    clean = robust_evaluate(p, X[:2], samples=4, seed=1, return_samples=True)[1]
    np.testing.assert_allclose(clean, clean[:, :1].repeat(4, axis=1), rtol=1e-12)   # no uncertainty: all equal
    r1, C1 = robust_evaluate(p, X[:2], samples=4, seed=1, noise_std=2e-4, return_samples=True)
    r2 = robust_evaluate(p, X[:2], samples=4, seed=1, noise_std=2e-4)
    np.testing.assert_array_equal(r1, r2)                                             # seeded
    assert np.all(np.ptp(C1, axis=1) > 0)                                             # noise differs per sample
    assert not np.allclose(C1, clean)


def test_reduce_costs_rules():
    c = np.array([[1.0, 2.0, 3.0, 10.0], [1.0, np.nan, 2.0, 2.0]])
    np.testing.assert_allclose(reduce_costs(c[:1], "mean"), [4.0])
    assert reduce_costs(c, "max").tolist() == [10.0, np.inf]          # a diverged sample is the worst case
    assert reduce_costs(c, "mean")[1] == np.inf
    assert reduce_costs(c, "min").tolist() == [1.0, 1.0]
    assert reduce_costs(c[:1], "q75").tolist() == [10.0] and reduce_costs(c[:1], "median").tolist() == [3.0]
    for bad in ("worst", "q150", "p90"):
        with pytest.raises(ConfigError) as e:
            reduce_costs(c, bad)
        assert e.value.field == "reduce" and "q90" in e.value.allowed


def test_sampling_errors_and_properties():
    a = sample_uncertainty({"muscle.damping_n_s_per_m": ("normal", 10.0, 100.0)}, 200, 0)
    assert a["muscle.damping_n_s_per_m"].min() == 0.0             # clipped to the field's range [0, ...]
    b = sample_uncertainty({"muscle.damping_n_s_per_m": ("normal", 10.0, 100.0),
                            "supply.gauge_pressure_pa": ("uniform", 5e5, 7e5)}, 200, 0)
    np.testing.assert_array_equal(a["muscle.damping_n_s_per_m"], b["muscle.damping_n_s_per_m"])  # own stream
    assert sample_uncertainty({"supply": 6e5}, 3, 0)["supply.gauge_pressure_pa"].tolist() == [6e5] * 3
    for spec, words in [(("gamma", 1, 2), "one of"), (("uniform", 2, 1), "lo <= hi"), (("normal", 1), "normal"),
                        (("normal", 1, -1), "std >= 0"), ("wide", "distribution")]:
        with pytest.raises(ConfigError) as e:
            sample_uncertainty({"muscle.damping_n_s_per_m": spec}, 3, 0)
        assert e.value.field == "uncertainty.muscle.damping_n_s_per_m" and words in e.value.allowed
    with pytest.raises(ConfigError):
        sample_uncertainty({"muscle.nonsense": ("fixed", 1)}, 3, 0)
    with pytest.raises(ConfigError) as e:
        robust_evaluate("thesis-table1", [[1.0, 2.0]], samples=2)
    assert e.value.field == "X"
    with pytest.raises(ConfigError) as e:
        robust_evaluate("thesis-table1", X, samples=0)
    assert e.value.field == "samples"


def test_robust_objective_from_config(p, tmp_path):
    cfg = tmp_path / "r.toml"
    cfg.write_text('base = "thesis-table1"\n[scenario]\nduration_s = 0.4\n'
                   '[robust]\nsamples = 3\nreduce = "max"\nseed = 2\n'
                   '[robust.uncertainty]\n"muscle.damping_n_s_per_m" = ["uniform", 50, 400]\n')
    params = pamtune.load_params(str(cfg))
    ro = robust_from_config(params)
    assert isinstance(ro, RobustObjective) and ro.samples == 3 and ro.reduce == "max"
    direct = robust_evaluate(params, X[:2], samples=3, uncertainty={"muscle.damping_n_s_per_m": ("uniform", 50, 400)},
                             reduce="max", seed=2)
    np.testing.assert_array_equal(ro(X[:2]), direct)
    bad = tmp_path / "b.toml"
    bad.write_text('base = "thesis-table1"\n[robust]\nsample = 3\n')
    with pytest.raises(ConfigError) as e:
        robust_from_config(pamtune.load_params(str(bad)))
    assert e.value.field == "robust.sample" and "samples" in e.value.allowed


def test_robust_sweep_map(tmp_path):
    from pamtune.sweep import open_map, run_sweep, settings_from_params
    cfg = tmp_path / "r.toml"
    cfg.write_text('base = "thesis-table1"\n[scenario]\nduration_s = 0.4\n'
                   '[robust]\nsamples = 3\nreduce = "max"\nseed = 5\n'
                   '[robust.uncertainty]\n"muscle.damping_n_s_per_m" = ["uniform", 50, 400]\n')
    params = pamtune.load_params(str(cfg))
    s = settings_from_params(params, grid="kp=300:1500:600,ki=10;200,kd=1", chunk=4, metrics="t98", robust=True)
    out = str(tmp_path / "rob.zarr")
    summ = run_sweep(params, s, out, progress=False)
    assert summ.n_chunks == 2                               # 3 x 2 points in chunks of (2, 2): uneven
    m = open_map(out)
    assert m.meta["robust"]["samples"] == 3 and m.meta["robust"]["reduce"] == "max"
    kp, ki = np.meshgrid([300.0, 900.0, 1500.0], [10.0, 200.0], indexing="ij")
    Xg = np.column_stack([kp.ravel(), ki.ravel(), np.ones(kp.size)])
    direct = robust_evaluate(params, Xg, samples=3, uncertainty={"muscle.damping_n_s_per_m": ("uniform", 50, 400)},
                             reduce="max", seed=5)
    np.testing.assert_allclose(m.values.ravel(), direct, rtol=1e-12)   # the same plants in every chunk
    assert (m.status >= 0).all() and np.isfinite(m.metrics["t98"]).all()
    # a robust sweep is a different sweep: not resumed into a nominal store
    nominal = settings_from_params(params, grid="kp=300:1500:600,ki=10;200,kd=1", chunk=4, metrics="t98")
    with pytest.raises(ConfigError, match="robust"):
        run_sweep(params, nominal, out, progress=False)
    with pytest.raises(ConfigError) as e:
        settings_from_params(pamtune.load_params("thesis-table1"), grid="kp=1;2", robust=True)
    assert e.value.field == "--robust"
