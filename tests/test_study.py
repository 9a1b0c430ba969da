"""Studies: determinism, resume by replay through SQLite, partial batches, noise, errors."""
from __future__ import annotations

import math

import numpy as np
import optuna
import pytest

import pamtune
from pamtune import sim
from pamtune.errors import ConfigError
from pamtune.study import (EvalResult, NoiseSpec, SimEvaluator, Study, StudyMismatchError,
                           StudyStore, trial_id_for, tune)

optuna.logging.set_verbosity(optuna.logging.WARNING)

BOUNDS = {"kp": (0.0, 5000.0), "ki": (0.0, 4000.0), "kd": (0.0, 20.0)}


@pytest.fixture(scope="module")
def params():
    return pamtune.load_params("thesis-table1").replace({"scenario.duration_s": 0.3})


def _hist_equal(a, b):
    Xa, ya = a.history
    Xb, yb = b.history
    return Xa.shape == Xb.shape and np.array_equal(Xa, Xb) and np.array_equal(ya, yb)


def _stored(db, name):
    st = optuna.load_study(study_name=name, storage=f"sqlite:///{db}")
    tr = [t for t in st.get_trials(deepcopy=False) if "pamtune" in t.user_attrs]
    tr.sort(key=lambda t: t.user_attrs["pamtune"]["eval"])
    return st, tr


def test_determinism_in_memory(params):
    a = tune(params, budget=40, batch=8, seed=5)
    b = tune(params, budget=40, batch=8, seed=5)
    c = tune(params, budget=40, batch=8, seed=6)
    assert _hist_equal(a, b)
    assert a.recommended == b.recommended
    assert not np.array_equal(a.history[0], c.history[0])
    assert a.n_evaluations == 40 and a.storage_url == "memory"


def test_simevaluator_one_simulate_batch_call_per_ask(params, monkeypatch):
    calls = []
    real = sim.simulate_batch

    def counting(*args, **kw):
        calls.append(len(next(iter(kw["inputs"].values()))))
        return real(*args, **kw)

    monkeypatch.setattr(sim, "simulate_batch", counting)
    ev = SimEvaluator(params, "iae")
    res = Study(ev, BOUNDS, optimizer="random", budget=30, batch=8, seed=0, study_name="count").run()
    assert ev.calls == 4
    assert calls == [8, 8, 8, 6]
    assert res.n_evaluations == 30


def test_sqlite_resume_after_crash_in_evaluate_equals_uninterrupted(params, tmp_path):
    db = tmp_path / "runs.db"
    ref = tune(params, budget=48, batch=8, seed=2, study_name="s")

    class Crashing(SimEvaluator):
        def evaluate(self, X, trial_ids):
            if self.calls == 3:
                raise KeyboardInterrupt  # the process dies while batch 3 is running
            return super().evaluate(X, trial_ids)

    with pytest.raises(KeyboardInterrupt):
        Study(Crashing(params, "iae"), BOUNDS, budget=48, batch=8, seed=2, storage=str(db),
              study_name="s").run()
    _, tr = _stored(db, "s")
    assert len(tr) == 24  # three whole batches persisted, nothing of batch 3
    ev = SimEvaluator(params, "iae")
    res = Study(ev, BOUNDS, budget=48, batch=8, seed=2, storage=str(db), study_name="s").run()
    assert res.n_replayed == 24 and res.n_evaluated == 24 and ev.calls == 3
    assert _hist_equal(res, ref)
    _, tr = _stored(db, "s")
    assert [t.user_attrs["pamtune"]["eval"] for t in tr] == list(range(48))
    X = np.array([[t.params[k] for k in BOUNDS] for t in tr])
    assert np.array_equal(X, ref.history[0])
    # a rerun of a finished study evaluates nothing
    ev2 = SimEvaluator(params, "iae")
    again = Study(ev2, BOUNDS, budget=48, batch=8, seed=2, storage=str(db), study_name="s").run()
    assert ev2.calls == 0 and again.n_replayed == 48 and _hist_equal(again, ref)
    assert again.recommended == ref.recommended


