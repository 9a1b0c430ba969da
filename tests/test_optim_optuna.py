"""pamtune optimisers as Optuna samplers, inside real Optuna studies."""
from __future__ import annotations

import numpy as np
import optuna
import pytest
from optuna.distributions import FloatDistribution

import pamtune.optim as po
from pamtune.errors import ConfigError

optuna.logging.set_verbosity(optuna.logging.WARNING)
OWN = po.available(include_peers=False)
SPACE = {"kp": FloatDistribution(0.0, 10.0), "ki": FloatDistribution(-2.0, 2.0)}


def objective(trial):
    kp = trial.suggest_float("kp", 0.0, 10.0)
    ki = trial.suggest_float("ki", -2.0, 2.0)
    return (kp - 3.0) ** 2 + (ki - 0.5) ** 2


@pytest.mark.parametrize("storage", ["memory", "sqlite"])
@pytest.mark.parametrize("name", OWN)
def test_sampler_in_real_study(name, storage, tmp_path):
    url = None if storage == "memory" else f"sqlite:///{tmp_path / 's.db'}"
    sampler = po.as_optuna_sampler(name, seed=0, budget=16)
    assert isinstance(sampler, optuna.samplers.BaseSampler)
    study = optuna.create_study(sampler=sampler, storage=url)
    study.optimize(objective, n_trials=16)
    trials = study.get_trials()
    assert len(trials) == 16 and all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    opt = sampler.optimizer
    assert opt is not None and opt.n_told >= 15  # trial 0 is random (space inferred), then replayed
    for t in trials:
        assert 0 <= t.params["kp"] <= 10 and -2 <= t.params["ki"] <= 2
    # trials after the first one were asked by the pamtune optimiser
    U, y = opt.archive
    assert np.allclose(sorted(y), sorted(t.value for t in trials))


@pytest.mark.parametrize("name", ["swoa", "sa", "ga"])
def test_sampler_resume_from_sqlite_is_exact(name, tmp_path):
    url = f"sqlite:///{tmp_path / 'r.db'}"
    ref = optuna.create_study(sampler=po.as_optuna_sampler(name, seed=3, search_space=SPACE))
    ref.optimize(objective, n_trials=16)
    s1 = optuna.create_study(study_name="r", storage=url,
                             sampler=po.as_optuna_sampler(name, seed=3, search_space=SPACE))
    s1.optimize(objective, n_trials=10)
    s2 = optuna.load_study(study_name="r", storage=url,
                           sampler=po.as_optuna_sampler(name, seed=3, search_space=SPACE))
    s2.optimize(objective, n_trials=6)
    assert s2.sampler.replay_exact
    a = [t.params for t in ref.get_trials()]
    b = [t.params for t in s2.get_trials()]
    assert a == b, "a resumed study continues exactly like an uninterrupted one"


def test_sampler_failed_trials_and_maximize():
    sampler = po.as_optuna_sampler("swoa", seed=0, search_space=SPACE)
    study = optuna.create_study(sampler=sampler, direction="maximize")

    def obj(trial):
        kp = trial.suggest_float("kp", 0.0, 10.0)
        trial.suggest_float("ki", -2.0, 2.0)
        if trial.number % 5 == 0:
            raise optuna.TrialPruned()
        return -((kp - 3.0) ** 2)

    study.optimize(obj, n_trials=30)
    U, y = sampler.optimizer.archive
    assert np.isposinf(y).sum() == 6, "pruned trials are failed evaluations (worst)"
    assert np.nanmin(y[np.isfinite(y)]) >= 0, "maximised values are told negated"


def test_sampler_validates_name_and_options():
    with pytest.raises(ConfigError):
        po.as_optuna_sampler("nope")
    with pytest.raises(ConfigError):
        po.as_optuna_sampler("swoa", bogus=1)
    with pytest.raises(ConfigError):
        po.as_optuna_sampler("swoa", search_space={"a": FloatDistribution(1e-3, 1.0, log=True)})
