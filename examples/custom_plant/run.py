"""Simulate, evaluate and tune the example plant of cylinder.py with pamtune's own functions.

    .venv/bin/python examples/custom_plant/run.py
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pamtune.plants as pl  # noqa: E402
from cylinder import PLANT  # noqa: E402

pl.register(PLANT)                                          # now `plant = "cylinder"` in TOML works
params = pl.load(Path(__file__).with_name("cylinder.toml"))

# a batch: any per-instance field may be an array (here the gains and the moving mass)
b = pl.simulate_batch(params, kp=np.linspace(5, 80, 64), ki=60.0, kd=0.2,
                      inputs={"load.mass_kg": np.linspace(0.5, 3.0, 64)}, objective="iae")
print(f"{len(b)} instances: IAE {np.nanmin(b.cost):.4g}..{np.nanmax(b.cost):.4g} m s, "
      f"t98 median {np.nanmedian(b.t98):.3f} s, status counts {np.bincount(b.status)}")

one = pl.simulate(params)                                   # one response with its trajectory
print(one, "peak force", round(one.metrics["max_force_n"], 1), "N")

res = pl.tune(params, objective="iae", optimizer="swoa", budget=128, seed=1)   # bounds from [tuning]
print("tuned gains", {k: round(v, 3) for k, v in res.recommended.items()})
