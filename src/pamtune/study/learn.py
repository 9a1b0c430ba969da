"""Learning a control law: an MLP policy's weights optimised in a resumable study, against the
PID tuned by the default tuner at the same simulation budget, on the same scenario set.

The common case::

    from pamtune.study.learn import learn, scenario_draws
    S = scenario_draws("thesis-table1")                 # the config's [robust] set (or the default)
    res = learn("thesis-table1", S, budget=1800, storage="out/study.db")
    res.policy.save("policy.npz"); res.summary()        # {"policy": {"iae", "ci95", ...}, "pid": {...}}

What an evaluation is
    One weight vector (or one gain set) simulated on every scenario of the set (``S`` instances:
    set-points, loads, plant variations drawn once, common to every evaluation) in one batch of
    :func:`pamtune.plants.simulate_batch` (a population of ``k`` policies = ``k S`` instances,
    per-instance weights: one batch per generation); its cost is the set's reduction (``mean`` by
    default) of the objective (IAE by default), times the switching factor when a switch penalty
    is set (:func:`switch_penalised`). The optimiser sees ``w = w0 + delta`` with
    ``delta`` in ``[-r, r]`` per weight (``w0``: the policy that equals the set's PID, see
    :meth:`pamtune.control.policy.MLPSpec.initial`), so box-bounded :mod:`pamtune.optim`
    algorithms work as well as CMA-ES.
Fair comparison
    The learned policy is the best evaluated weight vector, or the start (the set's PID as a policy)
    when no evaluated vector beat it (``kept_start`` in the scores; one more evaluation).
    The PID (``kp, ki, kd`` in the set's tuning box) is tuned by :data:`pamtune.optim.DEFAULT`
    with the same number of evaluations, each on the same ``S`` scenarios: the same simulation
    budget. Both are scored on that set and on a fresh, held-out draw of it (other seed).
Valve switching
    With ``switch_penalty = w > 0`` the policy's cost is
    ``IAE x (1 + w max(0, s / s_ref - 1))`` (:func:`switch_penalised`; ``s`` the set's mean valve
    switches per second, ``s_ref`` those of the tuned PID (``switch_ref="pid"``, the PID is then
    tuned first) or of the start policy (``"start"``)): scale-free in both the IAE and the switching
    rate, no change at or below the reference, ``w`` = the relative IAE a policy may trade for
    switching 100 % more often. ``w = 0`` (default) is the IAE alone. The PID is tuned on the IAE
    alone (the default tuner as ``tune`` runs it). :func:`paired` states whether the policy meets
    "lower IAE at equal or fewer switches" with paired intervals.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError

__all__ = ["scenario_draws", "ScenarioEvaluator", "learn", "LearnResult", "score", "paired", "DEFAULT_LEARNER",
           "DELTA_RANGE", "switch_penalised", "SWITCH_REFS"]

#: Where the switching reference ``s_ref`` of :func:`switch_penalised` comes from in :func:`learn`.
SWITCH_REFS = ("pid", "start")

#: The default optimiser over the weights (pycma's CMA-ES through :mod:`pamtune.optim`).
DEFAULT_LEARNER = "cma"
#: ``delta`` bounds per weight around the PID-equivalent start.
DELTA_RANGE = 3.0
#: The default scenario set when a config has no ``[robust]`` table: the step (set-point - rest
#: output) x U(0.6, 1.4),
#: load and supply x U(0.8, 1.2) (the first field of each list the plant has), 8 scenarios, seed 0.
DEFAULT_VARIATION = {"scenario.setpoint": (0.6, 1.4),
                     "load": (("load.mass_kg", "load.inertia_kg_m2", "joint.inertia_kg_m2"), (0.8, 1.2)),
                     "supply": (("supply.gauge_pressure_pa", "regulator.p_max_pa"), (0.8, 1.2))}


def switch_penalised(iae: Any, switches_per_s: Any, penalty: float, ref_per_s: float) -> Any:
    """The switch-penalised cost ``iae x (1 + penalty x max(0, switches_per_s / ref_per_s - 1))``.

    Parameters
    ----------
    iae : float or array
        The cost without penalty (the set's reduced IAE) [objective's unit].
    switches_per_s : float or array
        Valve switches per second (the set's mean) [1/s].
    penalty : float
        ``w >= 0``: the relative cost added per 100 % switching above the reference.
    ref_per_s : float
        The reference switching rate ``s_ref > 0`` [1/s].

    Returns
    -------
    float or array
        Same unit as ``iae``; equal to ``iae`` where ``switches_per_s <= ref_per_s``.
    """
    if not (math.isfinite(penalty) and penalty >= 0):
        raise ConfigError("switch_penalty", penalty, "a finite number >= 0")
    if not (math.isfinite(ref_per_s) and ref_per_s > 0):
        raise ConfigError("switch reference rate", ref_per_s, "a finite switching rate > 0 [1/s]")
    s = np.asarray(switches_per_s, dtype=float)
    return np.asarray(iae, dtype=float) * (1.0 + penalty * np.maximum(0.0, s / ref_per_s - 1.0))


def scenario_draws(params: Any, table: Mapping[str, Any] | None = None, *, seed_offset: int = 0
                   ) -> dict[str, Any]:
    """The scenario set of a config: ``{"inputs": {field: (S,) array}, "samples": S, "reduce",
    "seed", "noise_std", "uncertainty"}``.

    From ``table`` or the config's ``[robust]`` table (keys of
    :func:`pamtune.sweep.robust.robust_spec`; the uncertain fields may be any per-instance field of
    the plant, ``scenario.setpoint`` included), else :data:`DEFAULT_VARIATION`. ``seed_offset``
    draws another set of the same distribution (the held-out set).
    """
    from ..plants import load, plant_of
    from ..sweep.robust import robust_spec, sample_uncertainty

    p = load(params)
    pl = plant_of(p)
    fields = {f.key: f for f in pl.lane_fields}
    tab = table if table is not None else (getattr(p, "extra", {}) or {}).get("robust")
    if tab:
        spec = robust_spec(tab, fields)
    else:
        unc: dict[str, Any] = {}
        for key, v in DEFAULT_VARIATION.items():
            if key == "scenario.setpoint":   # the step's size from the rest output y0
                lo, hi = v
                y0 = _y0(p)
                sp = float(p[key])
                unc[key] = ["uniform", y0 + lo * (sp - y0), y0 + hi * (sp - y0)]
                continue
            names, (lo, hi) = v
            arm = "load.type" in pl.field_by_key and p["load.type"] == "arm"
            for k in names:
                if k == "load.mass_kg" and arm:   # the arm's load is its inertia
                    continue
                if k in fields:
                    unc[k] = ["uniform", lo * float(p[k]), hi * float(p[k])]
                    break
        spec = {"samples": 8, "reduce": "mean", "seed": 0, "noise_std": None, "uncertainty": unc}
    seed = (spec["seed"] or 0) + int(seed_offset)
    draws = sample_uncertainty({k: tuple(v) if isinstance(v, list) else v for k, v in spec["uncertainty"].items()},
                               spec["samples"], seed, fields=fields)
    if spec["noise_std"] is not None:
        draws["sensor.noise_std"] = np.full(spec["samples"], float(spec["noise_std"]))
    return {**spec, "seed": seed, "inputs": draws}


class ScenarioEvaluator:
    """A study evaluator (:class:`pamtune.study.Evaluator`): each point is a PID gain set
    (``law="pid"``) or a weight offset ``delta`` (``law="mlp"``), simulated on every scenario of
    ``draws`` in one batch; its cost is the set's reduction of ``objective``.

    Parameters
    ----------
    params : parameter set of any plant
    draws : dict
        :func:`scenario_draws`.
    law : {"pid", "mlp"}
    spec : MLPSpec, optional
        The policy's shape (``law="mlp"``).
    w0 : array, optional
        The weights at ``delta = 0``.
    objective : str
    duration_s : float, optional
    count_switches : bool
        Store ``switches_per_s`` per evaluation (the set's mean).
    switch_penalty : float
        ``w`` of :func:`switch_penalised` (0: the objective alone).
    switch_ref_per_s : float, optional
        ``s_ref`` [1/s]; required when ``switch_penalty > 0`` (may be set after construction).
    """

    noisy = False

    def __init__(self, params: Any, draws: Mapping[str, Any], law: str = "pid", spec: Any = None, w0: Any = None,
                 objective: str = "iae", duration_s: float | None = None, threads: int | None = None,
                 count_switches: bool = True, switch_penalty: float = 0.0,
                 switch_ref_per_s: float | None = None):
        from .. import objectives
        from ..plants import load

        self.params = load(params)
        self.draws = draws
        self.law = law
        self.spec = spec
        self.w0 = None if w0 is None else np.asarray(w0, dtype=float)
        self.objective = objective
        self._objective = objectives.get(objective)
        self.objective_name = self._objective.name
        self.duration_s = duration_s
        self.threads = threads
        self.count_switches = count_switches
        if not (math.isfinite(switch_penalty) and switch_penalty >= 0):
            raise ConfigError("switch_penalty", switch_penalty, "a finite number >= 0")
        if switch_penalty > 0 and not count_switches:
            raise ConfigError("count_switches", count_switches, "True when switch_penalty > 0")
        self.switch_penalty = float(switch_penalty)
        self.switch_ref_per_s = None if switch_ref_per_s is None else float(switch_ref_per_s)
        if law == "mlp":
            if spec is None or self.w0 is None or self.w0.shape != (spec.n_weights,):
                raise ConfigError("ScenarioEvaluator", "law='mlp'", "a spec and a start vector w0 of its length")
            self.names = [f"w{j:03d}" for j in range(spec.n_weights)]
            self.free_parameters = True   # not simulator fields (Study's bounds check)
            self.preferred_batch = 64
        elif law == "pid":
            self.names = ["kp", "ki", "kd"]
            self.preferred_batch = 64
        else:
            raise ConfigError("law", law, "'pid' or 'mlp'")
        self.calls = 0
        self.simulations = 0

    def describe(self) -> dict[str, Any]:
        return {"kind": "scenario-set", "law": self.law, "objective": self.objective_name,
                "samples": int(self.draws["samples"]), "seed": self.draws["seed"], "duration_s": self.duration_s,
                "policy": None if self.spec is None else self.spec.to_json(),
                "switch_penalty": self.switch_penalty, "switch_ref_per_s": self.switch_ref_per_s}

    def noise_free(self) -> "ScenarioEvaluator":
        return self

    def simulate(self, X: np.ndarray, draws: Mapping[str, Any] | None = None, record: int = 0):
        """The batch of ``len(X) x S`` instances (weights rows or gain sets) and its per-sample costs."""
        from ..plants import simulate_batch

        d = self.draws if draws is None else draws
        X = np.atleast_2d(np.asarray(X, dtype=float))
        k, S = X.shape[0], int(d["samples"])
        inputs = {key: np.tile(np.asarray(v, dtype=float), k) for key, v in d["inputs"].items()}
        kw: dict[str, Any] = {}
        if self.law == "mlp":
            kw = dict(policy=self.spec, policy_weights=self.w0[None, :] + X, policy_index=np.repeat(np.arange(k), S))
        else:
            inputs.update({nm: np.repeat(X[:, j], S) for j, nm in enumerate(self.names)})
        b = simulate_batch(self.params, objective=self._objective, inputs=inputs, n=k * S, duration_s=self.duration_s,
                           threads=self.threads, count_switches=self.count_switches, seed=int(d["seed"]),
                           record=record, **kw)
        self.simulations += k * S
        return b, np.asarray(b.cost, dtype=float).reshape(k, S)

    def evaluate(self, X: np.ndarray, trial_ids: list[str]):
        from ..sweep.robust import reduce_costs
        from .evaluator import EvalResult, trial_matrix

        X = trial_matrix(X, trial_ids, self.names)
        self.calls += 1
        b, C = self.simulate(X)
        cost = reduce_costs(C, self.draws["reduce"])
        S = C.shape[1]
        m = b.metrics
        metrics = {"iae": np.asarray(m["iae"], float).reshape(-1, S).mean(axis=1)}
        if self.count_switches:
            metrics["switches_per_s"] = np.asarray(m["switches_per_s"], float).reshape(-1, S).mean(axis=1)
        if self.switch_penalty > 0:
            if self.switch_ref_per_s is None:
                raise ConfigError("switch_ref_per_s", None, "a reference switching rate > 0 [1/s] with switch_penalty")
            metrics["cost_unpenalised"] = np.asarray(cost, float)
            cost = switch_penalised(cost, metrics["switches_per_s"], self.switch_penalty, self.switch_ref_per_s)
        status = np.asarray(b.status).reshape(-1, S).max(axis=1)
        return EvalResult(cost, status, metrics, {})


def score(ev: ScenarioEvaluator, x: np.ndarray, draws: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """IAE (mean over the scenarios, 95 % t interval), overshoot, settling, switches per second
    (mean, 95 % t interval, per scenario), the failed count of one point on ``draws`` (default the
    evaluator's set) and, with a switch penalty, ``cost`` (:func:`switch_penalised` of the mean IAE)."""
    from scipy import stats

    b, C = ev.simulate(np.asarray(x, dtype=float)[None, :], draws)
    c = C[0]
    fin = c[np.isfinite(c)]
    m = b.metrics
    n = fin.size
    mean = float(fin.mean()) if n else math.inf
    h = float(stats.t.ppf(0.975, n - 1) * fin.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    out = {"iae": mean, "ci95": [mean - h, mean + h], "samples": int(c.size), "failed": int(c.size - n),
           "overshoot_pct": float(np.nanmean(m["overshoot_pct"])), "t_settle_s": float(np.nanmean(m["t_settle"])),
           "per_scenario": [float(v) for v in c]}
    if "switches_per_s" in m:
        sw = np.asarray(m["switches_per_s"], dtype=float)
        out["switches_per_s"] = float(np.mean(sw))
        hs = float(stats.t.ppf(0.975, sw.size - 1) * sw.std(ddof=1) / math.sqrt(sw.size)) if sw.size > 1 else math.nan
        out["switches_ci95"] = [out["switches_per_s"] - hs, out["switches_per_s"] + hs]
        out["switches_per_scenario"] = [float(v) for v in sw]
        if ev.switch_penalty > 0 and ev.switch_ref_per_s is not None:
            out["cost"] = float(switch_penalised(mean, out["switches_per_s"], ev.switch_penalty, ev.switch_ref_per_s))
    return out


def paired(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    """The paired comparison of two :func:`score` results on the same scenarios: the mean relative
    IAE change ``a/b - 1`` per scenario with its 95 % t interval, and how many scenarios ``a`` wins;
    with switch counts, the mean switching change ``a - b`` [1/s] per scenario with its 95 % t interval
    and ``meets``: ``lower_iae`` (the IAE interval below 0), ``equal_or_fewer_switches`` (mean
    change <= 0), ``both``, and ``both_ci`` (also the switching interval's upper end <= 0)."""
    from scipy import stats

    x, y = np.asarray(a["per_scenario"], float), np.asarray(b["per_scenario"], float)
    ok = np.isfinite(x) & np.isfinite(y) & (y > 0)
    r = x[ok] / y[ok] - 1.0
    n = r.size
    m = float(r.mean()) if n else math.nan
    h = float(stats.t.ppf(0.975, n - 1) * r.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    out: dict[str, Any] = {"relative_iae_change": m, "ci95": [m - h, m + h], "wins": int((x < y).sum()),
                           "scenarios": int(x.size)}
    if "switches_per_scenario" in a and "switches_per_scenario" in b:
        ds = np.asarray(a["switches_per_scenario"], float) - np.asarray(b["switches_per_scenario"], float)
        ms = float(ds.mean())
        hs = float(stats.t.ppf(0.975, ds.size - 1) * ds.std(ddof=1) / math.sqrt(ds.size)) if ds.size > 1 else math.nan
        out["switches_change_per_s"] = ms
        out["switches_change_ci95"] = [ms - hs, ms + hs]
        lower = bool(n > 1 and m + h < 0)
        fewer = bool(ms <= 0)
        out["meets"] = {"lower_iae": lower, "equal_or_fewer_switches": fewer, "both": lower and fewer,
                        "both_ci": bool(lower and ms + hs <= 0)}
    return out


@dataclass
class LearnResult:
    """What :func:`learn` returns: the learned policy, the tuned PID, their scores and the studies."""

    policy: Any
    pid_gains: dict[str, float]
    scores: dict[str, Any]
    policy_study: Any
    pid_study: Any
    draws: dict[str, Any]
    heldout: dict[str, Any]
    wall_s: float

    def summary(self) -> dict[str, Any]:
        return self.scores


def learn(params: Any, draws: Mapping[str, Any] | None = None, *, optimizer: str = DEFAULT_LEARNER,
          budget: int = 1800, seed: int = 0, storage: Any = None, study_name: str | None = None,
          hidden: tuple[int, int] = (8, 8), duration_s: float | None = None, pid_optimizer: str | None = None,
          options: Mapping[str, Any] | None = None, progress: bool = False, objective: str = "iae",
          threads: int | None = None, pid: bool = True, switch_penalty: float = 0.0,
          switch_ref: str = "pid") -> LearnResult:
    """Learn an MLP policy for ``params`` and tune its PID at the same budget (module docstring).

    Parameters
    ----------
    params : parameter set of any plant
    draws : dict, optional
        :func:`scenario_draws` (default: the config's set).
    optimizer : str
        A :mod:`pamtune.optim` name for the weights (default :data:`DEFAULT_LEARNER`).
    budget : int
        Evaluations (each on every scenario) for the policy; the PID gets the same.
    seed : int
        Optimiser seeds (both studies) and the hidden layers' start.
    storage : str or None
        SQLite file / Optuna URL of both studies (resumable: rerun to continue); None in memory.
    hidden : (int, int)
        The hidden layers.
    duration_s : float, optional
        Simulated time per scenario (default the set's).
    pid_optimizer : str, optional
        Default :data:`pamtune.optim.DEFAULT`.
    pid : bool
        Also tune and score the PID.
    switch_penalty : float
        ``w`` of :func:`switch_penalised` in the policy's cost (0, default: the objective alone).
    switch_ref : {"pid", "start"}
        ``s_ref``: the tuned PID's switches per second on the set (needs ``pid``; the PID is tuned
        first) or the start policy's (the set's PID as a policy).
    """
    import time

    import optuna

    from .. import optim
    from ..control.policy import Policy, spec_for
    from ..plants import default_bounds, load, plant_of
    from .runner import Study

    if not (isinstance(switch_penalty, (int, float)) and math.isfinite(switch_penalty) and switch_penalty >= 0):
        raise ConfigError("switch_penalty", switch_penalty, "a finite number >= 0 (0: IAE alone)")
    if switch_ref not in SWITCH_REFS:
        raise ConfigError("switch_ref", switch_ref, "one of " + ", ".join(SWITCH_REFS))
    if switch_penalty > 0 and switch_ref == "pid" and not pid:
        raise ConfigError("switch_ref", switch_ref, "'start' when the PID is not tuned (pid=False)")
    t0 = time.perf_counter()
    p = load(params)
    d = dict(draws) if draws is not None else scenario_draws(p)
    held = scenario_draws(p, {k: d[k] for k in ("samples", "reduce", "seed", "noise_std", "uncertainty")},
                          seed_offset=1000)
    y0 = float(_y0(p))
    step = abs(float(p["scenario.setpoint"]) - y0)
    spec = spec_for(p, hidden)
    if step > 0:
        from dataclasses import replace
        spec = replace(spec, y_s=step)
    kp, ki, kd = (float(p[f"controller.{k}"]) for k in ("kp", "ki", "kd"))
    w0 = spec.initial(kp, ki, kd, seed=seed)
    name = study_name or f"{p.name}-learn-s{seed}"
    ev = ScenarioEvaluator(p, d, "mlp", spec, w0, objective=objective, duration_s=duration_s, threads=threads,
                           switch_penalty=float(switch_penalty))
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        scores: dict[str, Any] = {}
        pid_gains: dict[str, float] = {}
        pst = None
        if pid:   # first: its switching rate may be the policy's reference
            evp = ScenarioEvaluator(p, d, "pid", objective=objective, duration_s=duration_s, threads=threads)
            pst = Study(evp, default_bounds(p), optimizer=pid_optimizer or optim.DEFAULT, budget=budget, seed=seed,
                        storage=storage, study_name=name + "-pid", params=p, objective=evp.objective_name)
            pidres = pst.run(progress=progress)
            g = pidres.best_observed["gains"] or {"kp": kp, "ki": ki, "kd": kd}
            pid_gains = {k: float(g[k]) for k in ("kp", "ki", "kd")}
            x = np.array([pid_gains[k] for k in ("kp", "ki", "kd")])
            scores["pid"] = {**score(evp, x), "gains": pid_gains}
            scores["pid_heldout"] = score(evp, x, held)
            scores["pid_config_gains"] = score(evp, np.array([kp, ki, kd]))
        start = score(ev, np.zeros(spec.n_weights))
        pname = name + "-policy"
        if switch_penalty > 0:
            ref = scores["pid"]["switches_per_s"] if switch_ref == "pid" else start["switches_per_s"]
            if not ref > 0:
                raise ConfigError("switch_ref", switch_ref, f"a reference that switches the valves (it has {ref} /s)")
            ev.switch_ref_per_s = float(ref)
            start = score(ev, np.zeros(spec.n_weights))   # with its penalised cost
            pname += f"-sw{switch_penalty:g}-{switch_ref}"   # another objective: another study
        bounds = {nm: (-DELTA_RANGE, DELTA_RANGE) for nm in ev.names}
        opts = dict(options or {})
        if optimizer == "cma":
            opts.setdefault("sigma0", 0.1)   # 0.1 of the box: 0.6 per weight around the PID start
        st = Study(ev, bounds, optimizer=optimizer, budget=budget, seed=seed, options=opts, storage=storage,
                   study_name=pname, params=p, objective=ev.objective_name)
        pres = st.run(progress=progress)
        best = pres.best_observed["gains"]
        delta = np.array([best[nm] for nm in ev.names]) if best else np.zeros(spec.n_weights)
        w = w0 + delta
        pol = Policy(spec, w, meta={"config": getattr(p, "name", None), "optimizer": optimizer, "budget": budget,
                                    "seed": seed, "plant": plant_of(p).name,
                                    "switch_penalty": float(switch_penalty), "switch_ref": switch_ref})
        chosen = score(ev, delta)
        key = "cost" if switch_penalty > 0 else "iae"
        if not chosen[key] <= start[key]:   # no evaluated point beat the start (= the set's PID as a policy)
            delta, chosen = np.zeros(spec.n_weights), start
            w = w0.copy()
            pol = Policy(spec, w, meta={**pol.meta, "kept_start": True})
        scores = {"policy": chosen, "policy_heldout": score(ev, delta, held), "policy_start": start,
                  "kept_start": bool(not np.any(delta)), **scores}
        if pid:
            scores["paired"] = {"set": paired(scores["policy"], scores["pid"]),
                                "heldout": paired(scores["policy_heldout"], scores["pid_heldout"])}
        scores["objective"] = {"name": ev.objective_name, "switch_penalty": float(switch_penalty),
                               "switch_ref": switch_ref if switch_penalty > 0 else None,
                               "switch_ref_per_s": ev.switch_ref_per_s,
                               "form": "IAE" if switch_penalty == 0 else
                               "IAE x (1 + w max(0, s / s_ref - 1))"}
        scores["budget"] = {"evaluations": int(budget), "scenarios_per_evaluation": int(d["samples"]),
                            "simulations_each": int(budget) * int(d["samples"]), "optimizer": optimizer,
                            "pid_optimizer": pid_optimizer or optim.DEFAULT}
        scores["policy_spec"] = spec.to_json()
    finally:
        optuna.logging.set_verbosity(verbosity)
    wall = time.perf_counter() - t0
    scores["wall_s"] = wall
    return LearnResult(pol, pid_gains, scores, st, pst, d, held, wall)


def _y0(p) -> float:
    """The output at rest before the step (a 1-sample run)."""
    from ..plants import simulate_batch

    b = simulate_batch(p, n=1, duration_s=float(p["simulation.dt_s"]) * 2)
    return float(b.metrics["y0"][0])
