"""The batched closed-loop simulator.

Three lines for the common case::

    import pamtune
    res = pamtune.simulate("thesis-table1", kp=800, ki=100, kd=16)   # one response
    res.metrics["iae"]; res.plot()

and a batch, where any per-instance parameter may be an array (it becomes a batch dimension)::

    out = pamtune.simulate_batch("thesis-table1", kp=np.linspace(0, 1000, 1001), ki=100, kd=1)
    out.iae, out.status

Data flow: ``ParameterSet`` + per-instance inputs --:func:`pack.pack`--> parameter matrix
--backend (:mod:`backends`)--> metric matrix (+ trajectories) --> :class:`BatchResult` /
:class:`SimulationResult` --> objectives (:mod:`pamtune.objectives`) and plots.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from .. import objectives as _obj
from ..errors import ConfigError
from ..params import ParameterSet, load_params
from . import kernel as K
from .backends import default_backend, get_backend
from .equilibrium import static_equilibrium
from . import pack as _packing

__all__ = ["simulate", "simulate_batch", "BatchResult", "SimulationResult", "static_equilibrium",
           "as_params", "STATUS_NAMES"]

STATUS_NAMES = K.STATUS_NAMES


def as_params(params: ParameterSet | str | Mapping[str, Any]) -> ParameterSet:
    """Accept a ParameterSet, a set name / TOML path, or a mapping of overrides."""
    if isinstance(params, ParameterSet):
        return params
    if isinstance(params, str):
        return load_params(params)
    if isinstance(params, Mapping):
        return load_params("thesis-table1", params)
    raise ConfigError("params", params, "a ParameterSet, a parameter-set name, a TOML path or a mapping")


@dataclass
class BatchResult:
    """Per-instance results of a batch.

    Attributes
    ----------
    params : ParameterSet
        The base parameter set.
    inputs : dict
        The per-instance inputs as given.
    data : ndarray
        ``(n, len(OUT_FIELDS))`` metric matrix.
    trajectories : ndarray or None
        ``(n, n_record, len(REC_SIGNALS))`` when recorded.
    objective : str or None
        Name of the objective in :attr:`cost`.
    cost : ndarray or None
        The objective per instance.
    """

    params: ParameterSet
    inputs: dict[str, Any]
    data: np.ndarray
    duration_s: float
    setpoints: np.ndarray
    trajectories: np.ndarray | None = None
    objective: str | None = None
    cost: np.ndarray | None = None
    _metrics: dict[str, np.ndarray] | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return self.data.shape[0]

    @property
    def metrics(self) -> dict[str, np.ndarray]:
        """All metrics as arrays: the kernel's outputs plus ``direct``, ``rise_time`` (10-90 %),
        ``overshoot_pct``, ``setpoint``, ``t_s``."""
        if self._metrics is None:
            m = {name: self.data[:, j] for j, name in enumerate(K.OUT_FIELDS)}
            sp = self.setpoints
            m["setpoint"] = sp
            m["t_s"] = self.duration_s
            step = np.abs(sp - m["y0"])
            m["overshoot_pct"] = np.where(step > 0, 100.0 * m["overshoot"] / np.where(step > 0, step, 1.0), 0.0)
            m["rise_time"] = m["t90"] - m["t10"]
            m["status"] = m["status"].astype(int)
            m["direct"] = _obj.OBJECTIVES["direct"](m)
            self._metrics = m
        return self._metrics

    def __getattr__(self, name: str) -> np.ndarray:
        if name.startswith("_") or name in ("params", "inputs", "data", "trajectories"):
            raise AttributeError(name)
        m = self.metrics
        if name in m:
            return m[name]
        raise AttributeError(f"BatchResult has no metric {name!r}; metrics: {', '.join(m)}")

    @property
    def status(self) -> np.ndarray:
        """Status code per instance (0 ok; see :data:`STATUS_NAMES`)."""
        return self.data[:, K.O_STATUS].astype(int)

    @property
    def ok(self) -> np.ndarray:
        """True where the instance neither diverged nor left the muscle's geometry."""
        return self.status < K.STATUS_DIVERGED

    def signal(self, name: str) -> np.ndarray:
        """A recorded signal ``(n, n_record)``; names in :data:`pamtune.sim.kernel.REC_SIGNALS`."""
        if self.trajectories is None:
            raise ConfigError("record", False, "record=True to keep trajectories")
        if name not in K.REC_SIGNALS:
            raise ConfigError("signal", name, "one of " + ", ".join(K.REC_SIGNALS))
        return self.trajectories[:, :, K.REC_SIGNALS.index(name)]

    def evaluate(self, objective: str | _obj.Objective | Any) -> np.ndarray:
        """Cost of each instance under ``objective`` (a name or a callable)."""
        obj = _obj.get(objective)
        if obj.needs_trajectory:
            return obj(self.metrics, (self.signal("t"), self.signal("y"), self.metrics["setpoint"]))
        return obj(self.metrics)

    def __getitem__(self, i: int) -> "SimulationResult":
        """Instance ``i`` as a :class:`SimulationResult`."""
        inputs = {k: (np.asarray(v)[i] if np.ndim(v) else v) for k, v in self.inputs.items()}
        traj = None if self.trajectories is None else self.trajectories[i]
        sub = BatchResult(self.params, inputs, self.data[i:i + 1], self.duration_s, self.setpoints[i:i + 1],
                          None if traj is None else traj[None])
        return SimulationResult(sub)


