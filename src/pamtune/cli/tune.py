"""``pamtune tune``: tune controller gains in simulation or on a bench, in a resumable study.

Examples::

    pamtune tune thesis-table1 --objective iae --optimizer swoa --budget 500 --study runs.db
    pamtune tune my.toml --noise 0.0005 --jitter 0.05 --out report/ --json
    pamtune tune my.toml --bench tcp://beaglebone:5555 --secret-file ~/.pamtune-secret --batch 1

Options may also come from a ``[tune]`` table of the config (same names, ``_`` for ``-``;
``bounds`` as a string or a table ``{kp = [0, 5000], ...}``; ``options`` a table of optimiser
options); the command line overrides them.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Any

from ..errors import ConfigError
from ._common import add_json_flag, print_json

#: Keys a ``[tune]`` table may hold.
TUNE_KEYS = ("objective", "optimizer", "budget", "batch", "bounds", "seed", "noise", "jitter", "study",
             "study_name", "options", "bench", "secret_file", "out", "duration_s")

DEFAULTS: dict[str, Any] = {"objective": "iae", "optimizer": None, "budget": 500, "batch": None,
                            "bounds": None, "seed": 0, "noise": 0.0,
                            "jitter": 0.0, "study": None, "study_name": None, "options": {},
                            "bench": None, "secret_file": None, "out": None, "duration_s": None}


def register(subparsers: Any) -> None:
    """Add ``tune`` to the ``pamtune`` parser."""
    p = subparsers.add_parser(
        "tune", help="tune PID gains against an objective (simulation or bench), resumable",
        description="Tune controller gains against an objective in a persistent Optuna study "
        "(resumable after a crash: rerun the same command). See docs/studies.md.")
    p.add_argument("config", nargs="?", default="thesis-table1",
                   help="TOML config path or named parameter set (default thesis-table1)")
    p.add_argument("--objective", help="iae | itae | ise | direct | rise_time | ... (default iae)")
    p.add_argument("--optimizer", help="optimiser name, see pamtune.optim.available() (default pamtune.optim.DEFAULT)")
    p.add_argument("--budget", help="total evaluations of the study (default 500)")
    p.add_argument("--batch", help="points per ask (default 64 in simulation, 1 on a bench)")
    p.add_argument("--bounds", help="NAME=LO:HI,... (default: the parameter set's [tuning] bounds, "
                   "kp=0:5000,ki=0:4000,kd=0:20 for thesis-table1; see `pamtune params show CONFIG`)")
    p.add_argument("--study", help="SQLite file (runs.db) or Optuna RDB URL; default: in memory")
    p.add_argument("--study-name", help="study name (default CONFIG-OBJECTIVE-OPTIMIZER-seedS)")
    p.add_argument("--seed", help="optimiser and noise seed (default 0)")
    p.add_argument("--noise", help="injected sensor-noise std in load units (m or deg; default 0)")
    p.add_argument("--jitter", help="per-evaluation relative jitter of supply pressure and damping "
                   "(e.g. 0.05 = +-5 %%; default 0)")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="optimiser option (repeatable; VALUE parsed as TOML, e.g. n_samples=16)")
    p.add_argument("--duration", help="simulated time per evaluation [s] (default scenario.duration_s)")
    p.add_argument("--bench", help="tcp://HOST:PORT of a pamtune bench server (evaluate on the bench)")
    p.add_argument("--secret-file", help="file holding the bench's shared HMAC secret")
    p.add_argument("--out", help="directory for the report (plots, summary.md, result.json)")
    p.add_argument("--takeover", action="store_true",
                   help="run even if another live process on this host seems to write the study")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_json_flag(p)
    p.set_defaults(func=run)


def _parse_value(text: str, field: str) -> Any:
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word, e.g. recommend=model-min


def _int(v: Any, field: str, lo: int) -> int:
    if isinstance(v, str):
        try:
            v = int(v.strip())
        except ValueError:
            raise ConfigError(field, v, f"an integer >= {lo}") from None
    if isinstance(v, float) and v.is_integer():
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ConfigError(field, v, f"an integer >= {lo}")
    return v


def _float(v: Any, field: str, lo: float = 0.0, hi: float = math.inf) -> float:
    try:
        x = float(v) if not isinstance(v, bool) else math.nan
    except (TypeError, ValueError):
        x = math.nan
    if not (math.isfinite(x) and lo <= x <= hi):
        raise ConfigError(field, v, f"a number in [{lo:g}, {hi:g}]")
    return x


def _bounds_from_table(v: Any) -> Any:
    if isinstance(v, dict):
        out = {}
        for k, pair in v.items():
            if not isinstance(pair, (list, tuple)) or len(pair) != 2:
                raise ConfigError(f"tune.bounds.{k}", pair, "[LO, HI]")
            out[k] = tuple(pair)
        return out
    return v


def resolve_settings(args: argparse.Namespace, params: Any) -> dict[str, Any]:
    """Merge defaults, the config's ``[tune]`` table and the command line; validate."""
    table = params.extra.get("tune", {}) or {}
    if not isinstance(table, dict):
        raise ConfigError("tune", table, "a table [tune]")
    for k in table:
        if k not in TUNE_KEYS:
            raise ConfigError(f"tune.{k}", table[k], "keys of [tune]: " + ", ".join(TUNE_KEYS))
    s = dict(DEFAULTS)
    s.update(table)
    if "bounds" in table:
        s["bounds"] = _bounds_from_table(table["bounds"])
    cli = {"objective": args.objective, "optimizer": args.optimizer, "budget": args.budget,
           "batch": args.batch, "bounds": args.bounds, "seed": args.seed, "noise": args.noise,
           "jitter": args.jitter, "study": args.study, "study_name": args.study_name,
           "bench": args.bench, "secret_file": args.secret_file, "out": args.out,
           "duration_s": args.duration}
    for k, v in cli.items():
        if v is not None:
            s[k] = v
    opts = dict(s.get("options") or {})
    if not isinstance(s.get("options") or {}, dict):
        raise ConfigError("tune.options", s["options"], "a table of optimiser options")
    for item in args.option:
        if "=" not in item:
            raise ConfigError("--option", item, "KEY=VALUE")
        k, v = item.split("=", 1)
        opts[k.strip()] = _parse_value(v.strip(), "--option")
    s["options"] = opts
    from .. import objectives, optim

    if s["optimizer"] is None:
        s["optimizer"] = optim.DEFAULT
    if not isinstance(s["objective"], str) or s["objective"] not in objectives.available():
        raise ConfigError("--objective", s["objective"], "one of " + ", ".join(objectives.available()))
    if not isinstance(s["optimizer"], str) or s["optimizer"] not in optim.available():
        raise ConfigError("--optimizer", s["optimizer"], "one of " + ", ".join(optim.available()))
    s["budget"] = _int(s["budget"], "--budget", 1)
    if s["batch"] is not None:
        s["batch"] = _int(s["batch"], "--batch", 1)
    s["seed"] = _int(s["seed"], "--seed", 0)
    s["noise"] = _float(s["noise"], "--noise")
    s["jitter"] = _float(s["jitter"], "--jitter", 0.0, 0.95)
    if s["duration_s"] is not None:
        s["duration_s"] = _float(s["duration_s"], "--duration", 1e-3, 1e4)
    from ..study.runner import parse_bounds

    if s["bounds"] is None:  # the parameter set's own box (units of its output)
        from ..params.labels import labels_for
        s["bounds"] = labels_for(params).bounds
    from ._common import check_output_path
    check_output_path(s["out"], "--out" if args.out is not None else "tune.out", "dir")
    try:
        s["names"], s["bounds_array"] = parse_bounds(s["bounds"])
    except ConfigError as exc:
        field = exc.field if exc.field.startswith("bounds.") else "bounds"
        raise ConfigError("--" + field, exc.value, exc.allowed) from None
    return s


