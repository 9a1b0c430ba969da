"""Dynamic identification: parameters recovered from simulated noisy recordings vs the truth.

A "true" system (thesis Table 1 mass-spring, 1 kHz PID, with the valve and damping changed) is
simulated in closed loop; the recording gets Gaussian sensor noise (20 um RMS position, 2 kPa
RMS pressure unless a case says otherwise) and ``pamtune.ident.dynamic.fit_dynamic`` starts
from the configured (wrong) values. For each case and recording seed the table gives the
estimate's error in % of the truth, the fit's own ``stderr`` in % of the truth and ``|z| =
|error| / stderr``; the summary gives the worst error per parameter over the seeds.

    .venv/bin/python benchmarks/bench_fit_dynamic.py                 # Markdown
    .venv/bin/python benchmarks/bench_fit_dynamic.py --seeds 3 --json
"""
from __future__ import annotations

import argparse
import json
import time

import pamtune
from pamtune.ident.dynamic import fit_dynamic, parse_recording, simulate_recording

VALVE = {"valve.sonic_conductance_m3_per_s_pa": 5e-9, "valve.critical_pressure_ratio": 0.3,
         "muscle.damping_n_s_per_m": 150.0}
UP = dict(setpoints=[0.01, 0.02, 0.03])
UP_DOWN = dict(setpoints=[0.01, 0.02, 0.03, 0.01, 0.005, 0.0], initial_ys=[None, None, None, 0.03, 0.025, 0.02])

CASES = [
    # name, true values, recording design, recording options, fit options
    ("C, b, c: up+down steps, position+pressure", VALVE, UP_DOWN, {}, {}),
    ("C, b, c: up-steps only, position+pressure", VALVE, UP, {}, {}),
    ("C, b, c: up+down steps, position only", VALVE, UP_DOWN, {"pressure_noise_std": None}, {}),
    ("C, b, c: up+down, 100 um / 10 kPa noise", VALVE, UP_DOWN, {"noise_std": 100e-6, "pressure_noise_std": 1e4}, {}),
    # the controller sees the noisy sensor (as on a bench): kd = 16 s/m at 1 kHz turns 20 um of
    # noise into about +-0.3 of valve duty, so every recording is one realisation of a noisy loop;
    # the fit re-simulates 8 noise realisations per candidate (common random numbers) and fits
    # their mean reading
    ("C, b, c: up+down, 20 um noise in the loop (8 realisations)", VALVE, UP_DOWN, {"noise_in_loop": True},
     {"loop_noise_samples": 8}),
    ("C, b, c: up+down, 5 um noise in the loop (8 realisations)", VALVE, UP_DOWN,
     {"noise_in_loop": True, "noise_std": 5e-6}, {"loop_noise_samples": 8}),
    ("spring k, damping c: up-steps, position only", {"load.spring_n_per_m": 450.0, "muscle.damping_n_s_per_m": 150.0},
     dict(setpoints=[0.02, 0.03]), {"pressure_noise_std": None}, {}),
]


def run(seeds: int = 5) -> list[dict]:
    prior = pamtune.load_params("thesis-table1").replace({"controller.rate_hz": 1000.0})
    rows = []
    for name, true, design, rec_opts, fit_opts in CASES:
        opts = {"noise_std": 20e-6, "pressure_noise_std": 2e3, "noise_in_loop": False, **rec_opts}
        for seed in range(1, seeds + 1):
            txt = simulate_recording(prior.replace(true), step_time_s=0.05, duration_s=0.3, seed=seed,
                                     **design, **opts)
            t0 = time.perf_counter()
            f = fit_dynamic(parse_recording(txt), prior, list(true), seed=0, window_s=0.15, **fit_opts)
            wall = time.perf_counter() - t0
            rows.append({
                "case": name, "seed": seed, "wall_s": wall, "n_simulations": f.n_simulations,
                "reduced_chi2": f.reduced_chi2, "rms_pct_of_step": f.rms_pct["all"],
                "params": {k: {"true": v, "initial": f.initial[k], "estimate": f.estimates[k],
                               "error_pct": 100.0 * (f.estimates[k] / v - 1.0),
                               "stderr_pct": 100.0 * f.stderr[k] / v,
                               "stderr_iid_pct": 100.0 * f.stderr_iid[k] / v,
                               "z": abs(f.estimates[k] - v) / f.stderr[k] if f.stderr[k] > 0 else float("inf")}
                           for k, v in true.items()},
            })
    return rows


def _short(k: str) -> str:
    return {"valve.sonic_conductance_m3_per_s_pa": "C", "valve.critical_pressure_ratio": "b",
            "muscle.damping_n_s_per_m": "c", "load.spring_n_per_m": "k"}.get(k, k)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="recording seeds per case (default 5)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = run(args.seeds)
    if args.json:
        print(json.dumps({"rows": rows}, indent=2))
        return
    print("| case | seed | error % (stderr %, abs z) | reduced chi2 | sims | fit s |")
    print("|---|---:|---|---:|---:|---:|")
    for r in rows:
        cells = ", ".join(f"{_short(k)} {p['error_pct']:+.2f} ({p['stderr_pct']:.2f}, {p['z']:.1f})"
                          for k, p in r["params"].items())
        print(f"| {r['case']} | {r['seed']} | {cells} | {r['reduced_chi2']:.2f} | {r['n_simulations']} | "
              f"{r['wall_s']:.1f} |")
    print()
    print("| case | worst abs error % per parameter | worst abs z | within 5 % |")
    print("|---|---|---:|---|")
    for name, *_ in CASES:
        rs = [r for r in rows if r["case"] == name]
        keys = list(rs[0]["params"])
        worst = {k: max(abs(r["params"][k]["error_pct"]) for r in rs) for k in keys}
        z = max(r["params"][k]["z"] for r in rs for k in keys)
        ok = all(v < 5.0 for v in worst.values())
        print(f"| {name} | " + ", ".join(f"{_short(k)} {v:.2f}" for k, v in worst.items())
              + f" | {z:.2f} | {'yes' if ok else 'no'} |")


if __name__ == "__main__":
    main()
