"""``pamtune learn``: learn an MLP control law on a config's scenario set, beside the PID tuned by
the default tuner at the same simulation budget.

Examples::

    pamtune learn thesis-table1 --budget 1800 --out reports/learn-t1
    pamtune learn regulator-dmsp10 --optimizer ncma --budget 600 --out out/ --json
    pamtune learn my.toml --out out/ --resume          # continue the study in out/study.db
    pamtune learn thesis-table1 --switch-penalty 10 --out out/   # IAE x (1 + 10 max(0, s/s_PID - 1))

The scenario set is the config's ``[robust]`` table (``samples``, ``seed``, ``reduce``,
``uncertainty`` over any per-instance field of the plant, ``scenario.setpoint`` included; see
``pamtune.sweep.robust``), or by default 8 scenarios with set-point x U(0.6, 1.4), load and supply
x U(0.8, 1.2). See docs/control.md.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ._common import add_json_flag, add_output_argument, print_json


def register(subparsers: Any) -> None:
    """Add ``learn`` to the ``pamtune`` parser."""
    p = subparsers.add_parser(
        "learn", help="learn an MLP control law (policy) against the tuned PID, resumable",
        description="Optimise the weights of a small MLP policy on batches of simulations over the config's "
        "[robust] scenario set (a resumable study in OUT/study.db), tune the PID with the default tuner at "
        "the same simulation budget, and compare both on the same set and on a held-out draw. See docs/control.md.")
    p.add_argument("config", nargs="?", default="thesis-table1",
                   help="TOML config path or named parameter set of any plant (default thesis-table1)")
    p.add_argument("--policy", default="mlp", choices=["mlp"], help="policy kind (default mlp)")
    p.add_argument("--hidden", default="8,8", help="two hidden layer sizes H1,H2 (default 8,8)")
    p.add_argument("--optimizer", help="optimiser of the weights, see pamtune.optim.available() (default cma)")
    p.add_argument("--budget", default="1800",
                   help="evaluations for the policy (each on every scenario); the PID gets the same (default 1800)")
    p.add_argument("--seed", default="0", help="optimiser seed and the hidden layers' start (default 0)")
    p.add_argument("--duration", help="simulated time per scenario [s] (default scenario.duration_s)")
    p.add_argument("--no-pid", action="store_true", help="do not tune the PID (no comparison)")
    p.add_argument("--switch-penalty", default="0",
                   help="w >= 0: the policy's cost is IAE x (1 + w max(0, s / s_ref - 1)), s its valve switches "
                   "per second (the set's mean); 0 (default): the IAE alone")
    p.add_argument("--switch-ref", default="pid", choices=["pid", "start"],
                   help="s_ref: the tuned PID's switching rate (default; the PID is tuned first) or the start "
                   "policy's (the set's PID)")
    add_output_argument(p, "--out", kind="dir", required=True,
                        help="directory for the study (study.db), policy.npz, report.md, responses.png, result.json")
    p.add_argument("--resume", action="store_true", help="continue the study stored in OUT/study.db")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_json_flag(p)
    p.set_defaults(func=run)


def _int(v: Any, field: str, lo: int) -> int:
    try:
        x = int(str(v).strip())
    except ValueError:
        raise ConfigError(field, v, f"an integer >= {lo}") from None
    if x < lo:
        raise ConfigError(field, v, f"an integer >= {lo}")
    return x


def run(args: argparse.Namespace) -> int:
    """Run ``pamtune learn``."""
    from .. import optim
    from ..study.learn import DEFAULT_LEARNER, learn, scenario_draws
    from ._common import load_config

    params = load_config(args.config)
    budget = _int(args.budget, "--budget", 2)
    seed = _int(args.seed, "--seed", 0)
    try:
        hidden = tuple(int(v) for v in str(args.hidden).split(","))
    except ValueError:
        hidden = ()
    if len(hidden) != 2 or min(hidden) < 1 or max(hidden) > 64:
        raise ConfigError("--hidden", args.hidden, "two layer sizes H1,H2 in 1..64, e.g. 8,8")
    opt = args.optimizer or DEFAULT_LEARNER
    if opt not in optim.available():
        raise ConfigError("--optimizer", opt, "one of " + ", ".join(optim.available()))
    try:
        w = float(str(args.switch_penalty).strip())
    except ValueError:
        w = math.nan
    if not (math.isfinite(w) and 0 <= w <= 1e6):
        raise ConfigError("--switch-penalty", args.switch_penalty, "a number in [0, 1e6] (0: the IAE alone)")
    if w > 0 and args.switch_ref == "pid" and args.no_pid:
        raise ConfigError("--switch-ref", "pid", "'start' with --no-pid (no tuned PID to take the rate from)")
    duration = None
    if args.duration is not None:
        try:
            duration = float(args.duration)
        except ValueError:
            duration = math.nan
        if not (math.isfinite(duration) and 1e-3 <= duration <= 1e4):
            raise ConfigError("--duration", args.duration, "a number of seconds in [0.001, 10000]")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    db = out / "study.db"
    if db.exists() and not args.resume:
        raise ConfigError("--out", str(out), "a folder without a study.db, or --resume to continue that study")
    draws = scenario_draws(params)
    progress = not args.json and not args.no_progress and sys.stderr.isatty()
    res = learn(params, draws, optimizer=opt, budget=budget, seed=seed, storage=str(db), hidden=hidden,
                duration_s=duration, progress=progress, pid=not args.no_pid,
                switch_penalty=w, switch_ref=args.switch_ref)
    res.policy.save(out / "policy.npz")
    report = write_report(res, params, out, duration)
    summary = {k: v for k, v in res.scores.items()}
    summary["files"] = {"policy": str(out / "policy.npz"), "study": str(db), **report}
    summary["scenarios"] = {"samples": int(draws["samples"]), "seed": draws["seed"], "reduce": draws["reduce"],
                            "uncertainty": draws["uncertainty"]}
    from ..io import write_json
    write_json(summary, out / "result.json")
    if args.json:
        print_json(summary)
        return 0
    s = res.scores
    pol = s["policy"]
    print(f"learned {res.policy.spec.describe()} on {params.name} with {opt}: {budget} evaluations x "
          f"{draws['samples']} scenarios in {res.wall_s:.1f} s (studies in {db})")
    ob = s["objective"]
    if ob["switch_penalty"] > 0:
        print(f"  objective IAE x (1 + {ob['switch_penalty']:g} max(0, s / s_ref - 1)), s_ref = "
              f"{ob['switch_ref_per_s']:.4g} switches/s ({ob['switch_ref']})")
    print(f"  policy IAE {pol['iae']:.6g} [95 % CI {pol['ci95'][0]:.6g}, {pol['ci95'][1]:.6g}]"
          + (f", {pol['switches_per_s']:.3g} switches/s" if "switches_per_s" in pol else ""))
    if "pid" in s:
        q = s["pid"]
        print(f"  PID    IAE {q['iae']:.6g} [95 % CI {q['ci95'][0]:.6g}, {q['ci95'][1]:.6g}]"
              + (f", {q['switches_per_s']:.3g} switches/s" if "switches_per_s" in q else "")
              + f" (tuned by {s['budget']['pid_optimizer']}: "
              + ", ".join(f"{k} = {v:.6g}" for k, v in q["gains"].items()) + ")")
        print(f"  held-out scenarios: policy {s['policy_heldout']['iae']:.6g}, PID {s['pid_heldout']['iae']:.6g}")
        for where in ("set", "heldout"):
            pc = s["paired"][where]
            print(f"  paired ({where}): policy/PID - 1 = {100 * pc['relative_iae_change']:+.1f} % "
                  f"[95 % CI {100 * pc['ci95'][0]:+.1f}, {100 * pc['ci95'][1]:+.1f} %], policy better on "
                  f"{pc['wins']} of {pc['scenarios']} scenarios")
            if "meets" in pc:
                print(f"    switches policy - PID = {pc['switches_change_per_s']:+.3g} /s [95 % CI "
                      f"{pc['switches_change_ci95'][0]:+.3g}, {pc['switches_change_ci95'][1]:+.3g}]; lower IAE at "
                      f"<= switches: {'yes' if pc['meets']['both'] else 'no'}"
                      f" (with the switching CI: {'yes' if pc['meets']['both_ci'] else 'no'})")
    print(f"report: {report['report']}")
    return 0


def write_report(res: Any, params: Any, out: Path, duration: float | None) -> dict[str, str]:
    """``responses.png`` (the learned policy and the PID on three scenarios of the set) and
    ``report.md``."""
    import matplotlib.figure
    import numpy as np

    from ..plants import simulate_batch

    d = res.draws
    S = int(d["samples"])
    idx = sorted({0, S // 2, S - 1})
    inputs = {k: np.asarray(v, float)[idx] for k, v in d["inputs"].items()}
    # count_switches as in the study: the same compiled variants
    pol = simulate_batch(params, inputs=inputs, n=len(idx), policy=res.policy, record=10, duration_s=duration,
                         seed=int(d["seed"]), count_switches=True)
    fig = matplotlib.figure.Figure(figsize=(8, 6))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    runs = [("policy", pol, "-")]
    if res.pid_gains:
        pid = simulate_batch(params, inputs={**inputs, **{k: np.full(len(idx), v) for k, v in res.pid_gains.items()}},
                             n=len(idx), record=10, duration_s=duration, seed=int(d["seed"]), count_switches=True)
        runs.append(("PID", pid, "--"))
    for label, b, ls in runs:
        t = b.signal("t")
        for j in range(len(idx)):
            a1.plot(t[j], b.signal("y")[j], ls, color=f"C{j}", label=f"{label}, scenario {idx[j]}")
            a2.plot(t[j], b.signal("u")[j], ls, color=f"C{j}", lw=0.8)
    t = pol.signal("t")
    for j in range(len(idx)):
        a1.plot(t[j], pol.signal("setpoint")[j], ":", color="k", lw=0.8)
    from ..params.labels import labels_for
    lab = labels_for(params)
    a1.set_ylabel(lab.output_label)
    a1.legend(fontsize=7, ncol=2)
    a2.set_ylabel("u (command)")
    a2.set_xlabel("t [s]")
    fig.suptitle(f"learned policy (solid) vs tuned PID (dashed): {params.name}")
    png = out / "responses.png"
    fig.savefig(png, dpi=110)
    s = res.scores
    lines = [f"# pamtune learn: {params.name}", "",
             f"Policy {res.policy.spec.describe()}, optimiser {s['budget']['optimizer']}, "
             f"{s['budget']['evaluations']} evaluations x {s['budget']['scenarios_per_evaluation']} scenarios; "
             f"PID tuned by {s['budget']['pid_optimizer']} with the same budget. Wall time {res.wall_s:.1f} s.", "",
             "| controller | IAE mean | 95 % CI | held-out IAE | overshoot % | switches/s |", "|---|---|---|---|---|---|"]
    rows = [("learned policy", "policy"), ("policy at the start (= set's PID)", "policy_start")]
    if "pid" in s:
        rows += [("PID (tuned)", "pid"), ("PID (set's gains)", "pid_config_gains")]
    for label, key in rows:
        r = s[key]
        ho = s.get(key + "_heldout", {}).get("iae")
        lines.append(f"| {label} | {r['iae']:.6g} | {r['ci95'][0]:.6g} .. {r['ci95'][1]:.6g} | "
                     f"{'' if ho is None else f'{ho:.6g}'} | {r['overshoot_pct']:.3g} | {r.get('switches_per_s', math.nan):.3g} |")
    lines += ["", "![responses](responses.png)", ""]
    md = out / "report.md"
    md.write_text("\n".join(lines))
    return {"report": str(md), "plot": str(png)}
