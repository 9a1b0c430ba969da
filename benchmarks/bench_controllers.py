"""Controller comparison (issue 15): tuned PID, scheduled PID, learned MLP policy, MPC (MPPI) and an
RL agent where one runs, on thesis-table1, thesis-arm, regulator-dmsp10 and antagonistic-pair.

    .venv/bin/python benchmarks/bench_controllers.py --quick     # a few minutes
    .venv/bin/python benchmarks/bench_controllers.py             # the full protocol (budget 1800)

Protocol (fixed seeds; every method gets the same simulation budget where it is tuned)
    * scenario set: the set's ``[robust]`` table or :data:`pamtune.study.learn.DEFAULT_VARIATION`
      (8 scenarios: set-point x U(0.6, 1.4), load and supply x U(0.8, 1.2), seed 0) for tuning /
      learning; the scores are on a *held-out* draw of the same distribution (seed + 1000);
    * tuned PID: kp, ki, kd in the set's tuning box, :data:`pamtune.optim.DEFAULT`, B evaluations
      (each on all 8 scenarios);
    * scheduled PID (:mod:`pamtune.control.schedule`): the scenarios split in 3 set-point bins, one
      gain set per bin tuned by the default tuner with B evaluations on its bin's scenarios (the
      same simulations in all), looked up by the step (``nearest``);
    * learned policy: MLP 8-8 (:mod:`pamtune.control.policy`), CMA-ES over the weights from the
      set's PID, B evaluations (``pamtune learn``);
    * MPC: MPPI (:mod:`pamtune.control.mpc`, the stepper as model, its default horizon and samples;
      not tuned), on the first scenarios of the held-out set (``--mpc-scenarios``);
    * RL: stable-baselines3 on :mod:`pamtune.envs`, when installed.
Metrics: IAE (mean, 95 % t interval over the held-out scenarios), overshoot [% of the step],
settling time (2 %), switches per second (PWM valve switches; command reversals for regulators),
robustness (IAE at the nominal set-point with load x 0.8 / 1.2 and supply x 0.8 / 1.2: the worst
of the four over the nominal), compute per control step (CPU, one thread: the Python controller
objects the bench runs; MPC's ``act``).
Output: a Markdown table on stdout and ``benchmarks/results/controllers/{quick,full}.json``.
"""
from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

