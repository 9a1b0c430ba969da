"""Generate examples/fit_dynamic/steps.csv: three closed-loop steps (10, 20, 30 mm) of a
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
    simulate_recording(p, setpoints=[0.01, 0.02, 0.03], step_time_s=0.05, duration_s=0.4, sample_rate_hz=1000,
                       noise_std=20e-6, pressure_noise_std=2e3, noise_in_loop=False, seed=1,
                       path=HERE / "steps.csv")
    print("true values:", TRUE)
