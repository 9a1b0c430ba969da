"""The default tuner and the new optimisers of issue 14 (ncma, ncma-swoa, botorch) through the
ask/tell protocol, their recommendation rules, and DEFAULT's use by tune() and `pamtune tune`."""
from __future__ import annotations

import argparse

import numpy as np
import pytest

import pamtune.optim as po
from pamtune.errors import ConfigError

BOUNDS = [(-5.0, 5.0), (0.0, 2.0), (10.0, 20.0)]


def sphere(X):
    X = np.atleast_2d(X)
    return np.sum(((X - np.array([1.0, 0.5, 12.0])) / np.array([10, 2, 10])) ** 2, axis=1)


def drive(opt, steps, batch, sd=0.0, seed=0):
    rng = np.random.default_rng(seed)
    Xs, ys = [], []
    for _ in range(steps):
        X = opt.ask(batch)
        y = sphere(X) + sd * rng.standard_normal(batch)
        opt.tell(X, y)
        Xs.append(X)
        ys.append(y)
    return np.vstack(Xs), np.concatenate(ys)


def test_default_is_registered_and_documented_names_stay():
    assert po.DEFAULT in po.available(include_peers=False)
    for name in ("swoa", "swoa-thesis", "ncma", "ncma-swoa"):
        assert name in po.available()


@pytest.mark.parametrize("name", ["ncma", "ncma-swoa"])
def test_new_algorithms_protocol(name):
    kw = dict(bounds=BOUNDS, seed=4, noisy=True, budget=60)
    a = po.make(name, **kw)
    Xa, ya = drive(a, 20, 3, sd=0.05)
    lo, hi = np.array(BOUNDS).T
    assert np.all(Xa >= lo) and np.all(Xa <= hi)
    b = po.make(name, **kw)
    Xb, _ = drive(b, 20, 3, sd=0.05)
    assert np.array_equal(Xa, Xb)
    nxt = a.ask(3)
    c = po.make(name, **kw)
    assert c.replay(Xa, ya, batch_size=3) is True and np.array_equal(c.ask(3), nxt)
    with pytest.raises(ConfigError) as e:
        po.make(name, bounds=BOUNDS, popsize_factor=0)
    assert e.value.field == f"{name}.popsize_factor"


def test_ncma_recommends_the_distribution_mean_and_its_variants():
    opt = po.make("ncma", bounds=BOUNDS, seed=1, noisy=True, budget=200)
    drive(opt, 40, 4, sd=0.05)
    assert opt.recommendation_rule == "selected-mean"
    # in the interior the evaluated selected points' weighted mean is pycma's own new mean
    assert np.allclose(opt.recommend(), opt.from_unit(np.asarray(opt._es.result.xfavorite)), atol=1e-9)
    mean = po.make("ncma", bounds=BOUNDS, seed=1, noisy=True, budget=200, recommend="mean")
    drive(mean, 40, 4, sd=0.05)
    assert mean.recommendation_rule == "population-mean"
    assert np.allclose(mean.recommend(), mean.from_unit(np.asarray(mean._es.result.xfavorite)))
    avg = po.make("ncma", bounds=BOUNDS, seed=1, noisy=True, budget=200, recommend="mean-avg",
                  avg_generations=2)
    drive(avg, 40, 4, sd=0.05)
    assert avg.recommendation_rule == "mean-average"
    assert np.allclose(avg.recommend(), avg.from_unit(np.mean(avg._means[-2:], axis=0)))
    det = po.make("ncma", bounds=BOUNDS, seed=1, noisy=False)
    X, y = drive(det, 10, 4)
    assert det.recommendation_rule == "argmin-observed"
    assert np.allclose(det.recommend(), X[int(np.argmin(y))])
    # population: twice pycma's default under noise, the default without
    assert opt._es.popsize == 2 * (4 + int(3 * np.log(3)))
    assert det._es.popsize == 4 + int(3 * np.log(3))


