"""``pamtune simulate``: one closed-loop step response, its metrics and plot."""
from __future__ import annotations

import argparse

from ._common import add_json_flag, print_json


def add_overrides(p: argparse.ArgumentParser) -> None:
    """``--set section.name=value`` (repeatable), shared by commands that take a config."""
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.NAME=VALUE",
                   help="override one parameter, e.g. --set supply.gauge_pressure_pa=5e5 (repeatable)")


def parse_overrides(items: list[str]) -> dict:
    """``["a.b=1", "c.d=euler"]`` -> ``{"a.b": 1.0, "c.d": "euler"}``."""
    from ..errors import ConfigError

    out: dict = {}
    for item in items:
        if "=" not in item:
            raise ConfigError("--set", item, "SECTION.NAME=VALUE")
        key, val = item.split("=", 1)
        try:
            out[key.strip()] = float(val)
        except ValueError:
            out[key.strip()] = val.strip()
    return out


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="simulate one step response and print its metrics",
                       description="Simulate the closed loop of CONFIG (a TOML file or a shipped set such "
                                   "as thesis-table1) with the given PID gains; print IAE, ITAE, ISE, the "
                                   "direct score (eq. 6.15-6.18) and step metrics; optionally plot.")
    p.add_argument("config", nargs="?", default="thesis-table1", help="TOML config or set name (default thesis-table1)")
    p.add_argument("--kp", type=float, help="proportional gain [1/m, or 1/deg for the arm] (default: the config's)")
    p.add_argument("--ki", type=float, help="integral gain [1/(m s) or 1/(deg s)] (default: the config's)")
    p.add_argument("--kd", type=float, help="derivative gain [s/m or s/deg] (default: the config's)")
    p.add_argument("--setpoint", type=float, help="set-point [m, or deg for the arm]; it must lie in the "
                   "range the muscle can reach (`pamtune params show CONFIG` prints it)")
    p.add_argument("--duration", type=float, help="simulated time [s]")
    p.add_argument("--dt", type=float, help="physics step [s]")
    p.add_argument("--method", choices=["euler", "rk4"], help="integrator")
    p.add_argument("--scenario", metavar="TOML", help="a scenario file: its [scenario] table (profile = step, staircase, "
                   "ramp, sine or table; replay = command or input with a table; see pamtune.sim.scenario)")
    p.add_argument("--backend", choices=["numba", "reference"], help="simulator backend")
    add_overrides(p)
    p.add_argument("--plot", metavar="PNG", help="write the step-response plot here")
    p.add_argument("--csv", metavar="CSV", help="write the recorded trajectory here (with units; "
                   "`pamtune fit dynamic` reads it)")
    add_json_flag(p)
    p.set_defaults(func=run)


#: ``simulate --csv`` columns: (header, recorded signal, unit with ``{u}`` the output's unit, what).
#: The first three (and the pressure and duty) are the columns ``pamtune fit dynamic`` reads.
CSV_COLUMNS = [
    ("time_s", "t", "s", "time"),
    ("setpoint_{u}", "setpoint", "{u}", "set-point (before the step: the initial output)"),
    ("position_{u}", "y_measured", "{u}", "sensor reading of the output (what a recording holds)"),
    ("pressure_gauge_pa", "pressure_gauge_pa", "Pa", "muscle gauge pressure"),
    ("u", "u", "-", "PWM duty (+ fill valve, - exhaust valve)"),
    ("true_output_{u}", "y", "{u}", "true output (no sensor noise or delay)"),
    ("velocity_{u}_per_s", "y_dot", "{u}/s", "output rate"),
    ("fill_valve", "fill_valve", "-", "fill-valve opening"),
    ("exhaust_valve", "exhaust_valve", "-", "exhaust-valve opening"),
    ("tension_n", "tension_n", "N", "muscle tension (nan in the initial row)"),
]


def trajectory_csv(res, params, gains: dict) -> str:
    """The recorded trajectory as CSV that ``pamtune fit dynamic`` reads: ``# key = value``
    metadata (unit, gains, step time, sensor noise), one comment line of units, a header, a first
    row at t = 0 with the state before the step (set-point = initial output), then one row per
    recorded sample, numbers as ``%.9g``.
    """
    import numpy as np

    u = params.measurement_unit
    sig = res.signals
    t = np.asarray(sig["t"], float)
    y0 = float(res.metrics.get("y0", sig["y"][0]))
    step_t = float(params["scenario.step_time_s"])
    init = {"t": 0.0, "setpoint": y0, "y_measured": y0, "y": y0, "y_dot": 0.0,
            "pressure_gauge_pa": float(params["gas.initial_pressure_pa"] - params["gas.atmospheric_pressure_pa"]),
            "u": float(sig["u"][0]), "fill_valve": 0.0, "exhaust_valve": 0.0, "tension_n": float("nan")}
    cols = [(h.format(u=u), k, un.format(u=u), what) for h, k, un, what in CSV_COLUMNS if k in sig]
    lines = [f"# pamtune simulate: {params.name}, kp = {gains['kp']:.9g}, ki = {gains['ki']:.9g}, kd = {gains['kd']:.9g}",
             f"# unit = {u}"]
    lines += [f"# {k} = {gains[k]!r}" for k in ("kp", "ki", "kd")]
    lines += [f"# step_time_s = {step_t!r}", f"# position_noise_std = {float(params['sensor.noise_std'])!r}",
              f"# config = {params.name}",
              "# columns: " + "; ".join(f"{h} [{un}] {what}" for h, _k, un, what in cols)]
    lines.append(",".join(h for h, *_ in cols))
    body = np.column_stack([np.asarray(sig[k], float) for _h, k, _u, _w in cols])
    if t.size == 0 or t[0] > 0:
        body = np.vstack([[init[k] for _h, k, _u, _w in cols], body])
    rows = [",".join("nan" if not np.isfinite(v) else f"{v:.9g}" for v in row) for row in body]
    return "\n".join(lines + rows) + "\n"


