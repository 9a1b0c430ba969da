"""Evaluators: what turns a batch of gain vectors into costs (simulator or bench).

The study loop (:mod:`pamtune.study.runner`) only talks to the :class:`Evaluator` protocol::

    res = evaluator.evaluate(X, trial_ids)     # X: (n, d) in the order of evaluator.names
    res.costs, res.status, res.metrics          # (n,), (n,), {name: (n,)}

:class:`SimEvaluator` sends each batch through :func:`pamtune.simulate_batch` in one call and can
inject bench-like noise (:class:`NoiseSpec`): sensor noise inside the closed loop and per-evaluation
plant-parameter jitter, both drawn from seeds derived from the trial id, so an evaluation is
reproducible from its id alone. The bench client (``pamtune.bench.client.BenchEvaluator``)
implements the same protocol.
"""
from __future__ import annotations

import hashlib
import inspect
from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

from ..errors import ConfigError

__all__ = ["EvalResult", "Evaluator", "NoiseSpec", "SimEvaluator", "seed_from_id",
           "DEFAULT_JITTER_FIELDS", "STORED_METRICS"]

#: Plant parameters jittered by ``NoiseSpec(jitter=x)`` (each by its own factor in [1-x, 1+x]).
DEFAULT_JITTER_FIELDS = ("supply.gauge_pressure_pa", "muscle.damping_n_s_per_m")

#: Metrics of the simulator kept per evaluation (stored as Optuna trial user attributes).
STORED_METRICS = ("iae", "itae", "ise", "direct", "t98", "rise_time", "overshoot_pct", "t_settle",
                  "final_y", "max_pressure_pa")


@dataclass
class EvalResult:
    """Result of evaluating one batch.

    Attributes
    ----------
    costs : ndarray, shape (n,)
        Objective per point; non-finite (``inf``/``nan``) marks a failed evaluation (diverged
        simulation, aborted bench experiment).
    status : ndarray of int, shape (n,)
        Status code per point (simulator: 0 ok, 1 crossed, 2 capped, 3 diverged, 4 geometry; the
        bench client documents its own codes). Informational: the cost decides success.
    metrics : dict of str to ndarray
        Per-point metrics (each of shape (n,)), e.g. ``t98``, ``overshoot_pct``.
    info : dict
        Per-batch extras (e.g. the noise seeds used), not stored per trial.
    """

    costs: np.ndarray
    status: np.ndarray
    metrics: dict[str, np.ndarray] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.costs = np.asarray(self.costs, dtype=float).reshape(-1)
        self.status = np.asarray(self.status, dtype=int).reshape(-1)
        if self.status.shape != self.costs.shape:
            raise ConfigError("EvalResult.status", self.status.shape, f"shape {self.costs.shape}")
        self.metrics = {k: np.broadcast_to(np.asarray(v, dtype=float), self.costs.shape)
                        for k, v in self.metrics.items()}


@runtime_checkable
class Evaluator(Protocol):
    """What a study needs from a simulator or a bench.

    Attributes
    ----------
    names : list of str
        Parameter names, in the column order of ``X`` (e.g. ``["kp", "ki", "kd"]``).
    noisy : bool
        The costs are noisy (the optimiser then uses its noise-robust settings and recommendation
        rule).

    Notes
    -----
    ``evaluate`` must be *idempotent per trial id*: the study derives trial ids deterministically
    (study name, evaluation index, point), and re-sends the same id after a crash when the result
    was not stored. A bench server may replay a stored result for a known id; a simulator derives
    its noise from the id. It must not raise for a failed evaluation: return a non-finite cost.
    """

    names: list[str]
    noisy: bool

    def evaluate(self, X: np.ndarray, trial_ids: list[str]) -> EvalResult:
        """Evaluate the rows of ``X`` (shape (n, d)); ``trial_ids`` has one id per row."""
        ...