def test_ncma_selected_mean_stays_among_the_evaluated_points_at_a_face():
    """Optimum beyond the lower face of x0: the recommendation is the recombination-weighted mean
    (pycma's weights) of the last generation's best points as evaluated (computed here from the
    told batches, one generation per batch)."""
    opt = po.make("ncma", bounds=[(0.0, 2.0), (0.0, 2.0)], seed=0, noisy=True, budget=400)
    def f(X):
        return (X[:, 0] + 0.3) ** 2 + (X[:, 1] - 1.0) ** 2
    for _ in range(12):
        X = opt.ask(opt.natural_batch)
        y = f(X)
        opt.tell(X, y)
    w = np.asarray(opt._es.sp.weights)[: opt._es.sp.weights.mu]
    ref = w @ X[np.argsort(y, kind="stable")[: w.size]] / w.sum()
    assert np.allclose(opt.recommend(), ref)
    assert X[:, 0].min() <= opt.recommend()[0] <= X[:, 0].max()


def test_ncma_sigma_cap_shrinks_the_search_on_schedule():
    opt = po.make("ncma", bounds=BOUNDS, seed=2, noisy=True, budget=200, sigma_final=0.01)
    drive(opt, 50, 4, sd=1.0)   # pure noise at this scale: CMA's own step size would not shrink
    t = opt.n_told / 200
    cap = 0.25 * (0.01 / 0.25) ** min(t, 1.0)
    sd = opt._es.sigma * np.sqrt(np.max(np.diag(opt._es.C)))
    assert sd <= 0.25 * (0.01 / 0.25) ** ((opt.n_told - opt._es.popsize) / 200) * (1 + 1e-9)
    assert cap < 0.25


def test_ncma_handles_one_dimension():
    opt = po.make("ncma", bounds=[(0.0, 3.0)], seed=0, noisy=True, budget=40)
    for _ in range(10):
        X = opt.ask(4)
        assert X.shape == (4, 1)
        opt.tell(X, (X[:, 0] - 2.0) ** 2)
    assert opt.recommend().shape == (1,)


def test_ncma_swoa_switches_phase_and_keeps_the_archive():
    opt = po.make("ncma-swoa", bounds=BOUNDS, seed=3, noisy=True, budget=100, switch=0.4)
    drive(opt, 10, 4, sd=0.02)
    assert opt.phase == 1 and opt.recommendation_rule == "population-mean"   # ncma-swoa keeps "mean"
    drive(opt, 15, 4, sd=0.02)
    assert opt.phase == 2 and opt.recommendation_rule == "model-min"
    assert opt._swoa.archive[0].shape[0] == opt.n_told, "phase 2 sees every evaluation"
    r = opt.to_unit(opt.recommend())
    lo, hi = opt._swoa.window_bounds()
    assert np.all(r >= 0) and np.all(r <= 1)
    # the recommendation is SWOA's model minimiser inside the window, or CMA's mean at the switch
    assert np.all((r >= lo - 1e-9) & (r <= hi + 1e-9)) or np.allclose(r, opt._cma_mean)


def test_botorch_peer_protocol_and_posterior_mean_rule():
    pytest.importorskip("torch")
    pytest.importorskip("botorch")
    opt = po.make("botorch", bounds=[(0.0, 1.0), (0.0, 1.0)], seed=0, noisy=True, budget=20,
                  n_initial_points=6, raw_samples=32, num_restarts=2)
    rng = np.random.default_rng(0)
    for _ in range(4):
        X = opt.ask(2)
        assert X.shape == (2, 2) and np.all((X >= 0) & (X <= 1))
        opt.tell(X, np.sum((X - 0.3) ** 2, axis=1) + 0.05 * rng.standard_normal(2))
    assert opt.recommendation_rule == "gp-posterior-mean"
    U, _ = opt.archive
    model = opt._fit()
    import torch

    with torch.no_grad():
        m = model.posterior(torch.tensor(U)).mean.squeeze(-1).numpy()
    assert np.allclose(opt.recommend(), U[int(np.argmax(m))]), "the evaluated point of best GP mean"
    with pytest.raises(ConfigError) as e:
        po.make("botorch", bounds=BOUNDS, max_points=2)
    assert e.value.field == "botorch.max_points"