def _bench_evaluator(s: dict[str, Any], params: Any) -> Any:
    from ..bench import client as mod

    url = s["bench"]
    secret = None
    if s["secret_file"]:
        try:
            with open(os.path.expanduser(str(s["secret_file"])), "rb") as fh:
                secret = fh.read().strip()
        except OSError as exc:
            raise ConfigError("--secret-file", s["secret_file"], f"a readable file ({exc.strerror})") from None
        if not secret:
            raise ConfigError("--secret-file", s["secret_file"], "a file holding a non-empty secret")
    kw: dict[str, Any] = {"secret": secret}
    if s["duration_s"] is not None:
        kw["duration_s"] = s["duration_s"]
    return mod.BenchEvaluator(url, params, s["objective"], s["names"], **kw)


def run(args: argparse.Namespace) -> int:
    """Run ``pamtune tune``."""
    import optuna

    from ..study import NoiseSpec, SimEvaluator, default_study_name
    from ..study.runner import Study

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    from ..plants import PlantEvaluator, PlantParams
    from ._common import load_config
    params = load_config(args.config)   # any plant's set, or a fitted rig (pamtune.rigs.to_plant)
    s = resolve_settings(args, params)
    from ..params.labels import check_setpoint
    check_setpoint(params)
    noise = NoiseSpec(sensor_std=s["noise"], jitter=s["jitter"], seed=s["seed"])
    if isinstance(params, PlantParams) and not s["bench"]:
        if noise.active:
            raise ConfigError("--noise/--jitter", f"{s['noise']}/{s['jitter']}", "0 for a plant set or fitted rig "
                              "(set its sensor.noise_std in the config instead)")
        evaluator = PlantEvaluator(params, s["objective"], s["names"], duration_s=s["duration_s"])
    elif s["bench"]:
        if noise.active:
            raise ConfigError("--noise/--jitter", f"{s['noise']}/{s['jitter']}",
                              "0 with --bench (the bench brings its own noise)")
        evaluator = _bench_evaluator(s, params)
    else:
        evaluator = SimEvaluator(params, s["objective"], s["names"], noise if noise.active else None,
                                 duration_s=s["duration_s"])
    name = s["study_name"] or default_study_name(args.config, s["objective"], s["optimizer"], s["seed"],
                                                 noise if noise.active else None, bench=bool(s["bench"]))
    study = Study(evaluator, dict(zip(s["names"], map(tuple, s["bounds_array"]))),
                  optimizer=s["optimizer"], budget=s["budget"], batch=s["batch"], seed=s["seed"],
                  options=s["options"], storage=s["study"], study_name=name, params=params,
                  objective=s["objective"], takeover=args.takeover)
    progress = not args.json and not args.no_progress and sys.stderr.isatty()
    res = study.run(progress=progress)
    out = res.to_dict()
    rig_map = (getattr(params, "extra", None) or {}).get("fitted_rig")
    if rig_map:
        out["fitted_rig"] = rig_map
    if s["out"]:
        out["report"] = res.report(str(s["out"]))
    if args.json:
        print_json(out)
        return 0
    from ..params.labels import labels_for
    lab = labels_for(params)
    ou = lab.objective_unit(res.objective) if isinstance(res.objective, str) else ""
    ou = f" {ou}" if ou else ""
    g = ", ".join(f"{k} = {v:.6g}" + (f" {lab.gain_unit(k)}" if lab.gain_unit(k) else "")
                  for k, v in res.recommended.items())
    print(f"study {res.study_name} ({res.storage_url}): {res.n_evaluations} evaluations "
          f"({res.n_replayed} replayed, {res.n_evaluated} new, {out['failed']} failed) in {res.wall_s:.2f} s")
    print(f"recommended ({res.recommendation_rule}): {g}")
    print(f"  noise-free {res.objective} = {out['noise_free_objective']}{ou}")
    dep = out.get("deployed_objective")
    if dep:  # what the user gets with the noise in the loop (issue 14)
        print(f"  deployed (noise in the loop, mean over {dep['k']} fresh realisations) {res.objective} = "
              f"{dep['mean']:.6g}{ou} [95 % CI {dep['ci'][0]:.6g}, {dep['ci'][1]:.6g}]")
    bo = res.best_observed
    if bo["gains"]:
        print("best observed: " + ", ".join(f"{k} = {v:.6g}" for k, v in bo["gains"].items())
              + f" (observed {bo['cost']:.6g}{ou}, noise-free {out['best_observed']['noise_free_objective']}{ou})")
    for r in out["thesis"]:
        print(f"  thesis Table {r['table']} test {r['test']} ({r['objective']}: kp={r['kp']}, ki={r['ki']}, "
              f"kd={r['kd']}): noise-free {res.objective} = {r['cost']}{ou}")
    if rig_map:
        pr = rig_map.get("projection") or {}
        print(f"plant: fitted rig {rig_map['rig']} as {rig_map['plant']} (pamtune.rigs.to_plant)"
              + (f"; static stroke of the projected muscle off by {1e3 * pr['rms_m']:.2f} mm rms" if pr else ""))
        for line in rig_map.get("notes", []) + [f"not represented: {x}" for x in rig_map.get("not_represented", [])]:
            print(f"  {line}")
        if rig_map.get("fit_trusted") is False:
            print("  the fit was NOT trusted: " + "; ".join(rig_map.get("fit_problems", [])))
    if s["out"]:
        print(f"report: {out['report'].get('summary')}")
    return 0