def trial_matrix(X: Any, trial_ids: Sequence[str], names: Sequence[str]) -> np.ndarray:
    """``X`` as a float matrix of shape (n, len(names)), checked against one trial id per row.

    Raises
    ------
    ConfigError
        The shape does not match the parameter names or the number of trial ids.
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    if X.shape[1] != len(names) or len(trial_ids) != X.shape[0]:
        raise ConfigError("evaluate(X, trial_ids)", f"X{X.shape}, {len(trial_ids)} ids",
                          f"X of shape (n, {len(names)}) and n trial ids")
    return X


def seed_from_id(*parts: Any) -> int:
    """A 63-bit seed that is a pure function of ``parts`` (stable across runs and machines).

    Parameters
    ----------
    *parts
        Strings or numbers (e.g. a base seed, a purpose tag and a trial id).

    Returns
    -------
    int
    """
    h = hashlib.blake2b("\x1f".join(str(p) for p in parts).encode(), digest_size=8)
    return int.from_bytes(h.digest(), "little") >> 1


@dataclass(frozen=True)
class NoiseSpec:
    """Bench-like noise injected into simulated evaluations.

    Parameters
    ----------
    sensor_std : float
        Standard deviation of the Gaussian sensor noise (``sensor.noise_std``, load units: m for
        the mass-spring, deg for the arm); 0 = none.
    jitter : float
        Relative plant-parameter jitter: each field in ``jitter_fields`` is multiplied per
        evaluation by a factor drawn uniformly from ``[1 - jitter, 1 + jitter]``; 0 = none.
    jitter_fields : tuple of str
        Per-instance fields (``section.name``) to jitter.
    seed : int
        Base seed combined with each trial id.
    """

    sensor_std: float = 0.0
    jitter: float = 0.0
    jitter_fields: tuple[str, ...] = DEFAULT_JITTER_FIELDS
    seed: int = 0

    def __post_init__(self) -> None:
        for name, v, hi in (("noise", self.sensor_std, None), ("jitter", self.jitter, 0.95)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0 \
                    or (hi is not None and v > hi):
                raise ConfigError(name, v, "a finite number >= 0" + (f" and <= {hi}" if hi else ""))
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ConfigError("noise.seed", self.seed, "an integer >= 0")
        from ..sim.pack import resolve_key

        for f in self.jitter_fields:
            resolve_key(f)  # raises ConfigError for a field that is not per-instance

    @property
    def active(self) -> bool:
        """True when any noise is injected."""
        return self.sensor_std > 0 or self.jitter > 0

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON description (stored with the study)."""
        return {"sensor_std": float(self.sensor_std), "jitter": float(self.jitter),
                "jitter_fields": list(self.jitter_fields), "seed": int(self.seed)}

    @classmethod
    def from_any(cls, noise: "NoiseSpec | float | Mapping[str, Any] | None") -> "NoiseSpec | None":
        """Accept ``None``, a sensor-noise std (float), a mapping of the fields, or a NoiseSpec."""
        if noise is None or isinstance(noise, NoiseSpec):
            return noise
        if isinstance(noise, Mapping):
            kw = dict(noise)
            if "jitter_fields" in kw:
                kw["jitter_fields"] = tuple(kw["jitter_fields"])
            unknown = set(kw) - {"sensor_std", "jitter", "jitter_fields", "seed"}
            if unknown:
                raise ConfigError("noise", noise, "keys sensor_std, jitter, jitter_fields, seed")
            return cls(**kw)
        if isinstance(noise, (int, float)) and not isinstance(noise, bool):
            return cls(sensor_std=float(noise))
        raise ConfigError("noise", noise, "None, a sensor-noise std, a mapping or a NoiseSpec")


_SB_HAS_SEEDS: bool | None = None


def _simulate_batch_takes_seeds() -> bool:
    """True if :func:`pamtune.simulate_batch` accepts per-instance ``seeds=``."""
    global _SB_HAS_SEEDS
    if _SB_HAS_SEEDS is None:
        from .. import sim

        _SB_HAS_SEEDS = "seeds" in inspect.signature(sim.simulate_batch).parameters
    return _SB_HAS_SEEDS