def test_tune_and_cli_use_default_when_no_optimiser_is_named(monkeypatch):
    from pamtune.cli import tune as cli_tune
    from pamtune.params import load_params as load

    params = load("thesis-table1")
    ns = argparse.Namespace(objective=None, optimizer=None, budget=None, batch=None, bounds=None,
                            seed=None, noise=None, jitter=None, study=None, study_name=None,
                            bench=None, secret_file=None, out=None, duration=None, option=[])
    s = cli_tune.resolve_settings(ns, params)
    assert s["optimizer"] == po.DEFAULT
    from pamtune.study.runner import Study

    class Quad:
        names = ["kp", "ki", "kd"]
        noisy = True

        def evaluate(self, X, trial_ids):  # pragma: no cover - not called here
            raise AssertionError

    st = Study(Quad(), {"kp": (0, 1), "ki": (0, 1), "kd": (0, 1)}, budget=10)
    assert st.optimizer == po.DEFAULT and st.settings["optimizer"] == po.DEFAULT


def test_deployed_score_is_the_mean_over_fresh_noise_realisations():
    import pamtune
    from pamtune.study import tune
    from pamtune.study.evaluator import SimEvaluator
    from pamtune.study.result import DEPLOY_K

    params = pamtune.load_params("thesis-table1").replace({"scenario.duration_s": 0.3})
    res = tune(params, optimizer="random", budget=8, batch=8, seed=2, noise={"sensor_std": 0.0005})
    s = res.scores()
    d = s["deployed"]["recommended"]
    assert DEPLOY_K >= 100 and d["k"] == DEPLOY_K and d["failed"] == 0
    assert d["ci"][0] < d["mean"] < d["ci"][1]
    # by hand: the same K fresh realisations (ids never used by the study), their mean
    ev = res._study.evaluator
    x = np.array([list(res.recommended.values())])
    c = ev.evaluate(np.repeat(x, DEPLOY_K, axis=0), [f"deploy:0:{j}" for j in range(DEPLOY_K)]).costs
    assert d["mean"] == pytest.approx(float(np.mean(c)), rel=1e-12)
    assert not set(res.trial_ids) & {f"deploy:0:{j}" for j in range(DEPLOY_K)}
    assert d["mean"] != pytest.approx(s["recommended"], rel=1e-6), "noise in the loop changes the score"
    out = res.to_dict()
    assert out["deployed_objective"]["k"] == DEPLOY_K and "noise_free_objective" in out
    assert "fresh noise realisations" in res.summary_markdown()
    # a noise-free study has no deployed score (it equals the noise-free one)
    quiet = tune(params, optimizer="random", budget=8, batch=8, seed=2)
    assert quiet.scores()["deployed"] is None and quiet.to_dict()["deployed_objective"] is None
    assert isinstance(ev, SimEvaluator)


def test_study_batch_is_at_most_one_cma_generation():
    from pamtune.study.runner import Study

    class Quad:
        names = ["kp", "ki", "kd"]
        noisy = True
        preferred_batch = 64

        def evaluate(self, X, trial_ids):  # pragma: no cover - not called here
            raise AssertionError

    b = {"kp": (0, 1), "ki": (0, 1), "kd": (0, 1)}
    st = Study(Quad(), b, optimizer="ncma", budget=100)
    assert st.batch == po.make("ncma", [(0, 1)] * 3, noisy=True).natural_batch == 2 * (4 + int(3 * np.log(3)))
    assert Study(Quad(), b, optimizer="ncma", budget=100, batch=64).batch == 64  # explicit wins
    assert Study(Quad(), b, optimizer="swoa", budget=100).batch == 64


