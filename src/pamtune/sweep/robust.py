"""Robust objectives: any objective averaged, worst-cased or taken at a quantile over Monte Carlo
samples of uncertain plant parameters and sensor noise (thesis 6.8.1.2, last paragraph).

The samples become extra batch instances: each gain set is repeated ``S`` times, the uncertain
parameters take the same ``S`` sampled values for every gain set (common random numbers, so two
gain sets are compared on the same plants), everything runs as one :func:`pamtune.simulate_batch`
call, and the ``S`` costs of each gain set are reduced to one::

    from pamtune.sweep.robust import robust_evaluate
    cost = robust_evaluate(p, X, samples=32, reduce="q90", seed=0,
                           uncertainty={"muscle.damping_n_s_per_m": ("normal", 100, 20),
                                        "supply.gauge_pressure_pa": ("uniform", 5e5, 7e5)})

Config form (``[robust]`` table of a config file, see :func:`robust_from_config`)::

    [robust]
    samples = 32
    reduce = "q90"
    seed = 0
    noise_std = 1e-4            # sensor noise, output units (optional)
    [robust.uncertainty]
    "muscle.damping_n_s_per_m" = ["normal", 100, 20]
    "supply.gauge_pressure_pa" = ["uniform", 5e5, 7e5]
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError
from ..params import ParameterSet

__all__ = ["robust_evaluate", "robust_batch", "sample_uncertainty", "reduce_costs", "RobustObjective",
           "robust_from_config", "robust_spec", "DISTRIBUTIONS"]

#: Distribution forms: name -> parameters.
DISTRIBUTIONS = {
    "normal": "(mean, std), clipped to the field's allowed range",
    "uniform": "(lo, hi)",
    "lognormal": "(median, sigma of log)",
    "triangular": "(lo, mode, hi)",
    "choice": "(v1, v2, ...) equally likely",
    "fixed": "(v,)",
}


def _field(key: str):
    from ..params.spec import FIELD_BY_KEY
    from ..sim.pack import resolve_key
    k = resolve_key(key)
    return k, FIELD_BY_KEY[k]


def sample_uncertainty(uncertainty: Mapping[str, Any], samples: int, seed: int | None,
                       fields: Mapping[str, Any] | None = None) -> dict[str, np.ndarray]:
    """Draw ``samples`` values of each uncertain per-instance field.

    Parameters
    ----------
    uncertainty : mapping
        ``field -> (distribution, *parameters)`` (see :data:`DISTRIBUTIONS`) or a scalar (fixed).
    samples : int
        Number of Monte Carlo samples S.
    seed : int, optional
        Seed; each field has its own stream derived from ``(seed, field name)``, so adding a field
        does not change the others' samples.
    fields : mapping, optional
        ``"section.name" -> Field`` of the plant (a harness plant's ``field_by_key``); default the
        Table 1 system's fields.

    Returns
    -------
    dict
        ``"section.name" -> (S,) array``.
    """
    out: dict[str, np.ndarray] = {}
    for key, spec in uncertainty.items():
        if fields is None:
            k, f = _field(key)
        elif key in fields:
            k, f = key, fields[key]
        else:
            raise ConfigError(f"uncertainty.{key}", key, "a per-instance field of the plant: " + ", ".join(fields))
        name = f"uncertainty.{key}"
        stream = np.random.default_rng(np.random.SeedSequence(
            [0 if seed is None else int(seed)] + [ord(c) for c in k]))
        if isinstance(spec, (int, float)):
            spec = ("fixed", spec)
        if not isinstance(spec, (list, tuple)) or not spec or not isinstance(spec[0], str):
            raise ConfigError(name, spec,
                              "(distribution, parameters...) with distribution in " + ", ".join(DISTRIBUTIONS))
        dist, args = spec[0], [float(a) for a in spec[1:]]
        need = {"normal": 2, "uniform": 2, "lognormal": 2, "triangular": 3, "fixed": 1}
        if dist not in DISTRIBUTIONS:
            raise ConfigError(name, dist, "one of " + ", ".join(DISTRIBUTIONS))
        if dist in need and len(args) != need[dist]:
            raise ConfigError(name, spec, f"{dist} {DISTRIBUTIONS[dist]}")
        if dist == "normal":
            if args[1] < 0:
                raise ConfigError(name, spec, "std >= 0")
            v = stream.normal(args[0], args[1], samples)
        elif dist == "uniform":
            if args[1] < args[0]:
                raise ConfigError(name, spec, "lo <= hi")
            v = stream.uniform(args[0], args[1], samples)
        elif dist == "lognormal":
            if args[0] <= 0 or args[1] < 0:
                raise ConfigError(name, spec, "median > 0, sigma >= 0")
            v = args[0] * np.exp(stream.normal(0.0, args[1], samples))
        elif dist == "triangular":
            lo, mode, hi = args
            if not lo <= mode <= hi or lo == hi:
                raise ConfigError(name, spec, "lo <= mode <= hi, lo < hi")
            v = stream.triangular(lo, mode, hi, samples)
        elif dist == "choice":
            if not args:
                raise ConfigError(name, spec, "at least one value")
            v = stream.choice(np.asarray(args), samples)
        else:
            v = np.full(samples, args[0])
        lo = f.lo if f.lo is not None else -np.inf
        hi = f.hi if f.hi is not None else np.inf
        out[k] = np.clip(v, lo, hi)
    return out


_Q = re.compile(r"^q(\d{1,2}(\.\d+)?)$")


def reduce_costs(costs: np.ndarray, reduce: str) -> np.ndarray:
    """Reduce ``(n, S)`` sample costs to ``(n,)``.

    ``reduce`` is ``"mean"``, ``"max"`` (worst case), ``"median"``, ``"min"`` or ``"qNN"`` (the NN %
    quantile, e.g. ``"q90"``). A diverged sample (``inf``/``nan``) makes the mean and the worst
    case ``inf``; quantiles treat it as the largest value.
    """
    c = np.where(np.isnan(costs), np.inf, np.asarray(costs, float))
    if reduce == "mean":
        with np.errstate(invalid="ignore"):
            return c.mean(axis=1)
    if reduce == "max":
        return c.max(axis=1)
    if reduce == "min":
        return c.min(axis=1)
    q = 50.0 if reduce == "median" else None
    m = _Q.match(reduce) if isinstance(reduce, str) else None
    if m:
        q = float(m.group(1))
    if q is None or not 0 <= q <= 100:
        raise ConfigError("reduce", reduce, "mean, max, min, median or qNN (a quantile in percent, e.g. q90)")
    with np.errstate(invalid="ignore"):
        r = np.quantile(c, q / 100.0, axis=1, method="higher")
    return np.where(np.isnan(r), np.inf, r)


def robust_spec(table: Mapping[str, Any], fields: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Validate a ``[robust]`` table into the JSON-able form sweeps store and send to workers.

    Keys: ``samples`` (int >= 1, default 32), ``reduce`` (default ``mean``), ``seed`` (default 0),
    ``noise_std`` (optional) and ``uncertainty`` (``field -> [distribution, *parameters]``).
    ``objective`` is ignored here (a sweep has its own ``--objective``). ``fields``: the plant's
    per-instance fields for the uncertainty's keys (see :func:`sample_uncertainty`).
    """
    tab = dict(table)
    known = {"samples", "reduce", "objective", "seed", "noise_std", "uncertainty"}
    for k in tab:
        if k not in known:
            raise ConfigError(f"robust.{k}", tab[k], "keys of [robust]: " + ", ".join(sorted(known)))
    samples = tab.get("samples", 32)
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ConfigError("robust.samples", samples, "an integer >= 1")
    reduce = str(tab.get("reduce", "mean"))
    reduce_costs(np.zeros((1, 1)), reduce)
    unc = {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in dict(tab.get("uncertainty", {})).items()}
    sample_uncertainty({k: (tuple(v) if isinstance(v, list) else v) for k, v in unc.items()}, 1, 0, fields=fields)
    noise = tab.get("noise_std")
    if noise is not None and not (isinstance(noise, (int, float)) and noise >= 0):
        raise ConfigError("robust.noise_std", noise, "a number >= 0 (output units)")
    seed = tab.get("seed", 0)
    return {"samples": int(samples), "reduce": reduce, "seed": None if seed is None else int(seed),
            "noise_std": None if noise is None else float(noise), "uncertainty": unc}


def robust_batch(params: ParameterSet, n: int, inputs: Mapping[str, Any], *, samples: int,
                 uncertainty: Mapping[str, Any] | None = None, reduce: str = "mean", objective: str = "iae",
                 seed: int | None = 0, noise_std: float | None = None, metrics: tuple[str, ...] = (),
                 max_batch: int = 65536, initial_y: Any = None, noise_seed: int | None = None,
                 **simulate_kw: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Simulate ``n`` instances x ``samples`` plant samples as extra batch instances and reduce.

    Parameters
    ----------
    params : ParameterSet
        The nominal system.
    n : int
        Instances (gain sets, grid points).
    inputs : mapping
        Per-instance inputs of :func:`pamtune.simulate_batch`: scalars or ``(n,)`` arrays; each
        instance is repeated ``samples`` times.
    samples, uncertainty, reduce, objective, seed, noise_std
        As in :func:`robust_evaluate`.
    metrics : tuple of str
        Secondary metrics, reduced with the same rule (``BatchResult.metrics`` keys or
        objective names).
    initial_y : float or (n,) array, optional
        Start at rest at this output.
    noise_seed : int, optional
        Seed of the sensor-noise streams (default ``seed``); the plant samples always use ``seed``.

    Returns
    -------
    (reduced (n,), per-sample costs (n, S), worst status (n,), reduced metrics {name: (n,)})
    """
    from ..sim import simulate_batch
    S = int(samples)
    draws = sample_uncertainty({k: (tuple(v) if isinstance(v, list) else v) for k, v in (uncertainty or {}).items()},
                               S, seed)
    rep: dict[str, Any] = {}
    for k, v in inputs.items():
        rep[k] = np.repeat(np.asarray(v, float), S) if np.ndim(v) else v
    for k, v in draws.items():
        rep[k] = np.tile(v, n)
    if noise_std is not None:
        rep["sensor.noise_std"] = np.full(n * S, float(noise_std))
    iy = None if initial_y is None else (np.repeat(np.asarray(initial_y, float), S) if np.ndim(initial_y)
                                         else float(initial_y))
    total = n * S
    costs = np.empty(total)
    status = np.empty(total, dtype=np.int64)
    mvals = {m: np.empty(total) for m in metrics}
    step = max(S, (int(max_batch) // S) * S)
    ns = seed if noise_seed is None else noise_seed
    for s in range(0, total, step):
        e = min(total, s + step)
        part = {k: (v[s:e] if np.ndim(v) else v) for k, v in rep.items()}
        res = simulate_batch(params, objective=objective, seed=None if ns is None else int(ns) + s, inputs=part,
                             n=e - s, initial_y=iy[s:e] if np.ndim(iy) else iy, **simulate_kw)
        costs[s:e] = res.cost
        status[s:e] = res.status
        for m in metrics:
            mvals[m][s:e] = (np.asarray(res.metrics[m], float) if m in res.metrics
                             else np.asarray(res.evaluate(m), float))
    C = costs.reshape(n, S)
    return (reduce_costs(C, reduce), C, status.reshape(n, S).max(axis=1),
            {m: reduce_costs(v.reshape(n, S), reduce) for m, v in mvals.items()})


def robust_evaluate(params: ParameterSet | str, X: Any, *, samples: int = 32,
                    uncertainty: Mapping[str, Any] | None = None, reduce: str = "mean", objective: str = "iae",
                    seed: int | None = 0, noise_std: float | None = None, return_samples: bool = False,
                    max_batch: int = 65536, **simulate_kw: Any) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Robust cost of each gain set over Monte Carlo plant samples, in one batched simulation.

    Parameters
    ----------
    params : ParameterSet or str
        The nominal system.
    X : array (n, 3)
        Gain sets ``(kp, ki, kd)``.
    samples : int
        Monte Carlo samples S per gain set (the same S plants for every gain set).
    uncertainty : mapping, optional
        ``field -> (distribution, *parameters)`` for per-instance fields (``muscle.damping_n_s_per_m``,
        ``supply``, ``valve.sonic_conductance_m3_per_s_pa``, ...), see :func:`sample_uncertainty`.
    reduce : str
        ``mean``, ``max`` (worst case), ``median``, ``min`` or ``qNN`` (quantile), see :func:`reduce_costs`.
    objective : str
        Objective name.
    seed : int, optional
        Seeds the parameter samples and the sensor noise: the result is a pure function of
        ``(params, X, seed, ...)``.
    noise_std : float, optional
        Sensor noise standard deviation (output units) for every instance.
    return_samples : bool
        Also return the ``(n, S)`` per-sample costs.
    max_batch : int
        Split the n * S instances into batches of at most this many.
    **simulate_kw
        Further options of :func:`pamtune.simulate_batch` (``initial_y``, ``setpoint``, ``duration_s``,
        ``threads``, ``backend``, ...), scalars.

    Returns
    -------
    ndarray (n,), or (ndarray (n,), ndarray (n, S))

    Notes
    -----
    Plant samples are common to all gain sets. Sensor noise is seeded per instance by the simulator
    (a stream per batch index), so with ``noise_std`` the noise realisations differ between gain
    sets (and with the position of a gain set in ``X``); they are still deterministic given
    ``seed`` and ``X``.
    """
    from ..sim import as_params
    p = as_params(params)
    Xa = np.atleast_2d(np.asarray(X, dtype=float))
    if Xa.ndim != 2 or Xa.shape[1] != 3:
        raise ConfigError("X", f"array of shape {np.shape(X)}", "an (n, 3) array of gain sets kp, ki, kd")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ConfigError("samples", samples, "an integer >= 1")
    reduce_costs(np.zeros((1, 1)), reduce)  # validate early
    extra_inputs = dict(simulate_kw.pop("inputs", {}) or {})
    initial_y = simulate_kw.pop("initial_y", None)
    inputs = {**extra_inputs, "kp": Xa[:, 0], "ki": Xa[:, 1], "kd": Xa[:, 2]}
    r, C, _, _ = robust_batch(p, Xa.shape[0], inputs, samples=int(samples), uncertainty=uncertainty, reduce=reduce,
                              objective=objective, seed=seed, noise_std=noise_std, max_batch=max_batch,
                              initial_y=initial_y, **simulate_kw)
    return (r, C) if return_samples else r


@dataclass
class RobustObjective:
    """A callable robust objective ``f(X (n, 3)) -> (n,)`` for ask/tell loops of any room.

    Attributes mirror the arguments of :func:`robust_evaluate`.
    """

    params: ParameterSet
    uncertainty: dict[str, Any] = field(default_factory=dict)
    samples: int = 32
    reduce: str = "mean"
    objective: str = "iae"
    seed: int | None = 0
    noise_std: float | None = None
    simulate_kw: dict[str, Any] = field(default_factory=dict)

    def __call__(self, X: Any) -> np.ndarray:
        return robust_evaluate(self.params, X, samples=self.samples, uncertainty=self.uncertainty,
                               reduce=self.reduce, objective=self.objective, seed=self.seed,
                               noise_std=self.noise_std, **self.simulate_kw)


def robust_from_config(params: ParameterSet, table: Mapping[str, Any] | None = None) -> RobustObjective:
    """Build a :class:`RobustObjective` from the config's ``[robust]`` table (or ``table``)."""
    tab = dict(table if table is not None else params.extra.get("robust", {}) or {})
    known = {"samples", "reduce", "objective", "seed", "noise_std", "uncertainty"}
    for k in tab:
        if k not in known:
            raise ConfigError(f"robust.{k}", tab[k], "keys of [robust]: " + ", ".join(sorted(known)), params.source)
    unc = {k: (tuple(v) if isinstance(v, list) else v) for k, v in dict(tab.get("uncertainty", {})).items()}
    sample_uncertainty(unc, 1, 0)  # validate
    ro = RobustObjective(params, unc, int(tab.get("samples", 32)), str(tab.get("reduce", "mean")),
                         str(tab.get("objective", "iae")), tab.get("seed", 0), tab.get("noise_std"))
    reduce_costs(np.zeros((1, 1)), ro.reduce)
    return ro

