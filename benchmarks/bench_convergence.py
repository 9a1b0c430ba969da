"""Step-size convergence of the simulator over the default scenario (issue 10 item 5).

The IAE of the thesis's Table 2 #1 and Table 3 #1, #3, #4 gains on ``thesis-table1``, computed by
Euler and RK4 at dt = 1e-4 ... 1e-5 s, against RK4 at ``--ref-dt`` (default 1e-6 s), with the
controller at a fixed 10 kHz (``controller.rate_hz = 10000``: the default scenario's controller,
which runs every 1e-4 s step, so that only the plant's step changes). The reference itself is
checked against RK4 at twice its step. Durations: the default 5 s scenario and the 1 s of the
earlier study; both PWM start phases (``pwm.start_phase``).

Usage::

    .venv/bin/python benchmarks/bench_convergence.py [--durations 5,1] [--phases on,off] [--json]

Prints one Markdown table per (duration, start phase): per method and step the IAE errors of a
single run and of the mean over ``--k`` micro-perturbed runs (set-point x (1 + j 1e-12)), and the
spread of the reference over those perturbations. A spread above the numerical errors means the
closed loop's limit cycle is chaotic: its IAE is then defined only to that spread, whatever the
step, and only the mean converges.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

import pamtune
from pamtune.sim import simulate_batch

GAINS = {"kp": [778.1981, 737.3473, 384.6905, 2049.9084], "ki": [33.0148, 371.0319, 264.2752, 147.7134],
         "kd": [16.2071, 16.3310, 2.1301, 19.9065]}  # thesis Table 2 #1, Table 3 #1, #3, #4
LABELS = ["T2#1", "T3#1", "T3#3", "T3#4"]
STEPS = (1e-4, 5e-5, 2e-5, 1e-5)


def study(duration_s: float, phase: str, ref_dt: float, k: int) -> dict:
    """IAE errors of each method and step against the RK4 reference, for single runs and for the
    mean over ``k`` micro-perturbed runs (set-point scaled by 1 + j 1e-12, j < k: far below any
    physical tolerance, but enough to expose a chaotic limit cycle)."""
    p = pamtune.load_params("thesis-table1", {"controller.rate_hz": 10000.0, "pwm.start_phase": phase})
    eps = 1.0 + 1e-12 * np.arange(k)
    g = {key: np.repeat(np.array(v), k) for key, v in GAINS.items()}
    sp = np.tile(p["scenario.setpoint"] * eps, len(LABELS))
    t0 = time.perf_counter()

    def run(method: str, dt: float) -> np.ndarray:
        iae = simulate_batch(p, duration_s=duration_s, method=method, dt_s=dt, setpoint=sp, **g).iae
        return iae.reshape(len(LABELS), k)

    ref = run("rk4", ref_dt)
    ref2 = run("rk4", 2 * ref_dt)
    ref_mean = ref.mean(axis=1)
    rows = []
    for method in ("euler", "rk4"):
        for dt in STEPS:
            iae = run(method, dt)
            err1 = 100 * (iae[:, 0] / ref[:, 0] - 1)
            errm = 100 * (iae.mean(axis=1) / ref_mean - 1)
            rows.append({"method": method, "dt_s": dt, "err_pct": err1.tolist(), "max_abs_err_pct": float(np.max(np.abs(err1))),
                         "mean_err_pct": errm.tolist(), "max_abs_mean_err_pct": float(np.max(np.abs(errm)))})
    spread = 100 * ref.std(axis=1, ddof=1) / ref_mean if k > 1 else np.zeros(len(LABELS))
    return {"duration_s": duration_s, "start_phase": phase, "ref_dt_s": ref_dt, "k": k, "ref_iae": ref[:, 0].tolist(),
            "ref_self_err_pct": (100 * (ref2[:, 0] / ref[:, 0] - 1)).tolist(),
            "ref_mean_self_err_pct": (100 * (ref2.mean(axis=1) / ref_mean - 1)).tolist(),
            "ref_spread_pct": spread.tolist(), "ref_mean_stderr_pct": (spread / np.sqrt(k)).tolist(),
            "rows": rows, "wall_s": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", default="5,1", help="comma-separated durations [s] (default 5,1)")
    ap.add_argument("--phases", default="on,off", help="PWM start phases (default on,off)")
    ap.add_argument("--ref-dt", type=float, default=1e-6, help="step of the RK4 reference [s] (default 1e-6)")
    ap.add_argument("--k", type=int, default=8, help="micro-perturbed runs per gain for the mean (default 8)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    res = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "load_avg": os.getloadavg()},
           "studies": [study(float(d), ph, a.ref_dt, a.k) for d in a.durations.split(",") for ph in a.phases.split(",")]}
    res["machine"]["load_avg_end"] = os.getloadavg()
    if a.json:
        print(json.dumps(res, indent=2))
        return 0
    for s in res["studies"]:
        print(f"\n### {s['duration_s']:g} s, pwm.start_phase = {s['start_phase']!r}, controller 10 kHz, "
              f"IAE error vs RK4 at {s['ref_dt_s']:g} s [%] ({', '.join(LABELS)})\n")
        print("reference IAE [m s]: " + ", ".join(f"{v:.5g}" for v in s["ref_iae"])
              + f"; RK4 at {2 * s['ref_dt_s']:g} s differs by " + ", ".join(f"{v:+.3f}" for v in s["ref_self_err_pct"])
              + " % (single run), " + ", ".join(f"{v:+.3f}" for v in s["ref_mean_self_err_pct"])
              + f" % (mean of {s['k']}); spread of the reference over {s['k']} set-points 1 + j 1e-12: "
              + ", ".join(f"{v:.3f}" for v in s["ref_spread_pct"]) + " % (std)\n")
        print("| method | dt [s] | single run: errors [%] | max abs [%] | mean of k: errors [%] | max abs [%] |")
        print("|---|---|---|---|---|---|")
        for r in s["rows"]:
            print(f"| {r['method']} | {r['dt_s']:g} | {', '.join(f'{e:+.2f}' for e in r['err_pct'])} | "
                  f"{r['max_abs_err_pct']:.2f} | {', '.join(f'{e:+.2f}' for e in r['mean_err_pct'])} | "
                  f"{r['max_abs_mean_err_pct']:.2f} |")
    print(f"\n(load average {res['machine']['load_avg'][0]:.1f} at start, {res['machine']['load_avg_end'][0]:.1f} at end)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