SETS = ("thesis-table1", "thesis-arm", "regulator-dmsp10", "antagonistic-pair")


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def mean_ci(c: np.ndarray) -> dict:
    from scipy import stats

    fin = c[np.isfinite(c)]
    n = fin.size
    m = float(fin.mean()) if n else math.inf
    h = float(stats.t.ppf(0.975, n - 1) * fin.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    return {"iae": m, "ci95": [m - h, m + h], "failed": int(c.size - n)}


def subset(draws: dict, idx) -> dict:
    return {**draws, "samples": len(idx), "inputs": {k: np.asarray(v)[idx] for k, v in draws["inputs"].items()}}


def batch_scores(b, S: int) -> dict:
    m = b.metrics
    out = mean_ci(np.asarray(b.cost, float))
    out.update(overshoot_pct=float(np.nanmean(m["overshoot_pct"])), t_settle_s=float(np.nanmean(m["t_settle"])),
               switches_per_s=float(np.mean(m["switches_per_s"])))
    return out


def robustness(p, run, keys) -> dict:
    """IAE at the nominal set-point with each load / supply field of ``keys`` (the scenario set's)
    x 0.8 and x 1.2 (``run(cases)`` -> costs), the worst case relative to the nominal."""
    cases = {"nominal": {}}
    for k in keys:
        for f in (0.8, 1.2):
            cases[f"{k} x{f}"] = {k: float(p[k]) * f}
    c = run(cases)
    nom = c["nominal"]
    worst = max(v for k, v in c.items() if k != "nominal")
    return {"cases": c, "worst_over_nominal": worst / nom if nom > 0 else math.inf}


def cost_per_step_us(ctl, sp: float, y: float, dt: float, n: int = 3000, **kw) -> float:
    t0 = time.thread_time()
    for k in range(n):
        ctl.update(sp, y + 1e-6 * (k % 7), dt, **kw)
    return 1e6 * (time.thread_time() - t0) / n


def run_set(name: str, budget: int, mpc_scenarios: int, mpc_kw: dict, seed: int) -> dict:
    import optuna

    import pamtune.plants as pl
    from pamtune import optim
    from pamtune.control.pid import PID
    from pamtune.control.schedule import ScheduledGains
    from pamtune.study.learn import ScenarioEvaluator, learn, scenario_draws
    from pamtune.study.runner import Study

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    p = pl.load(name)
    draws = scenario_draws(p)
    held = scenario_draws(p, {k: draws[k] for k in ("samples", "reduce", "seed", "noise_std", "uncertainty")},
                          seed_offset=1000)
    S = int(held["samples"])
    out: dict = {"set": name, "plant": pl.plant_of(p).name, "budget_evaluations": budget, "scenarios": S,
                 "uncertainty": draws["uncertainty"]}
    t0 = time.perf_counter()
    # ---- learned policy and the tuned PID (pamtune learn: same evaluations x scenarios)
    res = learn(p, draws, budget=budget, seed=seed)
    out["learn_wall_s"] = time.perf_counter() - t0
    pol = res.policy
    gains = res.pid_gains
    Xg = np.array([[gains[k] for k in ("kp", "ki", "kd")]])
    evp = ScenarioEvaluator(p, held, "pid")
    evm = ScenarioEvaluator(p, held, "mlp", pol.spec, pol.weights)
    b, _ = evp.simulate(Xg)
    out["pid"] = {**batch_scores(b, S), "gains": gains}
    b, _ = evm.simulate(np.zeros((1, pol.spec.n_weights)))
    out["policy"] = {**batch_scores(b, S), "spec": pol.spec.describe()}
    # ---- scheduled PID: 3 set-point bins, each tuned with the same evaluation budget
    t1 = time.perf_counter()
    sp_train = np.asarray(draws["inputs"]["scenario.setpoint"])
    y0 = float(pl.simulate_batch(p, n=1, duration_s=2 * float(p["simulation.dt_s"])).metrics["y0"][0])
    edges = np.quantile(sp_train, [0, 1 / 3, 2 / 3, 1])
    rows = []
    from pamtune.plants import default_bounds
    for j in range(3):
        idx = np.where((sp_train >= edges[j]) & ((sp_train < edges[j + 1]) if j < 2 else (sp_train <= edges[j + 1])))[0]
        if idx.size == 0:
            continue
        ev = ScenarioEvaluator(p, subset(draws, idx), "pid")
        st = Study(ev, default_bounds(p), optimizer=optim.DEFAULT, budget=budget, seed=seed, study_name=f"sched{j}")
        g = st.run().best_observed["gains"]
        rows.append({"y_from": y0, "y_to": float(sp_train[idx].mean()), **{k: float(g[k]) for k in ("kp", "ki", "kd")}})
    table = ScheduledGains.from_rows(rows, mode="nearest")
    sp_held = np.asarray(held["inputs"]["scenario.setpoint"])
    G = table.gains_many(np.full(S, y0), sp_held)
    b = pl.simulate_batch(p, inputs={**held["inputs"], "kp": G[:, 0], "ki": G[:, 1], "kd": G[:, 2]}, n=S,
                          objective="iae", count_switches=True, seed=int(held["seed"]))
    out["scheduled_pid"] = {**batch_scores(b, S), "rows": rows, "tune_wall_s": time.perf_counter() - t1}

    # ---- robustness (+-20 % load and supply at the nominal set-point)
    def rob(kw_fn):
        def run(cases):
            c = {}
            for label, inp in cases.items():
                bb = pl.simulate_batch(p, n=1, objective="iae", inputs={k: [v] for k, v in inp.items()}, **kw_fn(inp))
                c[label] = float(bb.cost[0])
            return c
        return robustness(p, run, [k for k in draws["uncertainty"] if k != "scenario.setpoint"])
    out["pid"]["robustness"] = rob(lambda inp: {"kp": gains["kp"], "ki": gains["ki"], "kd": gains["kd"]})
    out["policy"]["robustness"] = rob(lambda inp: {"policy": pol})
    gn = table.gains(y0, float(p["scenario.setpoint"]))
    out["scheduled_pid"]["robustness"] = rob(lambda inp: {"kp": gn[0], "ki": gn[1], "kd": gn[2]})
    # ---- compute per control step (the bench's Python controllers)
    Ts = 1.0 / float(p["controller.rate_hz"]) if float(p["controller.rate_hz"]) > 0 else float(p["simulation.dt_s"])
    sp0 = float(p["scenario.setpoint"])
    out["pid"]["us_per_step"] = cost_per_step_us(PID(gains["kp"], gains["ki"], gains["kd"]), sp0, y0, Ts)
    out["policy"]["us_per_step"] = cost_per_step_us(pol.controller(), sp0, y0, Ts, pressure_pa=3e5)
    from pamtune.control.schedule import ScheduledPID
    out["scheduled_pid"]["us_per_step"] = cost_per_step_us(ScheduledPID(table), sp0, y0, Ts)
    # ---- MPC (MPPI), not tuned, on the first held-out scenarios
    try:
        from pamtune.control.mpc import run_mpc
    except ImportError as exc:   # pragma: no cover - the MPC module is absent
        out["mpc"] = {"skipped": f"pamtune.control.mpc not importable ({exc})"}
    else:
        t2 = time.perf_counter()
        costs, os_, sw, ms, p95, ts_ = [], [], [], [], [], []
        for j in range(min(mpc_scenarios, S)):
            inp = {k: float(np.asarray(v)[j]) for k, v in held["inputs"].items()}
            pj = pl.load(p, {"scenario.setpoint": inp.pop("scenario.setpoint")}) if "scenario.setpoint" in inp else p
            kw = dict(mpc_kw)
            from pamtune.sim.harness import options
            _, dt_, every = options(p)
            if every * dt_ > 0.01:   # MPPI's 10 ms default, or the set's slower loop (the arm: 30 Hz)
                kw.setdefault("control_period_s", every * dt_)
            r = run_mpc(pj, plant_inputs=inp, seed=int(held["seed"]), **kw)
            costs.append(r.metrics["iae"])
            os_.append(r.metrics["overshoot_pct"])
            ts_.append(r.metrics["t_settle"])
            if pl.plant_of(p).name == "pam-valves":
                sw.append(r.metrics["valve_switches_per_s"])
            else:   # the harness's reversal rule on MPC's commands (the stepper counts valves only)
                from pamtune.sim.harness import REVERSAL_BAND, command_reversals
                band = REVERSAL_BAND * float(p["controller.output_limit"])
                sw.append(command_reversals(r.u, band) / (r.t[-1] if len(r.t) else 1.0))
            ms.append(r.step_ms)
            p95.append(r.step_ms_p95)
        c = np.array(costs)
        out["mpc"] = {**mean_ci(c), "scenarios": len(costs), "overshoot_pct": float(np.nanmean(os_)),
                      "t_settle_s": float(np.nanmean(ts_)), "switches_per_s": float(np.mean(sw)),
                      "us_per_step": 1e3 * float(np.median(ms)), "ms_per_step_p95": float(np.max(p95)),
                      "settings": r.settings, "wall_s": time.perf_counter() - t2,
                      "note": "MPC switches: the stepper's valve_switches (pam-valves) or the harness's reversal "
                              "rule on its commands (regulators)"}
        # the other controllers on the same first scenarios (a paired comparison)
        k = len(costs)
        for key, fn in (("pid", lambda: evp.simulate(Xg, subset(held, np.arange(k)))),
                        ("policy", lambda: evm.simulate(np.zeros((1, pol.spec.n_weights)), subset(held, np.arange(k))))):
            out["mpc"][f"{key}_on_same_scenarios"] = float(np.mean(fn()[1]))
    # ---- RL: not trained here (hours of CPU for PPO/SAC at these rates); the SB3 example compares
    # an agent with PID on the set's own step
    out["rl"] = {"skipped": "not run here: examples/rl_sb3/train.py trains an SB3 agent on pamtune.envs "
                 "and compares it with PID on the set's step"}
    out["wall_s"] = time.perf_counter() - t0
    return out


def table(results: list[dict]) -> str:
    lines = ["| set | controller | IAE mean [95 % CI] (held-out) | overshoot % | settling s | switches/s | "
             "worst ±20 % load/supply / nominal | compute per step |",
             "|---|---|---|---|---|---|---|---|"]
    for r in results:
        for key, label in (("pid", "tuned PID"), ("scheduled_pid", "scheduled PID"), ("policy", "learned policy"),
                           ("mpc", "MPC (MPPI)"), ("rl", "RL")):
            d = r.get(key)
            if not d:
                continue
            if "skipped" in d:
                lines.append(f"| {r['set']} | {label} | {d['skipped']} | | | | | |")
                continue
            rob = d.get("robustness", {}).get("worst_over_nominal")
            comp = d.get("us_per_step")
            comp_s = "" if comp is None else (f"{comp / 1e3:.1f} ms" if comp > 1e3 else f"{comp:.1f} µs")
            extra = f" ({d['scenarios']} scenarios)" if key == "mpc" else ""
            lines.append(f"| {r['set']} | {label} | {d['iae']:.4g} [{d['ci95'][0]:.4g}, {d['ci95'][1]:.4g}]{extra} | "
                         f"{d['overshoot_pct']:.3g} | {d['t_settle_s']:.3g} | {d['switches_per_s']:.3g} | "
                         f"{'' if rob is None else f'{rob:.3g}'} | {comp_s} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="budget 150 evaluations, MPC on 2 scenarios (minutes)")
    ap.add_argument("--budget", type=int, help="evaluations per tuned method (default 1800, quick 150)")
    ap.add_argument("--sets", default=",".join(SETS), help="comma-separated parameter sets")
    ap.add_argument("--mpc-scenarios", type=int, help="held-out scenarios MPC runs (default 8, quick 2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="JSON output (default benchmarks/results/controllers/{quick,full}.json)")
    a = ap.parse_args(argv)
    budget = a.budget or (150 if a.quick else 1800)
    mpc_n = a.mpc_scenarios if a.mpc_scenarios is not None else (2 if a.quick else 8)
    mpc_kw = {}
    results = []
    t0 = time.perf_counter()
    out = Path(a.out) if a.out else Path(__file__).parent / "results" / "controllers" / ("quick.json" if a.quick else "full.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    from pamtune.io import write_json
    head = ""
    for name in [s.strip() for s in a.sets.split(",") if s.strip()]:
        print(f"# {name} ...", file=sys.stderr, flush=True)
        results.append(run_set(name, budget, mpc_n, mpc_kw, a.seed))
        print(f"#   {results[-1]['wall_s']:.0f} s", file=sys.stderr, flush=True)
        head = (f"machine: {cpu_name()}, {__import__('os').cpu_count()} CPUs; budget {budget} evaluations x 8 "
                f"scenarios per tuned method; total {time.perf_counter() - t0:.0f} s")
        write_json({"machine": head, "results": results}, out)   # after every set
    print(head)
    print(table(results))
    print(f"written {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
