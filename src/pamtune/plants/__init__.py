"""Plants as components: the plant protocol, the shipped plants and their batched simulation.

>>> import numpy as np, pamtune.plants as pl
>>> b = pl.simulate_batch("regulator-dmsp10", kp=np.linspace(1, 20, 64), ki=5.0, kd=0.0, objective="iae")
>>> b.cost, b.t98, b.status

A plant (:class:`Plant`, see :mod:`pamtune.plants.protocol`) declares fields, states, actuation
and right-hand side; the compiled harness (:mod:`pamtune.sim.harness`) supplies integrators,
controller, sensor, scenario, metrics and recording. Shipped plants (``available()``):

``pam-valves``
    the thesis's rig: one muscle, PWM on/off valve pair, mass-spring or arm
    (sets ``thesis-table1``, ``thesis-arm``);
``regulator-muscle``
    a muscle on a proportional pressure regulator with a hanging load (set ``regulator-dmsp10``);
``hysteretic-muscle``
    the same with braid-friction hysteresis (set ``hysteretic-dmsp10``);
``antagonistic-pair``
    two muscles on regulators turning a revolute joint (set ``antagonistic-pair``).

A plant defined anywhere (``examples/custom_plant/``) is simulated the same way: pass the
:class:`Plant` object, or :func:`register` it.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError
from ..params.scenario_table import PROFILE_KEYS
from .protocol import Field, Plant, PlantParams, ident, params_from_toml, replace_field

_REGISTRY: dict[str, Plant] = {}
#: Parameter sets of the classic schema (pamtune.params) and the plant that simulates them.
_CLASSIC_SETS = {"thesis-table1", "thesis-arm"}


def register(plant: Plant) -> Plant:
    """Make ``plant`` known by name (``get``, ``plant = NAME`` in TOML). Returns it."""
    _REGISTRY[plant.name] = plant
    return plant


_SHIPPED_LOADED = False


def _load_shipped() -> None:
    """Register the shipped plants once (also when a user registered their own plant first)."""
    global _SHIPPED_LOADED
    if _SHIPPED_LOADED:
        return
    from . import hysteretic, pair, prescribed, regulator, valves
    for mod in (valves, regulator, hysteretic, pair, prescribed):
        _REGISTRY.setdefault(mod.PLANT.name, mod.PLANT)
    _SHIPPED_LOADED = True


def available() -> list[str]:
    """Names of the registered plants."""
    _load_shipped()
    return sorted(_REGISTRY)


def get(name: str | Plant) -> Plant:
    """The plant ``name`` (or ``name`` itself if it is a Plant)."""
    if isinstance(name, Plant):
        return name
    _load_shipped()
    if name not in _REGISTRY:
        raise ConfigError("plant", name, "one of " + ", ".join(sorted(_REGISTRY)))
    return _REGISTRY[name]


def _set_dirs() -> list[Any]:
    """Where shipped parameter sets live: ``pamtune/data/params`` (classic schema, and plant sets
    once ``pamtune.params`` reads them) and ``pamtune/plants/sets`` (plant sets)."""
    return [resources.files("pamtune.data") / "params", resources.files("pamtune.plants") / "sets"]


def _shipped_files() -> dict[str, Any]:
    out = {}
    for d in _set_dirs():
        if d.is_dir():
            for p in d.iterdir():
                if p.name.endswith(".toml"):
                    out.setdefault(p.name[:-5], p)
    return out


def _shipped_sets() -> dict[str, str]:
    """Shipped parameter-set name -> plant name."""
    out = {}
    for nm, p in _shipped_files().items():
        if nm in _CLASSIC_SETS:
            out[nm] = "pam-valves"
        else:
            out[nm] = tomllib.loads(p.read_text()).get("plant", "pam-valves")
    return out


def available_sets() -> dict[str, str]:
    """Shipped parameter sets and the plant of each."""
    return dict(sorted(_shipped_sets().items()))


def load(name_or_path: str | Path | PlantParams | Any, overrides: Mapping[str, Any] | None = None,
         plant: Plant | str | None = None) -> Any:
    """Load a parameter set of any plant.

    Parameters
    ----------
    name_or_path : str, Path, PlantParams or ParameterSet
        A shipped set (:func:`available_sets`), a TOML file (``plant = "NAME"`` names the plant;
        ``base = "SET"`` starts from a shipped set), or a loaded set (returned as is, with the
        overrides applied).
    overrides : mapping, optional
        ``"section.name" -> value`` changes.
    plant : Plant or str, optional
        The plant, when the file does not name it (a user plant defined outside the package).

    Returns
    -------
    PlantParams, or :class:`pamtune.params.ParameterSet` for the ``pam-valves`` plant
    """
    from ..params import ParameterSet, load_params

    if isinstance(name_or_path, (PlantParams, ParameterSet)):
        return name_or_path.replace(dict(overrides or {})) if overrides else name_or_path
    if isinstance(name_or_path, Plant):
        return PlantParams(name_or_path, overrides)
    text = str(name_or_path)
    sets = _shipped_sets()
    if text in sets:
        if sets[text] == "pam-valves":
            return load_params(text, overrides)
        res = _shipped_files()[text]
        doc, source, label = tomllib.loads(res.read_text()), f"<{text}>", text
    else:
        path = Path(text)
        if not path.is_file():
            raise ConfigError("config", text, "an existing TOML file or a parameter set: " + ", ".join(sets))
        try:
            doc = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError("config", text, f"valid TOML ({exc})") from None
        source, label = str(path), path.stem
    pname = doc.get("plant")
    base = doc.get("base")
    if pname is None and base is not None and base in sets:
        pname = sets[base]
    if plant is not None:
        pl = get(plant)
    elif pname is None or pname == "pam-valves":
        return load_params(text, overrides)
    else:
        pl = get(pname)
    if base is not None and base in sets and base != label:
        b = load(base)
        if not isinstance(b, PlantParams) or b.plant is not pl:
            raise ConfigError("base", base, f"a parameter set of plant {pl.name!r}", source)
        # the file's own values (every one it states, even one equal to the default) over the base's
        explicit = {f"{sec}.{k}": v for sec, tab in doc.items() if isinstance(tab, dict)
                    and sec in {f.section for f in pl.fields} for k, v in tab.items()
                    if not (sec == "scenario" and k in PROFILE_KEYS)}   # profile keys: extra["scenario"]
        p = PlantParams(pl, {**dict(b), **explicit}, name=label, source=source,
                        extra={**b.extra, **params_from_toml(pl, doc, name=label, source=source).extra})
    else:
        p = params_from_toml(pl, doc, name=label, source=source)
    return p.replace(dict(overrides)) if overrides else p


def plant_of(params: Any) -> Plant:
    """The plant a loaded parameter set belongs to."""
    if isinstance(params, PlantParams):
        return params.plant
    return get("pam-valves")


# ---------------------------------------------------------------------------------------------------
from ..sim import BatchResult, SimulationResult  # noqa: E402


@dataclass
class PlantBatchResult(BatchResult):
    """:class:`pamtune.sim.BatchResult` of a harness run: the same metrics and objectives; the
    recorded signals are ``t, setpoint, y_measured, y, u`` and the plant's states, memory and
    outputs (:attr:`signal_names`)."""

    signal_names: list[str] = field(default_factory=list)
    plant: Plant | None = None

    @property
    def metrics(self) -> dict[str, np.ndarray]:
        m = BatchResult.metrics.fget(self)
        pk = self.plant.peak if self.plant is not None else None
        if pk is not None and pk[1] not in m:
            m[pk[1]] = m["max_pressure_pa"]
        from ..sim.harness import OUT_FIELDS, SWITCH_FIELD
        if self.data.shape[1] > len(OUT_FIELDS) and SWITCH_FIELD not in m:   # count_switches=True
            m[SWITCH_FIELD] = self.data[:, len(OUT_FIELDS)]
            m["switches_per_s"] = m[SWITCH_FIELD] / self.duration_s
        return m

    def signal(self, name: str) -> np.ndarray:
        """A recorded signal ``(n, n_record)`` by name (see :attr:`signal_names`)."""
        if self.trajectories is None:
            raise ConfigError("record", False, "record=True to keep trajectories")
        if name not in self.signal_names:
            raise ConfigError("signal", name, "one of " + ", ".join(self.signal_names))
        return self.trajectories[:, :, self.signal_names.index(name)]

    def __getitem__(self, i: int) -> "PlantSimulationResult":
        inputs = {k: (np.asarray(v)[i] if np.ndim(v) else v) for k, v in self.inputs.items()}
        traj = None if self.trajectories is None else self.trajectories[i][None]
        sub = PlantBatchResult(self.params, inputs, self.data[i:i + 1], self.duration_s, self.setpoints[i:i + 1],
                               traj, signal_names=self.signal_names, plant=self.plant)
        return PlantSimulationResult(sub)


class PlantSimulationResult(SimulationResult):
    """One response of a harness run: ``metrics``, ``signals`` (by name), ``t, y = result``."""

    def __init__(self, batch: PlantBatchResult):
        self._batch = batch
        self.params = batch.params
        self.inputs = batch.inputs
        m = batch.metrics
        self.metrics = {k: (float(v[0]) if np.ndim(v) else float(v)) for k, v in m.items()}
        self.metrics["status"] = int(m["status"][0])
        from ..sim.harness import STATUS_NAMES
        self.status = STATUS_NAMES[self.metrics["status"]]
        self.signals: dict[str, np.ndarray] = {}
        if batch.trajectories is not None:
            tr = batch.trajectories[0]
            keep = ~np.isnan(tr[:, 0])
            self.signals = {name: tr[keep, j] for j, name in enumerate(batch.signal_names)}

    def plot(self, path: str | None = None, title: str | None = None, ax=None):
        """Output and set-point against time (and the controller output); saved to ``path``."""
        import matplotlib.figure

        fig = matplotlib.figure.Figure(figsize=(7, 5))
        a1, a2 = fig.subplots(2, 1, sharex=True)
        a1.plot(self.t, self.signals["y"], label="y")
        a1.plot(self.t, self.signals["setpoint"], "--", label="set-point")
        a1.set_ylabel(self.params.measurement_unit if hasattr(self.params, "measurement_unit") else "y")
        a1.legend()
        a2.plot(self.t, self.signals["u"])
        a2.set_ylabel("u")
        a2.set_xlabel("t [s]")
        if title:
            fig.suptitle(title)
        if path:
            fig.savefig(path)
        return fig


def simulate_batch(params: Any = "thesis-table1", *, plant: Plant | str | None = None, objective: Any = None,
                   record: bool | int = False, threads: int | None = None, seed: int | None = None,
                   seeds: np.ndarray | None = None, stop_on_cross: bool = False, cap: float | np.ndarray | None = None,
                   initial_y: Any = None, duration_s: float | None = None, dt_s: float | None = None,
                   method: str | None = None, n: int | None = None, inputs: Mapping[str, Any] | None = None,
                   width: int | None = None, scenario: Any = None,
                   backend: str | None = None, law: str | None = None, policy: Any = None,
                   policy_weights: Any = None, policy_index: Any = None, count_switches: bool = False,
                   **per_instance: Any) -> PlantBatchResult:
    """Simulate many closed-loop instances of any plant on the compiled harness.

    The arguments are those of :func:`pamtune.simulate_batch` (same meaning), plus

    Parameters
    ----------
    params : str, Path, PlantParams, ParameterSet or Plant
        A parameter set of any plant (see :func:`load`), or a Plant (its defaults).
    plant : Plant or str, optional
        The plant when ``params`` is a TOML file of a plant that is not registered.
    width : int, optional
        Lanes per block (default: the widest that fits the L1 budget).
    scenario : pamtune.sim.scenario.Scenario or mapping, optional
        Set-point profile, initial state, duration and replayed input (default: the set's step;
        ``None`` and a plain step run the same compiled code). Its set-point, step time and initial
        fields override the set's; explicit keywords (``duration_s``, per-instance inputs) win.
    backend : {"harness", "cuda"}, optional
        ``"cuda"`` runs the same generated harness on an NVIDIA GPU, one thread per instance
        (:mod:`pamtune.sim.gpu`); default ``$PAMTUNE_BACKEND`` when it is ``cuda``, else the CPU harness.
    law : {"pid", "mlp"}, optional
        The controller law (default ``"mlp"`` when ``policy`` is given, else ``"pid"``).
    policy : pamtune.control.policy.Policy or MLPSpec, optional
        The MLP policy (``law="mlp"``): its shape and scales, and its weights unless
        ``policy_weights`` is given.
    policy_weights : array (k, n_weights), optional
        ``k`` weight vectors (a population): instance ``i`` runs row ``policy_index[i]``.
    policy_index : int array (n,), optional
        Default: ``arange(n)`` when ``k == n``, zeros when ``k == 1``.
    count_switches : bool
        Also count on/off valve switches (or command reversals): metrics ``switches`` and
        ``switches_per_s`` (:data:`pamtune.sim.harness.SWITCH_FIELD`).

    Returns
    -------
    PlantBatchResult
    """
    from .. import objectives as _obj
    from ..sim import instance_seeds
    from ..sim import gpu as _gpu
    from ..sim import harness as H

    from ..sim.scenario import as_scenario

    p = load(params, plant=plant)
    pl = plant_of(p) if plant is None or isinstance(params, PlantParams) else get(plant)
    scn = as_scenario(scenario, p)   # None: the set's own [scenario] profile, if any
    all_inputs = {**dict(inputs or {}), **per_instance}
    if scn is not None:
        all_inputs = {**scn.overrides(), **all_inputs}
        if duration_s is None:
            duration_s = scn.duration_s
        if initial_y is None:
            initial_y = scn.initial_y
    obj, cap_metric, rec_every = _obj.resolve(objective, cap, record)
    meth = method or p["simulation.method"]
    opts0, dt, ctrl_every = H.options(p, record_every=rec_every, stop_on_cross=stop_on_cross, cap_metric=cap_metric,
                                      duration_s=duration_s, dt_s=dt_s)
    if pl.pack is not None:
        vals, nb = pl.pack(p, all_inputs, n, dt, initial_y)
    else:
        if initial_y is not None:
            raise ConfigError("initial_y", initial_y, f"not supported by plant {pl.name!r} (set its initial state fields)")
        vals, nb = H.lane_values(pl, p, all_inputs, n, dt)
    vals["cap"] = np.broadcast_to(np.asarray(np.inf if cap is None else cap, dtype=float), (nb,))
    Ts = ctrl_every * dt
    maxd = 0
    for j, key in enumerate(pl.command_delays):
        d = np.rint(np.asarray(vals[ident(key)], dtype=float) / Ts)
        vals[f"udelay_{j}"] = d
        maxd = max(maxd, int(d.max()) if d.size else 0)
    opts0[H.OPT_NAMES.index("ncbuf")] = maxd + 1
    sw = {k: p[k] for k in pl.switches}
    law = law or ("mlp" if policy is not None else "pid")
    pol_extra: tuple = ()
    if law == "mlp":
        from ..control.policy import policy_batch
        spec, Wpol, vals["pidx"] = policy_batch(policy, policy_weights, policy_index, nb)
        pol_extra = (np.ascontiguousarray(Wpol.reshape(-1)), spec.scales())
    elif law != "pid":
        raise ConfigError("controller.law", law, "'pid' or 'mlp'")
    S = _gpu if _gpu.wants_cuda(backend) else H   # the GPU kernel or the CPU harness
    c = S.compile_plant(pl, method=meth, switches=sw, anti_windup=p["controller.anti_windup"] == "clamp",
                        d_on_meas=p["controller.derivative"] == "measurement",
                        correction={"none": 0, "exp": 1}[p["controller.correction"]], width=width,
                        scenario=None if scn is None or scn.is_plain_step else scn.kind,
                        law=spec if law == "mlp" else "pid", count_switches=count_switches)
    P = np.empty((nb, len(c.columns)))
    for j, name in enumerate(c.columns):
        P[:, j] = vals[name]
    if seeds is None:
        seeds = instance_seeds(int(p["sensor.seed"] if seed is None else seed), nb)
    else:
        if seed is not None:
            raise ConfigError("seeds", "(array)", "either seed= or seeds=, not both")
        seeds = np.ascontiguousarray(np.asarray(seeds).astype(np.uint64, casting="unsafe").reshape(-1))
        if seeds.shape[0] != nb:
            raise ConfigError("seeds", f"{seeds.shape[0]} seeds", f"one per instance ({nb})")
    out = np.empty((nb, c.n_out))
    n_rec = int(opts0[H.OPT_NAMES.index("n_rec")])
    rec = np.empty((nb, max(n_rec, 1), len(c.signals)))
    extra = (() if scn is None or scn.is_plain_step else scn.arrays()) + pol_extra
    S.run_compiled(c, P, opts0, dt, seeds, out, rec, threads=threads, extra=extra)
    sp = np.array(vals[ident("scenario.setpoint")], dtype=float)
    res = PlantBatchResult(p, all_inputs, out, float(opts0[0] * dt), sp, rec if rec_every > 0 else None,
                           signal_names=list(c.signals), plant=pl)
    if obj is not None:
        res.objective = obj.name
        res.cost = res.evaluate(obj)
    return res


def simulate(params: Any = "thesis-table1", *, kp: float | None = None, ki: float | None = None,
             kd: float | None = None, record: int = 10, **kw: Any) -> PlantSimulationResult:
    """One closed-loop response of any plant, with its trajectory (see :func:`simulate_batch`)."""
    gains = {k: v for k, v in (("kp", kp), ("ki", ki), ("kd", kd)) if v is not None}
    for k, v in gains.items():
        if np.ndim(v):
            raise ConfigError(k, v, "a scalar gain (use simulate_batch for arrays)")
    return simulate_batch(params, record=record, n=1, **gains, **kw)[0]


class PlantEvaluator:
    """A study evaluator (:class:`pamtune.study.Evaluator`) on the harness, for any plant.

    Parameters
    ----------
    params : parameter set of any plant (see :func:`load`)
    objective : str or callable
    names : sequence of str
        Tuned per-instance fields (``kp``, ``ki``, ``kd`` or ``section.name``).
    plant : Plant, optional
        When ``params`` is a file of an unregistered plant.
    duration_s : float, optional
    """

    preferred_batch: int = 64
    noisy = False

    def __init__(self, params: Any, objective: Any = "iae", names: Any = ("kp", "ki", "kd"),
                 plant: Plant | str | None = None, duration_s: float | None = None, threads: int | None = None):
        from .. import objectives

        self.params = load(params, plant=plant)
        self.plant = plant_of(self.params) if plant is None else get(plant)
        self.objective = objective
        self._objective = objectives.get(objective)
        self.objective_name = self._objective.name
        self.names = list(names)
        for nm in self.names:
            self.plant.resolve(nm)
        self.duration_s = duration_s
        self.threads = threads
        self.calls = 0

    def describe(self) -> dict[str, Any]:
        return {"kind": "harness", "plant": self.plant.name, "objective": self.objective_name,
                "duration_s": self.duration_s}

    def noise_free(self) -> "PlantEvaluator":
        return self

    def evaluate(self, X: np.ndarray, trial_ids: list[str]):
        from ..study.evaluator import STORED_METRICS, EvalResult, trial_matrix

        X = trial_matrix(X, trial_ids, self.names)
        self.calls += 1
        b = simulate_batch(self.params, plant=self.plant, objective=self._objective,
                           inputs={nm: X[:, j].copy() for j, nm in enumerate(self.names)},
                           duration_s=self.duration_s, threads=self.threads)
        m = b.metrics
        metrics = {k: np.asarray(m[k], dtype=float) for k in STORED_METRICS if k in m}
        return EvalResult(np.asarray(b.cost, dtype=float), b.status, metrics, {})


def default_bounds(params: Any) -> dict[str, tuple[float, float]]:
    """Gain bounds of a set: its ``[tune] bounds`` table if it has one, else 0 .. 10x its gains
    (:func:`pamtune.params.labels.set_gain_bounds` of the loaded set)."""
    from ..params.labels import set_gain_bounds

    return set_gain_bounds(load(params))


def tune(params: Any, objective: Any = "iae", optimizer: str = "swoa", budget: int = 200, bounds: Any = None,
         *, plant: Plant | str | None = None, seed: int = 0, storage: Any = None, study_name: str | None = None,
         batch: int | None = None, duration_s: float | None = None, options: Mapping[str, Any] | None = None):
    """Tune a plant's controller with :class:`pamtune.study.Study` (bounds default to
    :func:`default_bounds`: from the set's ``[tune]`` table). Returns a ``TuneResult``."""
    import optuna

    from ..study.runner import Study

    ev = PlantEvaluator(params, objective, names=list((bounds or default_bounds(params)).keys())
                        if isinstance(bounds, Mapping) or bounds is None else ("kp", "ki", "kd"),
                        plant=plant, duration_s=duration_s)
    if bounds is None:
        bounds = default_bounds(ev.params)
    name = study_name or f"{ev.params.name}-{ev.objective_name}-{optimizer}-s{seed}"
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        st = Study(ev, bounds, optimizer=optimizer, budget=budget, batch=batch, seed=seed, options=options,
                   storage=storage, study_name=name, params=ev.params, objective=ev.objective_name)
        return st.run()
    finally:
        optuna.logging.set_verbosity(verbosity)


__all__ = ["Plant", "PlantParams", "Field", "ident", "replace_field", "register", "available", "get", "load",
           "available_sets", "simulate_batch", "simulate", "PlantBatchResult", "PlantSimulationResult",
           "PlantEvaluator", "tune", "default_bounds"]