def run(args: argparse.Namespace) -> int:

    from ..plants import PlantParams
    from ..sim import simulate
    from ._common import load_config

    params = load_config(args.config, parse_overrides(args.overrides))   # any plant's set, or a fitted rig
    from ..params.labels import check_setpoint

    kw = {}
    if args.setpoint is not None:
        kw["setpoint"] = args.setpoint
    check_setpoint(params, args.setpoint, "--setpoint" if args.setpoint is not None else "scenario.setpoint")
    if "fitted_rig" in params.extra and args.setpoint is not None:   # a fitted rig: within its stroke
        from ..rigs.to_plant import check_rig_setpoint, rig_plant_mapping
        check_rig_setpoint(rig_plant_mapping(args.config), args.setpoint, "--setpoint")
    scn = None
    if getattr(args, "scenario", None):
        from ..sim.scenario import Scenario
        scn = Scenario.load(args.scenario)
    if isinstance(params, PlantParams):   # the compiled harness (pamtune.plants)
        from ..errors import ConfigError
        from ..plants import simulate as plant_simulate

        for flag, val in (("--backend", args.backend), ("--csv", args.csv)):
            if val is not None:
                raise ConfigError(flag, val, f"not used with plant {params.plant.name!r} (the classic thesis-table1/"
                                  "thesis-arm sets only)")
        res = plant_simulate(params, kp=args.kp, ki=args.ki, kd=args.kd, duration_s=args.duration, dt_s=args.dt,
                             method=args.method, inputs={"scenario.setpoint": args.setpoint} if kw else None,
                             scenario=scn)
    else:
        res = simulate(params, kp=args.kp, ki=args.ki, kd=args.kd, duration_s=args.duration, dt_s=args.dt,
                       method=args.method, backend=args.backend, scenario=scn, **kw)
    gains = {k: float(getattr(args, k) if getattr(args, k) is not None else params[f"controller.{k}"])
             for k in ("kp", "ki", "kd")}
    keys = ["iae", "itae", "ise", "direct", "rise_time", "t98", "overshoot_pct", "t_settle", "final_y",
            "max_pressure_pa"]
    metrics = {k: res.metrics[k] for k in keys}
    metrics["steady_state_error"] = res.metrics["setpoint"] - res.metrics["final_y"]
    info = res.step_info()
    if args.plot:
        res.plot(args.plot, title=f"{params.name}: kp={gains['kp']:g} ki={gains['ki']:g} kd={gains['kd']:g}")
    if args.csv:
        from pathlib import Path
        Path(args.csv).write_text(trajectory_csv(res, params, gains))
    if args.json:
        print_json({"config": params.name, "gains": gains, "status": res.status, "metrics": metrics,
                    "step_info": info, "plot": args.plot, "csv": args.csv})
        return 0
    unit = params.measurement_unit
    print(f"{params.name}: kp={gains['kp']:g} ki={gains['ki']:g} kd={gains['kd']:g}  status={res.status}")
    labels = {"iae": f"IAE [{unit} s]", "itae": f"ITAE [{unit} s^2]", "ise": f"ISE [{unit}^2 s]",
              "direct": "direct score (eq 6.15-6.18) [s]", "rise_time": "rise time 10-90 % [s]",
              "t98": "time to 98 % [s]", "overshoot_pct": "overshoot [%]", "t_settle": "settling time 2 % [s]",
              "steady_state_error": f"set-point - final output [{unit}]", "final_y": f"final output [{unit}]",
              "max_pressure_pa": "peak gauge pressure [Pa]"}
    for k, v in metrics.items():
        print(f"  {labels.get(k, k):34s} {v:.6g}")
    for k in ("RiseTime", "SettlingTime", "Overshoot", "SteadyStateValue"):
        if k in info:
            print(f"  step_info {k:24s} {info[k]:.6g}")
    for path in (args.plot, args.csv):
        if path:
            print(f"wrote {path}")
    return 0
