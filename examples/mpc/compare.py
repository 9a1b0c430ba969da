"""MPPI (pamtune.control.mpc) against PID on shipped sets: IAE, overshoot, settling, valve switches,
compute per control step.

    python examples/mpc/compare.py                       # thesis-table1, regulator-dmsp10, antagonistic-pair
    python examples/mpc/compare.py --sets regulator-dmsp10 --samples 64 128 256 --json

For each set: the set's own PID gains and gains tuned by pamtune's default tuner
(``pamtune.plants.tune``, ``--tune-budget`` simulations of the same step), each simulated by
``pamtune.plants.simulate_batch`` over ``--duration``; MPPI with the options below run by
``run_mpc`` on the same step (same duration, the plant = the model = the set; full state feedback).
The MPC's compute per step is the CPU time of one thread (``time.thread_time``).
"""
from __future__ import annotations

import argparse
import json

import numpy as np

import pamtune.plants as pl
from pamtune.control.mpc import run_mpc

#: MPPI settings per set (chosen by hand on a few runs; docs/mpc.md)
SETTINGS = {"thesis-table1": dict(control_period_s=0.002, horizon_s=0.05, sigma=0.2),
            "regulator-dmsp10": dict(control_period_s=0.01, horizon_s=0.3, sigma=0.3),
            "antagonistic-pair": dict(control_period_s=0.01, horizon_s=0.3, sigma=0.3),
            "hysteretic-dmsp10": dict(control_period_s=0.01, horizon_s=0.3, sigma=0.3)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", nargs="+", default=["thesis-table1", "regulator-dmsp10", "antagonistic-pair"])
    ap.add_argument("--samples", nargs="+", type=int, default=[128], help="MPPI rollouts per step (several: a sweep)")
    ap.add_argument("--duration", type=float, default=1.0, help="run length [s] (default 1)")
    ap.add_argument("--tune-budget", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON document instead of the table")
    ap.add_argument("--plot", metavar="DIR", help="write mpc_<set>.png (MPPI, largest K, and tuned PID) into DIR")
    a = ap.parse_args(argv)
    rows = []
    for name in a.sets:
        p = pl.load(name)
        b = pl.simulate_batch(p, duration_s=a.duration, objective="iae", n=1)
        tuned = pl.tune(p, objective="iae", budget=a.tune_budget, seed=a.seed, duration_s=a.duration)
        g = {k: float(v) for k, v in tuned.recommended.items()}
        bt = pl.simulate_batch(p, duration_s=a.duration, objective="iae", n=1, **g)
        for label, res, gains in (("PID (set)", b, {k: float(p[f"controller.{k}"]) for k in ("kp", "ki", "kd")}),
                                  ("PID (tuned)", bt, g)):
            m = res.metrics
            rows.append({"set": name, "controller": label, "iae": float(m["iae"][0]),
                         "overshoot_pct": float(m["overshoot_pct"][0]), "t_settle": float(m["t_settle"][0]),
                         "gains": gains})
        last = None
        for K in a.samples:
            r = last = run_mpc(p, duration_s=a.duration, samples=K, seed=a.seed, **SETTINGS.get(name, {}))
            m = r.metrics
            rows.append({"set": name, "controller": f"MPPI K={K}", "iae": m["iae"], "overshoot_pct": m["overshoot_pct"],
                         "t_settle": m["t_settle"], "valve_switches_per_s": m["valve_switches_per_s"],
                         "step_ms": r.step_ms, "step_ms_p95": r.step_ms_p95, "fits_30hz": r.fits_30hz,
                         "instance_steps_per_step": r.instance_steps_per_step, "settings": r.settings})
        if a.plot and last is not None:
            from pathlib import Path

            import matplotlib.figure

            rec = pl.simulate(p, duration_s=a.duration, record=10, **g)
            fig = matplotlib.figure.Figure(figsize=(7, 5))
            a1, a2 = fig.subplots(2, 1, sharex=True)
            a1.plot(rec.signals["t"], rec.signals["y"], label=f"tuned PID (IAE {float(bt.cost[0]):.3g})")
            a1.plot(last.t, last.y, label=f"MPPI K={last.settings['samples']} (IAE {last.metrics['iae']:.3g})")
            a1.plot(last.t, last.setpoint, "k--", lw=0.8, label="set-point")
            a1.set_ylabel(f"output [{pl.plant_of(p).unit}]")
            a1.legend()
            a1.set_title(name)
            a2.plot(rec.signals["t"], rec.signals["u"], lw=0.6, label="PID u")
            a2.step(last.t - last.control_period_s, last.u, where="post", label="MPPI u")
            a2.set_ylabel("command u")
            a2.set_xlabel("t [s]")
            a2.legend()
            Path(a.plot).mkdir(parents=True, exist_ok=True)
            fig.savefig(Path(a.plot) / f"mpc_{name}.png", dpi=110)
    # PID valve switching from the stepper (the harness does not count it): the same loop, stepped
    from pamtune.sim.stepper import Stepper
    from pamtune.control.pid import pid_update_r, derivative_filter_coefficient

    for row in rows:
        if not row["controller"].startswith("PID"):
            continue
        st = Stepper(row["set"], n=1)
        g = row["gains"]
        o = st.reset()
        Ts = st.sample_s
        integ = d = ep = yp = 0.0
        for k in range(int(round(a.duration / st.control_period_s))):
            y, sp = float(o["y_measured"][0]), float(o["setpoint"][0])
            u, integ, d = pid_update_r(sp - y, sp - y, y, ep, yp, integ, d, Ts, 1.0 / Ts,
                                       derivative_filter_coefficient(float(st.field("controller.derivative_filter_s")[0]), Ts),
                                       g["kp"], g["ki"], g["kd"], float(st.field("controller.output_limit")[0]), True, False,
                                       k == 0, 0)
            ep, yp = sp - y, y
            o = st.step(u)
        row["valve_switches_per_s"] = float(st.metrics()["valve_switches_per_s"][0])
        row["iae_stepped"] = float(st.metrics()["iae"][0])
    if a.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'set':18s} {'controller':13s} {'IAE':>10s} {'OS %':>7s} {'settle s':>8s} {'sw/s':>7s} {'ms/step':>8s} {'p95':>7s}")
    for r in rows:
        print(f"{r['set']:18s} {r['controller']:13s} {r['iae']:10.4g} {r['overshoot_pct']:7.2f} {r['t_settle']:8.3f} "
              f"{r.get('valve_switches_per_s', np.nan):7.1f} {r.get('step_ms', np.nan):8.2f} {r.get('step_ms_p95', np.nan):7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
