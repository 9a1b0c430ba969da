"""Persistent studies on Optuna storage (RDB on SQLite by default).

A pamtune study is one Optuna study (direction ``minimize``); every pamtune evaluation is one
Optuna trial written with :meth:`optuna.study.Study.add_trial` as soon as its batch returns:

=======================  =====================================================================
Optuna                   pamtune
=======================  =====================================================================
study user_attr          ``pamtune``: settings (optimiser, options, seed, names, bounds,
                         objective, batch, budget, noise, evaluator, version);
                         ``config_toml``: the full parameter set;
                         ``recommended``: the latest recommendation (gains, rule, evaluations)
trial params             the gains (``FloatDistribution(lo, hi)`` per name)
trial value / state      ``COMPLETE`` with the cost when it is finite; a failed evaluation
                         (diverged simulation, aborted experiment, non-finite cost) is stored as
                         ``FAIL`` (no value) and told to the optimiser as ``inf``
trial user_attrs         ``pamtune``: ``{eval, batch, pos, batch_size, trial_id, status, cost}``;
                         ``metrics``: ``{t98, overshoot_pct, iae, ...}`` (non-finite -> null)
=======================  =====================================================================

Only trials carrying the ``pamtune`` attribute are pamtune evaluations; anything else in the
study (a trial enqueued by hand, a RUNNING trial of another tool) is ignored on resume.

SQLite files are opened in WAL mode with ``synchronous=NORMAL``: a committed trial survives a
SIGKILL of the writer (not necessarily a power cut), readers such as ``optuna-dashboard`` do
not block the writer, and a commit costs no fsync.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError
from ..io import jsonable

__all__ = ["storage_url", "open_storage", "StudyStore", "TrialRecord", "MEMORY"]

#: The URL pamtune reports for in-memory storage.
MEMORY = "memory"


def storage_url(storage: str | os.PathLike | None) -> str:
    """Normalise a ``--study`` value: ``None``/``"memory"`` -> ``"memory"``, an RDB URL as is,
    any other string a SQLite file path -> ``sqlite:///ABSOLUTE_PATH``.

    Parameters
    ----------
    storage : str, PathLike or None

    Returns
    -------
    str
    """
    if storage is None:
        return MEMORY
    s = os.fspath(storage)
    if not isinstance(s, str) or not s.strip():
        raise ConfigError("--study", storage, "a SQLite file path, an RDB URL, or 'memory'")
    if s in (MEMORY, ":memory:"):
        return MEMORY
    if "://" in s:
        return s
    if os.path.isdir(s):
        raise ConfigError("--study", s, "a SQLite file path (this is a directory), or an RDB URL")
    parent = os.path.dirname(os.path.abspath(s))
    if not os.path.isdir(parent):
        raise ConfigError("--study", s, f"a path in an existing directory ({parent} does not exist)")
    return "sqlite:///" + os.path.abspath(s)


def _sqlite_pragmas(engine: Any) -> None:
    from sqlalchemy import event

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _rec: Any) -> None:  # pragma: no cover - exercised via sqlite
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.close()

    engine.dispose()  # connections opened during Optuna's schema check get the pragmas on reopen


def open_storage(storage: Any) -> tuple[Any, str]:
    """Build the Optuna storage for ``storage``.

    Parameters
    ----------
    storage : str, PathLike, optuna storage or None
        ``None``/``"memory"``: in-memory; a path: SQLite file; an RDB URL; or an Optuna storage
        object (used as is, e.g. a ``JournalStorage``).

    Returns
    -------
    (storage, url)
        The Optuna storage object and a printable URL.
    """
    import optuna

    if isinstance(storage, optuna.storages.BaseStorage):
        return storage, type(storage).__name__
    url = storage_url(storage)
    if url == MEMORY:
        return optuna.storages.InMemoryStorage(), MEMORY
    kw: dict[str, Any] = {}
    if url.startswith("sqlite"):
        kw["engine_kwargs"] = {"connect_args": {"timeout": 60}}
    try:
        st = optuna.storages.RDBStorage(url, **kw)
    except Exception as exc:  # bad URL, missing driver, unreachable server
        raise ConfigError("--study", url, f"a reachable Optuna RDB URL or SQLite path ({exc})") from None
    if url.startswith("sqlite"):
        _sqlite_pragmas(st.engine)
    return st, url


@dataclass
class TrialRecord:
    """One finished pamtune evaluation as stored."""

    eval: int
    batch: int
    pos: int
    batch_size: int
    x: np.ndarray
    cost: float
    status: int
    trial_id: str
    metrics: dict[str, float]
    number: int = -1


def _json_float(v: float) -> float | str | None:
    """A float in pamtune.io's JSON convention (NaN -> None, ±inf -> "inf"/"-inf"; read back by
    :meth:`StudyStore.records`: ``None`` -> NaN, the strings by ``float``)."""
    return jsonable(float(v))


class StudyStore:
    """The Optuna study behind a pamtune study (creation, settings check, trial I/O).

    Parameters
    ----------
    storage : Any
        See :func:`open_storage`.
    study_name : str
        Optuna study name.
    names : sequence of str
        Parameter names.
    bounds : ndarray, shape (d, 2)
        Box bounds (become the trials' ``FloatDistribution``).
    """

    def __init__(self, storage: Any, study_name: str, names: Sequence[str], bounds: np.ndarray) -> None:
        import optuna
        from optuna.distributions import FloatDistribution

        self._optuna = optuna
        self.storage, self.url = open_storage(storage)
        self.study_name = study_name
        self.names = list(names)
        self.bounds = np.asarray(bounds, dtype=float)
        self.distributions = {n: FloatDistribution(float(lo), float(hi))
                              for n, (lo, hi) in zip(self.names, self.bounds)}
        self.study: Any = None
        self.created = False

    def open(self, settings: Mapping[str, Any], config_toml: str,
             compare: Sequence[str]) -> dict[str, Any]:
        """Create the study, or load it and check its settings.

        Parameters
        ----------
        settings : mapping
            The ``pamtune`` study attribute for a new study.
        config_toml : str
            Parameter-set TOML text.
        compare : sequence of str
            Keys of ``settings`` that must equal the stored ones on resume.

        Returns
        -------
        dict
            The stored settings (``settings`` for a new study).

        Raises
        ------
        pamtune.errors.ConfigError
            The stored study has different settings (names the first differing key).
        """
        optuna = self._optuna
        try:
            self.study = optuna.load_study(study_name=self.study_name, storage=self.storage)
        except KeyError:
            self.study = optuna.create_study(study_name=self.study_name, storage=self.storage,
                                             direction="minimize")
            self.created = True
        attrs = self.study.user_attrs
        if self.created or "pamtune" not in attrs:
            if not self.created and self.study.trials:
                raise ConfigError("--study-name", self.study_name,
                                  "a new name or a pamtune study (this Optuna study has trials "
                                  "but no pamtune settings)")
            if self.study.direction != optuna.study.StudyDirection.MINIMIZE:
                raise ConfigError("--study-name", self.study_name, "a study with direction minimize")
            self.study.set_user_attr("pamtune", dict(settings))
            self.study.set_user_attr("config_toml", config_toml)
            return dict(settings)
        stored = attrs["pamtune"]
        for key in compare:
            a, b = _canon(stored.get(key)), _canon(settings.get(key))
            if a != b:
                raise ConfigError(
                    "--study-name", self.study_name,
                    f"a study created with the same settings: stored {key} = {stored.get(key)!r}, "
                    f"requested {settings.get(key)!r} (use another --study-name for new settings)")
        return dict(stored)

    # ------------------------------------------------------------------ trials
    def finished(self) -> list[TrialRecord]:
        """Finished pamtune evaluations (COMPLETE or FAIL with the ``pamtune`` attribute),
        sorted by evaluation index."""
        TS = self._optuna.trial.TrialState
        out: list[TrialRecord] = []
        for t in self.study.get_trials(deepcopy=False, states=(TS.COMPLETE, TS.FAIL)):
            a = t.user_attrs.get("pamtune")
            if not isinstance(a, dict) or "eval" not in a:
                continue
            try:
                x = np.array([float(t.params[n]) for n in self.names])
            except KeyError:
                raise ConfigError("--study-name", self.study_name,
                                  f"trials with parameters {self.names} (trial {t.number} has "
                                  f"{sorted(t.params)})") from None
            cost = float(t.value) if (t.state == TS.COMPLETE and t.value is not None) else math.inf
            m = {k: (math.nan if v is None else float(v)) for k, v in (t.user_attrs.get("metrics") or {}).items()}
            out.append(TrialRecord(int(a["eval"]), int(a["batch"]), int(a["pos"]), int(a["batch_size"]),
                                   x, cost, int(a.get("status", 0)), str(a.get("trial_id", "")), m,
                                   t.number))
        out.sort(key=lambda r: (r.eval, r.number))
        return out

    def write(self, records: Sequence[TrialRecord]) -> None:
        """Persist finished evaluations, one Optuna trial each (in order)."""
        from optuna.trial import TrialState, create_trial

        for r in records:
            finite = math.isfinite(r.cost)
            ua = {"pamtune": {"eval": r.eval, "batch": r.batch, "pos": r.pos,
                              "batch_size": r.batch_size, "trial_id": r.trial_id,
                              "status": int(r.status), "cost": _json_float(r.cost) if finite else "inf"},
                  "metrics": {k: _json_float(v) for k, v in r.metrics.items()}}
            params = {n: float(v) for n, v in zip(self.names, r.x)}
            trial = create_trial(state=TrialState.COMPLETE if finite else TrialState.FAIL,
                                 value=float(r.cost) if finite else None, params=params,
                                 distributions=self.distributions, user_attrs=ua)
            self.study.add_trial(trial)

    def set_attr(self, key: str, value: Any) -> None:
        """Set a study user attribute."""
        self.study.set_user_attr(key, value)

    def get_attr(self, key: str, default: Any = None) -> Any:
        """A study user attribute (``default`` if absent)."""
        return self.study.user_attrs.get(key, default)


def _canon(v: Any) -> Any:
    """Normalise JSON-ish values for comparison (tuples -> lists, ints -> floats)."""
    if isinstance(v, Mapping):
        return {str(k): _canon(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_canon(x) for x in v]
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if isinstance(v, (int, float, np.integer, np.floating)):
        return float(v)
    return str(v)