class SimEvaluator:
    """Evaluate gain vectors on the batched simulator, optionally with bench-like noise.

    Parameters
    ----------
    params : ParameterSet or str
        The system (a parameter set, a named set or a TOML path).
    objective : str or callable
        Objective (see :func:`pamtune.objectives.available`).
    names : sequence of str
        Per-instance inputs tuned, in the column order of ``X`` (``kp``, ``ki``, ``kd`` or any
        per-instance ``section.name`` field).
    noise : NoiseSpec, float, mapping or None
        Injected noise (``None``: deterministic evaluations).
    seed : int or None
        Overrides ``noise.seed`` when given.
    backend, threads : optional
        Passed to :func:`pamtune.simulate_batch`.
    duration_s : float, optional
        Simulated time (default ``scenario.duration_s``).

    Attributes
    ----------
    calls : int
        Number of :func:`pamtune.simulate_batch` calls made so far (one per :meth:`evaluate`).
    preferred_batch : int
        Points per ask a :class:`~pamtune.study.Study` uses by default (64: one simulator block;
        a batch of one instance costs about as much wall time as a batch of 64).
    """

    preferred_batch: int = 64

    def __init__(self, params: Any, objective: Any = "iae", names: Sequence[str] = ("kp", "ki", "kd"),
                 noise: NoiseSpec | float | Mapping[str, Any] | None = None, seed: int | None = None,
                 backend: str | None = None, threads: int | None = None,
                 duration_s: float | None = None) -> None:
        from .. import objectives
        from ..sim import as_params
        from ..sim.pack import resolve_key

        self.params = as_params(params)
        self.objective = objective
        self._objective = objectives.get(objective)
        self.objective_name = self._objective.name
        names = list(names)
        if not names or len(set(names)) != len(names):
            raise ConfigError("names", names, "distinct parameter names, at least one")
        for n in names:
            resolve_key(n)
        self.names = names
        spec = NoiseSpec.from_any(noise)
        if spec is not None and seed is not None:
            spec = NoiseSpec(spec.sensor_std, spec.jitter, spec.jitter_fields, int(seed))
        self.noise = spec if (spec is not None and spec.active) else None
        self.noisy = self.noise is not None
        self.backend = backend
        self.threads = threads
        self.duration_s = duration_s
        self.calls = 0

    def describe(self) -> dict[str, Any]:
        """Plain-JSON description (stored with the study)."""
        return {"kind": "sim", "objective": self.objective_name,
                "noise": None if self.noise is None else self.noise.to_dict(),
                "duration_s": self.duration_s}

    def noise_free(self) -> "SimEvaluator":
        """A copy without injected noise (for scoring recommendations)."""
        return SimEvaluator(self.params, self.objective, self.names, None, backend=self.backend,
                            threads=self.threads, duration_s=self.duration_s)

    def _inputs(self, X: np.ndarray, trial_ids: Sequence[str]) -> tuple[dict[str, Any], dict[str, Any]]:
        inputs: dict[str, Any] = {name: X[:, j].copy() for j, name in enumerate(self.names)}
        kw: dict[str, Any] = {}
        nz = self.noise
        if nz is None:
            return inputs, kw
        n = X.shape[0]
        if nz.jitter > 0:
            for f in nz.jitter_fields:
                base = inputs.get(f, self.params[f])
                fac = np.array([np.random.default_rng(seed_from_id(nz.seed, "jitter", f, t)).uniform(
                    1.0 - nz.jitter, 1.0 + nz.jitter) for t in trial_ids])
                inputs[f] = np.asarray(base, dtype=float) * fac
        if nz.sensor_std > 0:
            inputs["sensor.noise_std"] = np.full(n, float(nz.sensor_std))
            seeds = np.array([seed_from_id(nz.seed, "sensor", t) for t in trial_ids], dtype=np.uint64)
            if _simulate_batch_takes_seeds():
                kw["seeds"] = seeds
            else:
                # simulate_batch derives instance i's stream from (seed, i): derive the call's seed
                # from every trial id of the call (reproducible for the same ids in the same order)
                kw["seed"] = seed_from_id(nz.seed, "sensor-call", *trial_ids)
        return inputs, kw

    def evaluate(self, X: np.ndarray, trial_ids: list[str]) -> EvalResult:
        """Simulate every row of ``X`` in one :func:`pamtune.simulate_batch` call.

        Parameters
        ----------
        X : ndarray, shape (n, d)
            Points, columns in the order of :attr:`names`.
        trial_ids : list of str
            One id per row; the injected noise of a row is a function of its id.

        Returns
        -------
        EvalResult
        """
        from .. import sim

        X = trial_matrix(X, trial_ids, self.names)
        inputs, kw = self._inputs(X, trial_ids)
        self.calls += 1
        b = sim.simulate_batch(self.params, objective=self._objective, inputs=inputs,
                               backend=self.backend, threads=self.threads,
                               duration_s=self.duration_s, **kw)
        m = b.metrics
        metrics = {k: np.asarray(m[k], dtype=float) for k in STORED_METRICS if k in m}
        info: dict[str, Any] = {}
        if self.noise is not None and self.noise.jitter > 0:
            for f in self.noise.jitter_fields:
                metrics["jitter:" + f] = np.asarray(inputs[f], dtype=float)
        return EvalResult(np.asarray(b.cost, dtype=float), b.status, metrics, info)