class SimulationResult:
    """One simulated response: metrics, named signals and ``plot()``.

    Unpacks like python-control's responses: ``t, y = result``.
    """

    def __init__(self, batch: BatchResult):
        self._batch = batch
        self.params = batch.params
        self.inputs = batch.inputs
        m = batch.metrics
        self.metrics: dict[str, float] = {k: (float(v[0]) if np.ndim(v) else float(v)) for k, v in m.items()}
        self.metrics["status"] = int(m["status"][0])
        self.status = STATUS_NAMES[self.metrics["status"]]
        self.signals: dict[str, np.ndarray] = {}
        if batch.trajectories is not None:
            tr = batch.trajectories[0]
            keep = ~np.isnan(tr[:, 0])
            self.signals = {name: tr[keep, j] for j, name in enumerate(K.REC_SIGNALS)}

    @property
    def t(self) -> np.ndarray:
        return self.signals["t"]

    @property
    def y(self) -> np.ndarray:
        return self.signals["y"]

    def __iter__(self):
        return iter((self.t, self.y))

    def step_info(self) -> dict[str, float]:
        """python-control style step metrics of the recorded response (after the step)."""
        t_step = self.params["scenario.step_time_s"]
        keep = self.t >= t_step
        return _obj.step_info(self.t[keep], self.y[keep], self.metrics["setpoint"], self.metrics["y0"])

    def plot(self, path: str | None = None, title: str | None = None, ax=None):
        """Plot position, set-point, pressure and valve command; save to ``path`` if given.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from .plots import plot_response
        return plot_response([self], path=path, title=title)

    def __repr__(self) -> str:
        g = {k: self.inputs.get(k, self.params[f"controller.{k}"]) for k in ("kp", "ki", "kd")}
        return (f"SimulationResult(kp={g['kp']:g}, ki={g['ki']:g}, kd={g['kd']:g}, iae={self.metrics['iae']:.4g}, "
                f"direct={self.metrics['direct']:.4g}, status={self.status!r})")


def simulate_batch(params: ParameterSet | str | Mapping[str, Any] = "thesis-table1", *,
                   objective: str | _obj.Objective | Any | None = None, record: bool | int = False,
                   backend: str | None = None, threads: int | None = None, seed: int | None = None,
                   seeds: np.ndarray | None = None, stop_on_cross: bool = False, cap: float | np.ndarray | None = None,
                   initial_y: float | np.ndarray | None = None, duration_s: float | None = None,
                   dt_s: float | None = None, method: str | None = None, n: int | None = None,
                   inputs: Mapping[str, Any] | None = None, scenario: Any = None,
                   **per_instance: Any) -> BatchResult:
    """Simulate many closed-loop instances in one call.

    Parameters
    ----------
    params : ParameterSet, str or mapping
        The system (a named set such as ``"thesis-table1"``, a TOML path, or overrides).
    objective : str, Objective or callable, optional
        Objective to evaluate into :attr:`BatchResult.cost`.
    record : bool or int
        Keep trajectories: True records every 10 steps (1 ms at dt = 1e-4), an int sets the
        decimation.
    backend : {"harness", "numba", "reference", "cuda"}, optional
        Default ``$PAMTUNE_BACKEND`` or ``"harness"`` (see :mod:`pamtune.sim.backends`).
    threads : int, optional
        Threads for the numba backend (default all cores).
    seed : int, optional
        Sensor-noise seed (default ``sensor.seed``); instance i uses a stream derived from
        ``(seed, i)``, independent of how the batch is split.
    seeds : array of uint64, optional
        One noise seed per instance instead (e.g. derived from a trial id, so that an
        evaluation's noise does not depend on the batch it was asked in).
    stop_on_cross : bool
        Stop an instance when it first passes the set-point (the thesis's shortcut for
        "no overshoot" objectives; status 1).
    cap : float or array, optional
        Stop an instance once the objective's integral exceeds ``cap`` (status 2): its cost is then
        only known to be above ``cap``. Only for ``iae``, ``itae``, ``ise``.
    initial_y : float or array, optional
        Start at rest at this output instead of the parameter set's initial position.
    duration_s, dt_s, method : optional
        Override ``scenario.duration_s``, ``simulation.dt_s``, ``simulation.method``.
    n : int, optional
        Batch size when every input is a scalar.
    inputs : mapping, optional
        Per-instance inputs by ``"section.name"`` (also accepted as keyword arguments
        ``kp=``, ``ki=``, ``kd=``, ``setpoint=``, ``supply=`` or ``section__name=``).
    scenario : pamtune.sim.scenario.Scenario or mapping, optional
        Set-point profile (step, staircase, ramp, sine, table), initial state, duration and
        replayed input. A plain step (the default) runs as before on ``backend``; any other
        scenario runs on the compiled harness (:func:`pamtune.plants.simulate_batch`, whose
        recorded signals are the harness's). Step metrics are NaN for non-step profiles.

    Returns
    -------
    BatchResult
    """
    if scenario is None:   # the set's own [scenario] profile, if it has one
        from .scenario import of_params

        if isinstance(params, str):
            params = as_params(params)
        scenario = of_params(params)
    if scenario is not None:
        from .scenario import as_scenario

        scn = as_scenario(scenario)
        if not scn.is_plain_step:
            from .. import plants as _plants

            if backend not in (None, "harness", "cuda"):
                raise ConfigError("backend", backend, "the harness (or cuda) for a non-step scenario")
            plain_map = isinstance(params, Mapping) and not hasattr(params, "plant") and not isinstance(params, ParameterSet)
            return _plants.simulate_batch(as_params(params) if plain_map else params, objective=objective, record=record,
                                          threads=threads, seed=seed, seeds=seeds, stop_on_cross=stop_on_cross,
                                          cap=cap, initial_y=initial_y, duration_s=duration_s, dt_s=dt_s,
                                          method=method, n=n, inputs=inputs, scenario=scn, backend=backend,
                                          **per_instance)
        inputs = {**scn.overrides(), **dict(inputs or {})}
        duration_s = scn.duration_s if duration_s is None else duration_s
        initial_y = scn.initial_y if initial_y is None else initial_y
    p = as_params(params)
    all_inputs = {**dict(inputs or {}), **per_instance}
    obj, cap_metric, rec_every = _obj.resolve(objective, cap, record)
    P = _packing.pack(p, all_inputs, n=n, initial_y=initial_y, cap=np.inf if cap is None else cap)
    nb = P.shape[0]
    opts, dt = _packing.options(p, record_every=rec_every, stop_on_cross=stop_on_cross, cap_metric=cap_metric,
                       duration_s=duration_s, dt_s=dt_s, method=method)
    if seeds is None:
        base_seed = int(p["sensor.seed"] if seed is None else seed)
        seeds = _instance_seeds(base_seed, nb)
    else:
        if seed is not None:
            raise ConfigError("seeds", "(array)", "either seed= or seeds=, not both")
        try:
            seeds = np.ascontiguousarray(np.asarray(seeds).astype(np.uint64, casting="unsafe").reshape(-1))
        except (TypeError, ValueError):
            raise ConfigError("seeds", seeds, "an array of non-negative integers, one per instance") from None
        if seeds.shape[0] != nb:
            raise ConfigError("seeds", f"{seeds.shape[0]} seeds", f"one per instance ({nb})")
    out = np.empty((nb, len(K.OUT_FIELDS)))
    rec = np.empty((nb, max(int(opts[K.OPT_N_REC]), 1), K.N_SIGNALS))
    get_backend(backend or default_backend())(P, opts, dt, seeds, out, rec, threads=threads)
    res = BatchResult(p, all_inputs, out, float(opts[K.OPT_N_STEPS] * dt), P[:, K.I_SP].copy(),
                      rec if rec_every > 0 else None)
    if obj is not None:
        res.objective = obj.name
        res.cost = res.evaluate(obj)
    return res


def instance_seeds(seed: int, n: int) -> np.ndarray:
    """Distinct 64-bit seeds per instance, a pure function of ``(seed, index)`` (every simulator
    of pamtune derives its instances' sensor-noise streams from it)."""
    ss = np.random.SeedSequence(seed)
    return ss.generate_state(n, dtype=np.uint64) if n else np.empty(0, np.uint64)


_instance_seeds = instance_seeds   # the former private name (kept for callers inside pamtune.sim)


def simulate(params: ParameterSet | str | Mapping[str, Any] = "thesis-table1", *, kp: float | None = None,
             ki: float | None = None, kd: float | None = None, record: int = 10, **kw: Any) -> SimulationResult:
    """Simulate one closed-loop step response with its trajectory.

    Parameters
    ----------
    params : ParameterSet, str or mapping
        The system.
    kp, ki, kd : float, optional
        Gains (default: the parameter set's ``controller.*``).
    record : int
        Record every ``record`` steps (10 = every 1 ms at the default dt).
    **kw
        Any option of :func:`simulate_batch` and per-instance inputs (scalars).

    Returns
    -------
    SimulationResult
    """
    gains = {k: v for k, v in (("kp", kp), ("ki", ki), ("kd", kd)) if v is not None}
    for k, v in {**gains, **kw}.items():
        if k in ("kp", "ki", "kd") and np.ndim(v):
            raise ConfigError(k, v, "a scalar gain (use simulate_batch for arrays)")
    res = simulate_batch(params, record=record, n=1, **gains, **kw)
    return res[0]
