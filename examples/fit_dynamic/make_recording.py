"""Generate examples/fit_dynamic/steps.csv: six closed-loop steps of a
"true" system whose valve and damping differ from config.toml, logged at 1 kHz with 20 um RMS
position noise (capacitive sensor) and 2 kPa RMS pressure noise, seed 1.

    .venv/bin/python examples/fit_dynamic/make_recording.py
    pamtune fit dynamic examples/fit_dynamic/steps.csv --config examples/fit_dynamic/config.toml \\
        --window 0.15 --out fitted.toml --plot fit.png
"""
from pathlib import Path

import pamtune
from pamtune.ident.dynamic import simulate_recording

HERE = Path(__file__).parent
TRUE = {"valve.sonic_conductance_m3_per_s_pa": 5e-9, "valve.critical_pressure_ratio": 0.3,
        "muscle.damping_n_s_per_m": 150.0}

if __name__ == "__main__":
    p = pamtune.load_params(HERE / "config.toml").replace(TRUE)
    # three up-steps from the vented muscle (10, 20, 30 mm) and three down-steps from rest at a
    # contraction (30 -> 10, 25 -> 5, 20 -> 0 mm): the down-steps exhaust in subsonic flow, which
    # is what identifies the critical pressure ratio b (see docs/identification.md)
    simulate_recording(p, setpoints=[0.01, 0.02, 0.03, 0.01, 0.005, 0.0], initial_ys=[None, None, None, 0.03, 0.025, 0.02],
                       step_time_s=0.05, duration_s=0.4, sample_rate_hz=1000,
                       noise_std=20e-6, pressure_noise_std=2e3, noise_in_loop=False, seed=1,
                       path=HERE / "steps.csv")
    print("true values:", TRUE)