def test_partly_written_batch_is_completed_without_repeats(params, tmp_path, monkeypatch):
    db = tmp_path / "p.db"
    ref = tune(params, budget=40, batch=8, seed=4, study_name="p")
    real_write = StudyStore.write
    state = {"n": 0}

    def dying_write(self, records):
        for r in records:
            if state["n"] == 19:  # killed after 3 of the 8 trials of batch 2 were committed
                raise SystemExit("killed")
            real_write(self, [r])
            state["n"] += 1

    monkeypatch.setattr(StudyStore, "write", dying_write)
    with pytest.raises(SystemExit):
        Study(SimEvaluator(params, "iae"), BOUNDS, budget=40, batch=8, seed=4, storage=str(db),
              study_name="p").run()
    monkeypatch.setattr(StudyStore, "write", real_write)
    _, tr = _stored(db, "p")
    assert len(tr) == 19
    rows = []

    class Counting(SimEvaluator):
        def evaluate(self, X, trial_ids):
            rows.append(list(trial_ids))
            return super().evaluate(X, trial_ids)

    res = Study(Counting(params, "iae"), BOUNDS, budget=40, batch=8, seed=4, storage=str(db),
                study_name="p").run()
    # only the 5 missing points of batch 2 are evaluated, then batches 3 and 4
    assert [len(r) for r in rows] == [5, 8, 8]
    done_ids = {t.user_attrs["pamtune"]["trial_id"] for t in tr}
    assert not done_ids & {i for r in rows for i in r}
    assert _hist_equal(res, ref) and res.recommended == ref.recommended
    _, tr = _stored(db, "p")
    assert sorted(t.user_attrs["pamtune"]["eval"] for t in tr) == list(range(40))


def test_settings_mismatch_and_replay_mismatch_are_clear(params, tmp_path):
    db = str(tmp_path / "m.db")
    tune(params, budget=16, batch=8, seed=1, storage=db, study_name="m")
    with pytest.raises(ConfigError, match="seed") as e:
        tune(params, budget=16, batch=8, seed=2, storage=db, study_name="m")
    assert e.value.field == "--study-name"
    with pytest.raises(ConfigError, match="objective"):
        tune(params, objective="itae", budget=16, batch=8, seed=1, storage=db, study_name="m")
    # same recorded settings but a history the optimiser would not ask (e.g. other code)
    st = optuna.load_study(study_name="m", storage=f"sqlite:///{db}")
    attrs = dict(st.user_attrs["pamtune"])
    attrs["seed"] = 9
    st.set_user_attr("pamtune", attrs)
    with pytest.raises(StudyMismatchError, match="replayed optimiser asks"):
        tune(params, budget=16, batch=8, seed=9, storage=db, study_name="m")


def test_budget_extension_keeps_history(params, tmp_path):
    db = str(tmp_path / "e.db")
    a = tune(params, budget=16, batch=8, seed=3, storage=db, study_name="e")
    b = tune(params, budget=32, batch=8, seed=3, storage=db, study_name="e")
    assert b.n_replayed == 16 and b.n_evaluated == 16
    assert np.array_equal(b.history[0][:16], a.history[0])
    _, tr = _stored(tmp_path / "e.db", "e")
    assert len(tr) == 32


