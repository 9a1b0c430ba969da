"""Use any pamtune optimiser as an Optuna sampler.

>>> import optuna, pamtune.optim as po
>>> sampler = po.as_optuna_sampler("swoa", seed=0, noisy=True, budget=60)
>>> study = optuna.create_study(sampler=sampler)          # any storage, e.g. "sqlite:///s.db"
>>> study.optimize(lambda t: (t.suggest_float("kp", 0, 10) - 3) ** 2, n_trials=60)  # doctest: +SKIP

How it maps Optuna onto the ask/tell protocol:

* The relative search space is the given ``search_space`` (a dict of ``FloatDistribution``) or,
  if none is given, the intersection of the float parameters of the completed trials (so the first
  trial is then sampled by ``RandomSampler``, like Optuna's ``CmaEsSampler`` does).  Log-scaled or
  stepped floats and other distributions are sampled independently (``RandomSampler``).
* ``sample_relative`` asks the optimiser for one point per trial; ``after_trial`` tells it the
  trial's value (``FAIL``/``PRUNED`` trials are told as failed evaluations, i.e. the worst value;
  ``direction="maximize"`` is told as ``-value``).
* On the first ``sample_relative`` of a sampler instance, the finished trials already in the study
  (a resumed sqlite study) are replayed in trial-number order with :meth:`Optimizer.replay`; with
  the same seed and sequential trials the resumed sampler is in the same state as the original.
* Only single-objective studies are supported.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ConfigError

try:
    import optuna
    from optuna.distributions import BaseDistribution, FloatDistribution
    from optuna.samplers import BaseSampler, RandomSampler
    from optuna.study import Study, StudyDirection
    from optuna.trial import FrozenTrial, TrialState
except ImportError as exc:  # pragma: no cover - optuna is a declared dependency
    raise ConfigError("optuna", None, "the 'optuna' package (pip install optuna)") from exc

__all__ = ["PamtuneSampler"]

_FINISHED = (TrialState.COMPLETE, TrialState.FAIL, TrialState.PRUNED)


def _usable(d: BaseDistribution) -> bool:
    return isinstance(d, FloatDistribution) and not d.log and d.step is None and d.low < d.high


class PamtuneSampler(BaseSampler):
    """Optuna sampler backed by a pamtune ask/tell optimiser.

    Parameters
    ----------
    name : str
        A name from :func:`pamtune.optim.available`.
    seed : int or None
        Seed of the optimiser and of the fallback ``RandomSampler``.
    noisy : bool
        Passed to :func:`pamtune.optim.make`.
    budget : int or None
        Passed to :func:`pamtune.optim.make` (planned number of trials).
    search_space : dict[str, FloatDistribution], optional
        Fixed relative search space; without it the space is inferred from completed trials.
    **options
        Algorithm options (validated now).
    """

    def __init__(self, name: str, seed: int | None = None, noisy: bool = False,
                 budget: int | None = None,
                 search_space: dict[str, BaseDistribution] | None = None, **options: Any) -> None:
        from . import make

        make(name, bounds=[(0.0, 1.0)], seed=seed, noisy=noisy, budget=budget, **options)  # validate
        if search_space is not None:
            for k, d in search_space.items():
                if not _usable(d):
                    raise ConfigError(f"search_space.{k}", d, "FloatDistribution(low < high) "
                                      "without log or step")
        self.name = name
        self.seed = seed
        self.noisy = noisy
        self.budget = budget
        self.options = options
        self._fixed_space = dict(search_space) if search_space is not None else None
        self._independent = RandomSampler(seed=seed)
        self.optimizer = None
        self._names: tuple[str, ...] = ()
        self._space: dict[str, FloatDistribution] = {}
        self._asked: dict[int, np.ndarray] = {}
        self._told: set[int] = set()

    # -- optuna hooks --------------------------------------------------------------------------
    def reseed_rng(self) -> None:
        self._independent.reseed_rng()

    def infer_relative_search_space(self, study: Study, trial: FrozenTrial) -> dict[str, BaseDistribution]:
        if self._fixed_space is not None:
            return dict(self._fixed_space)
        if self.optimizer is not None:
            return dict(self._space)
        space = optuna.search_space.intersection_search_space(
            study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
        return {k: d for k, d in sorted(space.items()) if _usable(d)}

    def sample_relative(self, study: Study, trial: FrozenTrial,
                        search_space: dict[str, BaseDistribution]) -> dict[str, Any]:
        if not search_space:
            return {}
        if len(study.directions) != 1:
            raise ConfigError("study.directions", study.directions, "a single objective")
        if self.optimizer is None:
            self._build(study, search_space)
        X = self.optimizer.ask(1)[0]
        self._asked[trial.number] = X
        return {k: float(X[i]) for i, k in enumerate(self._names)}

    def sample_independent(self, study: Study, trial: FrozenTrial, param_name: str,
                           param_distribution: BaseDistribution) -> Any:
        return self._independent.sample_independent(study, trial, param_name, param_distribution)

    def after_trial(self, study: Study, trial: FrozenTrial, state: TrialState,
                    values: list[float] | None) -> None:
        X = self._asked.pop(trial.number, None)
        if X is None or self.optimizer is None:
            return
        self.optimizer.tell(X[None, :], [self._value(study, state, values)])
        self._told.add(trial.number)

    # -- helpers -------------------------------------------------------------------------------
    @staticmethod
    def _value(study: Study, state: TrialState, values: list[float] | None) -> float:
        if state != TrialState.COMPLETE or not values:
            return float("nan")
        v = float(values[0])
        return -v if study.direction == StudyDirection.MAXIMIZE else v

    def _build(self, study: Study, space: dict[str, BaseDistribution]) -> None:
        from . import make

        self._names = tuple(sorted(space))
        self._space = {k: space[k] for k in self._names}
        bounds = [(space[k].low, space[k].high) for k in self._names]
        self.optimizer = make(self.name, bounds=bounds, seed=self.seed, noisy=self.noisy,
                              budget=self.budget, **self.options)
        past = [t for t in sorted(study.get_trials(deepcopy=False, states=_FINISHED),
                                  key=lambda t: t.number)
                if all(k in t.params for k in self._names) and t.number not in self._told]
        if past:
            Xh = np.array([[t.params[k] for k in self._names] for t in past], dtype=float)
            yh = [self._value(study, t.state, t.values) for t in past]
            self.replay_exact = self.optimizer.replay(Xh, yh, batch_size=1)
            self._told.update(t.number for t in past)
        else:
            self.replay_exact = True
