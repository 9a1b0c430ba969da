"""Persistent, resumable controller-tuning studies (thesis 6.8) on Optuna storage.

The common case::

    import pamtune
    from pamtune.study import tune
    res = tune("thesis-table1", objective="iae", optimizer="swoa", budget=500,
               bounds={"kp": (0, 5000), "ki": (0, 4000), "kd": (0, 20)}, storage="runs.db")
    res.recommended, res.best_observed, res.report("report/")

* :func:`tune` / :class:`Study`: ask -> evaluate -> persist -> tell; resume by replay.
* :class:`Evaluator` protocol, :class:`SimEvaluator` (batched simulator, optional bench-like noise
  :class:`NoiseSpec`); the bench client ``pamtune.bench.client.BenchEvaluator`` implements the same
  protocol.
* Storage: :mod:`pamtune.study.storage` (Optuna RDB on SQLite by default; in memory with
  ``storage=None``).

See docs/studies.md.
"""
from __future__ import annotations

from .evaluator import EvalResult, Evaluator, NoiseSpec, SimEvaluator, seed_from_id
from .result import THESIS_GAINS, TuneResult
from .runner import (DEFAULT_BOUNDS, Study, StudyFailedError, StudyMismatchError, default_study_name, parse_bounds,
                     trial_id_for, tune)
from .storage import StudyStore, open_storage, storage_url

__all__ = ["tune", "Study", "StudyMismatchError", "StudyFailedError", "TuneResult", "Evaluator", "EvalResult", "SimEvaluator",
           "NoiseSpec", "seed_from_id", "THESIS_GAINS", "DEFAULT_BOUNDS", "default_study_name",
           "parse_bounds", "trial_id_for", "StudyStore", "open_storage", "storage_url"]
