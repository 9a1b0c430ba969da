"""Table 1 system: the thesis's published gains and a kp sweep, in one batched call each.

Run: .venv/bin/python examples/table1/batch.py
"""
import numpy as np

import pamtune
from pamtune.study import THESIS_GAINS

p = pamtune.load_params("examples/table1/config.toml")
G = np.array([[g["kp"], g["ki"], g["kd"]] for g in THESIS_GAINS])
b = pamtune.simulate_batch(p, kp=G[:, 0], ki=G[:, 1], kd=G[:, 2])
for g, iae, direct in zip(THESIS_GAINS, b.iae, b.direct):
    print(f"Table {g['table']} test {g['test']}: IAE {iae:.4g} m s, direct {direct:.4g} s (thesis score {g['score']:.4g})")

sweep = pamtune.simulate_batch(p, kp=np.linspace(100, 3000, 1024), ki=33.0, kd=16.2, objective="iae")
best = int(np.argmin(sweep.cost))
print(f"best kp on the sweep: {sweep.inputs['kp'][best]:.1f} (IAE {sweep.cost[best]:.4g} m s)")
pamtune.simulate(p, kp=sweep.inputs["kp"][best], ki=33.0, kd=16.2).plot("table1_best_kp.png")
print("wrote table1_best_kp.png")