def test_study_attrs_and_failed_trials(params, tmp_path):
    db = str(tmp_path / "f.db")

    class HalfFailing(SimEvaluator):
        def evaluate(self, X, trial_ids):
            r = super().evaluate(X, trial_ids)
            c = r.costs.copy()
            c[::2] = np.inf  # e.g. diverged
            return EvalResult(c, np.where(np.isinf(c), 3, r.status), r.metrics)

    told = []
    res = Study(HalfFailing(params, "iae"), BOUNDS, optimizer="random", budget=16, batch=8, seed=0,
                storage=db, study_name="f").run()
    st, tr = _stored(tmp_path / "f.db", "f")
    states = [t.state for t in tr]
    assert states.count(optuna.trial.TrialState.FAIL) == 8
    assert all(t.value is None for t in tr if t.state == optuna.trial.TrialState.FAIL)
    assert all(t.user_attrs["pamtune"]["status"] == 3 for t in tr if t.state == optuna.trial.TrialState.FAIL)
    assert np.isinf(res.history[1][::2]).all() and np.isfinite(res.history[1][1::2]).all()
    meta = st.user_attrs["pamtune"]
    assert meta["optimizer"] == "random" and meta["names"] == ["kp", "ki", "kd"] and meta["seed"] == 0
    assert "[muscle]" in st.user_attrs["config_toml"]
    rec = st.user_attrs["recommended"]
    assert rec["n_evals"] == 16 and set(rec["gains"]) == set(BOUNDS) and rec["rule"] and rec["finished"]
    assert set(tr[1].user_attrs["metrics"]) >= {"t98", "overshoot_pct", "iae"}
    # the replay tells the failed evaluations as inf again
    res2 = Study(SimEvaluator(params, "iae"), BOUNDS, optimizer="random", budget=16, batch=8, seed=0,
                 storage=db, study_name="f").run()
    assert np.array_equal(res2.history[1], res.history[1]) and not told


def test_noise_reproducible_by_trial_id(params):
    X = np.array([[800.0, 100.0, 16.0], [600.0, 300.0, 10.0], [800.0, 100.0, 16.0]])
    ids = ["s:000000-a", "s:000001-b", "s:000002-c"]
    nz = NoiseSpec(sensor_std=0.0005, jitter=0.05, seed=7)
    ev = SimEvaluator(params, "iae", noise=nz)
    a, b = ev.evaluate(X, ids), ev.evaluate(X, ids)
    assert np.array_equal(a.costs, b.costs)
    assert a.costs[0] != a.costs[2]  # same gains, different trial id -> different noise
    clean = ev.noise_free().evaluate(X, ids)
    assert clean.costs[0] == clean.costs[2] and not np.allclose(a.costs, clean.costs)
    other = SimEvaluator(params, "iae", noise=NoiseSpec(0.0005, 0.05, seed=8)).evaluate(X, ids)
    assert not np.array_equal(other.costs, a.costs)
    # plant jitter is a function of the trial id alone (not of the position in the batch)
    sub = ev.evaluate(X[[2, 0]], [ids[2], ids[0]])
    f = "jitter:supply.gauge_pressure_pa"
    assert sub.metrics[f][0] == a.metrics[f][2] and sub.metrics[f][1] == a.metrics[f][0]
    fac = a.metrics[f] / params["supply.gauge_pressure_pa"]
    assert np.all(np.abs(fac - 1) <= 0.05) and len(set(fac)) == 3


def test_sensor_noise_independent_of_batch_position(params):
    from pamtune.study.evaluator import _simulate_batch_takes_seeds

    if not _simulate_batch_takes_seeds():
        pytest.skip("pamtune.simulate_batch has no per-instance seeds= yet: sensor noise depends "
                    "on the trial ids of the whole call (docs/studies.md)")
    X = np.array([[800.0, 100.0, 16.0], [600.0, 300.0, 10.0]])
    ev = SimEvaluator(params, "iae", noise=NoiseSpec(sensor_std=0.0005, seed=1))
    a = ev.evaluate(X, ["i0", "i1"])
    b = ev.evaluate(X[::-1], ["i1", "i0"])
    assert np.array_equal(a.costs, b.costs[::-1])


def test_noisy_study_reproducible_and_flags_noise(params):
    a = tune(params, budget=24, batch=8, seed=1, noise={"sensor_std": 0.0005, "jitter": 0.05})
    b = tune(params, budget=24, batch=8, seed=1, noise={"sensor_std": 0.0005, "jitter": 0.05})
    assert a.noisy and _hist_equal(a, b)
    assert "noise" in a.study_name
    assert a.recommendation_rule != "argmin-observed"  # swoa's noise-robust rule
    s = a.scores()
    assert math.isfinite(s["recommended"])