def test_smac_peer_protocol_and_incumbent_rule():
    pytest.importorskip("smac")
    kw = dict(bounds=[(0.0, 1.0), (0.0, 1.0)], seed=0, noisy=True, budget=20, n_initial_points=4)
    opt = po.make("smac", **kw)
    rng = np.random.default_rng(0)
    Xs, ys = [], []
    for _ in range(7):
        X = opt.ask(1)
        y = np.sum((X - 0.3) ** 2, axis=1) + 0.05 * rng.standard_normal(1)
        opt.tell(X, y)
        Xs.append(X)
        ys.append(y)
    assert opt.recommendation_rule == "smac-incumbent"
    inc = opt._smac.intensifier.get_incumbent()
    assert np.allclose(opt.recommend(), [inc["x0"], inc["x1"]])
    again = po.make("smac", **kw)
    assert again.replay(np.vstack(Xs), np.concatenate(ys)) is True, "seeded SMAC replays exactly"


# ------------------------------------------------------------------------- ncma-auto (issue 14)
def _rotated_ellipsoid(U):
    q, _ = np.linalg.qr(np.random.default_rng(3).standard_normal((3, 3)))
    Z = (np.atleast_2d(U) - 0.4) @ q.T
    return np.sum(Z ** 2 * np.array([1.0, 30.0, 900.0]), axis=1)


def test_landscape_test_separates_additive_separable_from_coupled_multiplicative():
    from pamtune.optim.hybrid import landscape_test
    rng = np.random.default_rng(0)
    U = rng.random((150, 3))
    sep = np.sum((U - 0.3) ** 2, axis=1) * 10 + np.sin(6 * U[:, 0])      # sum of 1-D terms
    a = landscape_test(U, sep + 0.5 * rng.standard_normal(150))           # additive noise
    assert a["sep_ratio"] < 1.05 and abs(a["het_rho"]) < 0.3
    f = _rotated_ellipsoid(U)
    b = landscape_test(U, f * np.exp(rng.standard_normal(150)))           # multiplicative noise
    assert b["sep_ratio"] > 1.05 or b["het_rho"] > 0.55
    c = landscape_test(U, f + 0.01 * rng.standard_normal(150))            # coupled, additive
    assert c["sep_ratio"] > 2.0
    assert landscape_test(U[:8], sep[:8]) is None                         # too few points


def test_ncma_auto_is_an_ncma_run_unless_it_hands_off():
    kw = dict(bounds=[(0.0, 1.0)] * 3, seed=5, noisy=True, budget=64)
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    a, b = po.make("ncma-auto", **kw), po.make("ncma", **kw)
    for _ in range(64):
        Xa, Xb = a.ask(1), b.ask(1)
        assert np.array_equal(Xa, Xb)
        a.tell(Xa, _rotated_ellipsoid(Xa) * np.exp(rng_a.standard_normal(1)))
        b.tell(Xb, _rotated_ellipsoid(Xb) * np.exp(rng_b.standard_normal(1)))
    assert a.decision["to"] == "ncma" and a.decision["at"] == 16
    assert np.array_equal(a.recommend(), b.recommend())


def test_ncma_auto_hands_a_separable_additive_landscape_to_swoa():
    from pamtune.optim.benchmark import PROBLEMS
    p = PROBLEMS["J1"]
    opt = po.make("ncma-auto", bounds=p.bounds, seed=1, noisy=True, budget=100)
    noise = np.random.default_rng([1, p.index])
    X_all = []
    while not opt.done:
        X = opt.ask(1)
        X_all.append(X[0])
        opt.tell(X, p.f(X) + p.noise_sd * noise.standard_normal(1))
    assert opt.decision["to"] == "swoa" and opt.phase == 2
    assert opt.recommendation_rule == "model-min"
    late = np.array(X_all[60:])            # swoa's scheduled windows: narrower than the box
    assert np.all(np.ptp(late, axis=0) < 0.8 * 10.0)
    r = opt.recommend()
    assert np.all(np.abs(r) <= 5.0)
    with pytest.raises(ConfigError) as e:
        po.make("ncma-auto", bounds=p.bounds, probe=1.5)
    assert e.value.field == "ncma-auto.probe"
