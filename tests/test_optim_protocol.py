"""The ask/tell protocol of pamtune.optim: validation, bounds, determinism, replay, failures."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import pamtune.optim as po
from pamtune.errors import ConfigError

OWN = po.available(include_peers=False)
PEERS_FAST = ["optuna-tpe", "ng-tbpsa", "ng-ngopt", "cma"]
ALL_RUNNABLE = OWN + PEERS_FAST + ["skopt"]
BOUNDS = [(-5.0, 5.0), (0.0, 2.0), (10.0, 20.0)]


def sphere(X):
    X = np.atleast_2d(X)
    c = np.array([1.0, 0.5, 12.0])[: X.shape[1]]
    return np.sum(((X - c) / np.array([10, 2, 10])[: X.shape[1]]) ** 2, axis=1)


def run(opt, steps, batch, noise_seed=0, sd=0.0):
    rng = np.random.default_rng(noise_seed)
    Xs, ys = [], []
    for _ in range(steps):
        X = opt.ask(batch)
        y = sphere(X) + sd * rng.standard_normal(batch)
        opt.tell(X, y)
        Xs.append(X)
        ys.append(y)
    return np.vstack(Xs), np.concatenate(ys)


# ---------------------------------------------------------------------------------- validation
def test_unknown_name_lists_allowed():
    with pytest.raises(ConfigError) as e:
        po.make("nope", bounds=BOUNDS)
    assert e.value.field == "name" and e.value.value == "nope"
    assert "swoa" in e.value.allowed and "random" in e.value.allowed


@pytest.mark.parametrize("bounds, field", [
    ([(1.0, 0.0)], "bounds[0]"),
    ([(0.0, 1.0), (2.0, 2.0)], "bounds[1]"),
    ([(0.0, np.inf)], "bounds"),
    ([(0.0, np.nan)], "bounds"),
    ([0.0, 1.0], "bounds"),
    ([(0.0, 1.0, 2.0)], "bounds"),
    ([], "bounds"),
    ("abc", "bounds"),
])
def test_bad_bounds(bounds, field):
    with pytest.raises(ConfigError) as e:
        po.make("random", bounds=bounds)
    assert e.value.field == field


@pytest.mark.parametrize("kw, field", [
    ({"budget": 0}, "budget"), ({"budget": 2.5}, "budget"), ({"budget": True}, "budget"),
    ({"seed": -1}, "seed"), ({"seed": "x"}, "seed"), ({"noisy": "yes"}, "noisy"),
])
def test_bad_budget_seed_noisy(kw, field):
    with pytest.raises(ConfigError) as e:
        po.make("swoa", bounds=BOUNDS, **kw)
    assert e.value.field == field and e.value.value == list(kw.values())[0]


def test_unknown_and_bad_options():
    with pytest.raises(ConfigError) as e:
        po.make("sa", bounds=BOUNDS, temperature=3)
    assert e.value.field == "sa.temperature" and "alpha" in e.value.allowed
    with pytest.raises(ConfigError) as e:
        po.make("sa", bounds=BOUNDS, alpha=1.5)
    assert e.value.field == "sa.alpha" and e.value.value == 1.5
    with pytest.raises(ConfigError) as e:
        po.make("ga", bounds=BOUNDS, pc=0.0)
    assert e.value.field == "ga.pc"
    with pytest.raises(ConfigError) as e:
        po.make("swoa", bounds=BOUNDS, chooser="magic")
    assert "rank" in e.value.allowed


def test_ngopt_needs_budget_and_optuna_gp_needs_torch():
    with pytest.raises(ConfigError) as e:
        po.make("ng-ngopt", bounds=BOUNDS)
    assert e.value.field == "budget"
    import importlib.util
    if importlib.util.find_spec("torch") is None:
        with pytest.raises(ConfigError) as e:
            po.make("optuna-gp", bounds=BOUNDS)
        assert "torch" in str(e.value)


def test_ask_n_must_be_positive():
    opt = po.make("random", bounds=BOUNDS, seed=0)
    with pytest.raises(ConfigError):
        opt.ask(0)


def test_tell_shape_mismatch():
    opt = po.make("random", bounds=BOUNDS, seed=0)
    X = opt.ask(3)
    with pytest.raises(ConfigError):
        opt.tell(X, [1.0, 2.0])


# ---------------------------------------------------------------------------------- bounds
@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(OWN),
       los=st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=4),
       widths=st.lists(st.floats(1e-3, 1e3), min_size=4, max_size=4),
       n=st.integers(1, 7), seed=st.integers(0, 2 ** 31), noisy=st.booleans())
def test_ask_within_bounds_property(name, los, widths, n, seed, noisy):
    bounds = [(lo, lo + w) for lo, w in zip(los, widths)]
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    opt = po.make(name, bounds=bounds, seed=seed, noisy=noisy, budget=60)
    rng = np.random.default_rng(seed)
    for _ in range(6):
        X = opt.ask(n)
        assert X.shape == (n, len(bounds))
        assert np.all(X >= lo) and np.all(X <= hi)
        opt.tell(X, rng.normal(size=n) + np.sum(((X - lo) / (hi - lo)) ** 2, axis=1))
    r = opt.recommend()
    assert r.shape == (len(bounds),) and np.all(r >= lo) and np.all(r <= hi)


@pytest.mark.parametrize("name", PEERS_FAST)
def test_peers_ask_within_bounds(name):
    opt = po.make(name, bounds=BOUNDS, seed=3, noisy=True, budget=40)
    X, _ = run(opt, 10, 2, sd=0.1)
    lo, hi = np.array(BOUNDS).T
    assert np.all(X >= lo) and np.all(X <= hi)
    r = opt.recommend()
    assert np.all(r >= lo) and np.all(r <= hi)


# ---------------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("name", ALL_RUNNABLE)
def test_determinism_and_replay(name):
    steps, batch = (4, 2) if name == "skopt" else (12, 3)
    kw = dict(bounds=BOUNDS, seed=7, noisy=True, budget=60)
    a = po.make(name, **kw)
    Xa, ya = run(a, steps, batch, sd=0.05)
    b = po.make(name, **kw)
    Xb, yb = run(b, steps, batch, sd=0.05)
    assert np.array_equal(Xa, Xb), "same seed and history must give the same asks"
    nxt = a.ask(batch)
    c = po.make(name, **kw)
    assert c.replay(Xa, ya, batch_size=batch) is True
    assert np.array_equal(c.ask(batch), nxt), "replayed optimiser must ask the same next points"
    assert c.n_told == a.n_told


@pytest.mark.parametrize("name", ["random", "grid", "ga", "swoa", "swoa-thesis", "fdgd"])
def test_batch_invariance_of_stage_based_algorithms(name):
    """Stage-based algorithms give the same stream for ask(1) x k as for ask(k) within a stage."""
    kw = dict(bounds=BOUNDS, seed=2, noisy=False, budget=100)
    a, b = po.make(name, **kw), po.make(name, **kw)
    Xa, _ = run(a, 20, 1)
    Xb, _ = run(b, 10, 2)
    assert np.array_equal(Xa, Xb)


def test_replay_reports_mismatch():
    a = po.make("swoa", bounds=BOUNDS, seed=1)
    X, y = run(a, 5, 2)
    other = po.make("swoa", bounds=BOUNDS, seed=2)
    assert other.replay(X, y, batch_size=2) is False
    assert other.n_told == 10


# ---------------------------------------------------------------------------------- failures
@pytest.mark.parametrize("name", ALL_RUNNABLE)
def test_failed_evaluations_are_tolerated(name):
    opt = po.make(name, bounds=BOUNDS, seed=0, noisy=True, budget=40)
    steps = 5 if name == "skopt" else 12
    for i in range(steps):
        X = opt.ask(2)
        y = sphere(X)
        if i % 3 == 0:
            y[0] = np.nan
        if i % 4 == 1:
            y[1] = np.inf
        if i == 2:
            y[:] = -np.inf
        opt.tell(X, y)
    r = opt.recommend()
    assert np.all(np.isfinite(r))
    U, yy = opt.archive
    assert np.all(np.isposinf(yy[~np.isfinite(yy)])), "failed values are stored as +inf (worst)"


def test_foreign_points_go_to_archive():
    opt = po.make("ga", bounds=BOUNDS, seed=0)
    opt.tell(np.array([[1.0, 0.5, 12.0]]), [-100.0])
    assert opt.n_told == 1
    assert np.allclose(opt.recommend(), [1.0, 0.5, 12.0])


# ---------------------------------------------------------------------------------- noisy rules
@pytest.mark.parametrize("name", po.available())
def test_noisy_default_is_not_raw_argmin(name):
    if name == "optuna-gp":
        pytest.importorskip("torch")
    if name == "smac":
        pytest.importorskip("smac")  # an optional peer ('pamtune[bo]')
    if name == "botorch":
        pytest.skip("botorch's in-sample GP-mean rule is tested in tests/test_optim_default.py "
                    "(a GP that learns a small noise level may pick the raw argmin legitimately)")
    opt = po.make(name, bounds=BOUNDS, seed=11, noisy=True, budget=60)
    assert opt.recommendation_rule != "argmin-observed"
    steps = 7 if name in ("skopt", "smac") else 30
    X, y = run(opt, steps, 2, noise_seed=5, sd=0.3)
    assert not np.allclose(opt.recommend(), X[int(np.argmin(y))]), \
        "the noisy recommendation must not be the luckiest observation"


@pytest.mark.parametrize("name", OWN)
def test_deterministic_mode_declares_rule(name):
    opt = po.make(name, bounds=BOUNDS, seed=0, noisy=False)
    assert isinstance(opt.recommendation_rule, str) and opt.recommendation_rule


def test_recommend_before_any_tell_is_box_centre():
    opt = po.make("swoa", bounds=BOUNDS, seed=0)
    assert np.allclose(opt.recommend(), [0.0, 1.0, 15.0])