def test_trial_ids_deterministic_and_protocol_safe():
    x = np.array([1.0, 2.0, 3.0])
    t = trial_id_for("cfg iae/swoa", 7, x)
    assert t == trial_id_for("cfg iae/swoa", 7, x.copy())
    assert t != trial_id_for("cfg iae/swoa", 7, x + 1e-12)
    import re

    assert re.match(r"^[A-Za-z0-9_.:\-]{1,128}$", t) and ":000007-" in t


@pytest.mark.parametrize("kw,field", [
    ({"bounds": {"kp": (5, 1), "ki": (0, 1), "kd": (0, 1)}}, "bounds.kp"),
    ({"bounds": {"kp": (-5, 1), "ki": (0, 1), "kd": (0, 1)}}, "bounds.kp"),
    ({"bounds": {"kp": (0, math.inf), "ki": (0, 1), "kd": (0, 1)}}, "bounds.kp"),
    ({"bounds": "kp=0:5,ki=0"}, "bounds"),
    ({"bounds": {"bogus": (0, 1)}}, "bounds.bogus"),
    ({"budget": 0}, "budget"),
    ({"budget": 2.5}, "budget"),
    ({"batch": 0}, "batch"),
    ({"seed": -1}, "seed"),
    ({"objective": "nope"}, "objective"),
    ({"optimizer": "nope"}, "optimizer"),
    ({"optimizer": "swoa", "options": {"no_such_option": 1}}, "option swoa.no_such_option"),
])
def test_bad_arguments_name_field_and_value(params, kw, field):
    args = {"budget": 8, "batch": 8, **kw}
    with pytest.raises(ConfigError) as e:
        tune(params, **args)
    assert e.value.field == field
    bad = next(iter(kw.values()))
    assert str(e.value).count("got") == 1 and "allowed" in str(e.value)
    if not isinstance(bad, dict):
        assert repr(bad) in str(e.value) or str(bad) in str(e.value)


def test_report_files(params, tmp_path):
    res = tune(params, budget=16, batch=8, seed=0)
    paths = res.report(str(tmp_path / "rep"))
    for k in ("convergence", "response", "summary", "json"):
        assert (tmp_path / "rep" / paths[k].split("/")[-1]).stat().st_size > 0
    md = (tmp_path / "rep" / "summary.md").read_text()
    assert "Table 3 test 1" in md and "778.1981" in md
    d = res.to_dict()
    assert len(d["thesis"]) == 8 and all(math.isfinite(r["cost"]) for r in d["thesis"])
    fig = res.plot(str(tmp_path / "conv.png"))
    assert (tmp_path / "conv.png").stat().st_size > 0 and fig.axes[0].get_xlabel() == "evaluations"
    conv = res.convergence()
    assert conv["best_so_far"].shape == (16,) and np.all(np.diff(conv["best_so_far"]) <= 0)
    assert list(conv["rec_evals"]) == [8, 16]


def test_top_level_tune_is_the_study_api():
    assert pamtune.tune is tune


def test_recommendation_history_is_thinned_but_ends_at_the_last_evaluation(params):
    """One recommend() per recorded point (they can cost a GP fit each): every batch up to 20
    evaluations, then every ~15 % more, and always the final one."""
    r = tune(params, optimizer="random", budget=200, batch=2, seed=1, noise={"sensor_std": 1e-4})
    rn = r.recommendation_history[0]
    assert rn[-1] == 200 and len(rn) < 45 and list(rn) == sorted(set(rn))
    assert all(b - a == 2 for a, b in zip(rn, rn[1:]) if b <= 20)
    assert all(b <= 1.15 * a + 2 for a, b in zip(rn, rn[1:]) if a >= 20)
    assert len(r.convergence()["rec_cost"]) == len(rn[rn > 0])
