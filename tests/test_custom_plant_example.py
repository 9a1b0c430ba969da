"""examples/custom_plant/: a plant defined outside the package runs on the same harness, batches,
metrics and tuning; its closed loop matches an independent ODE solution."""
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pamtune.plants as pl

EX = Path(__file__).resolve().parents[1] / "examples" / "custom_plant"


@pytest.fixture(scope="module")
def cylinder():
    sys.path.insert(0, str(EX))
    try:
        mod = runpy.run_path(str(EX / "cylinder.py"))
    finally:
        sys.path.remove(str(EX))
    plant = pl.register(mod["PLANT"])
    return plant, pl.load(EX / "cylinder.toml")


def test_custom_plant_closed_loop_matches_lsoda(cylinder):
    plant, p = cylinder
    kp, ki, T = 8.0, 40.0, 0.6
    r = pl.simulate(p, kp=kp, ki=ki, kd=0.0, duration_s=T, dt_s=1e-5, method="euler", record=100)
    assert r.status == "ok" and np.max(np.abs(r.signals["u"])) < 1.0   # the PID never saturates
    A = np.pi * p["cylinder.bore_m"] ** 2 / 4
    sp = p["scenario.setpoint"]

    def f(t, s):
        x, v, pr, I, iae = s
        e = sp - x
        u = min(max(kp * e + ki * I, 0.0), 1.0)   # the valve's own clip (part of the plant)
        force = pr * A - p["load.spring_n_per_m"] * x - p["load.damping_n_s_per_m"] * v
        return [v, force / p["load.mass_kg"], (u * p["cylinder.p_max_pa"] - pr) / p["cylinder.tau_s"], e, abs(e)]

    sol = solve_ivp(f, (0, T), [0, 0, 0, 0, 0], method="LSODA", rtol=1e-10, atol=1e-13, max_step=1e-4)
    assert r.metrics["iae"] == pytest.approx(sol.y[4, -1], rel=1e-3)
    assert r.metrics["final_y"] == pytest.approx(sol.y[0, -1], rel=1e-3)


def test_custom_plant_batches_and_tunes(cylinder):
    plant, p = cylinder
    m = np.array([0.5, 1.0, 2.0])
    b = pl.simulate_batch(p, inputs={"load.mass_kg": m}, objective="iae")
    for i in range(3):
        one = pl.simulate_batch(p, inputs={"load.mass_kg": m[i:i + 1]}, objective="iae")
        assert one.cost[0] == b.cost[i]
    assert b.t10[0] < b.t10[1] < b.t10[2]   # a heavier load rises more slowly
    res = pl.tune(p, objective="iae", optimizer="random", budget=32, batch=32, seed=0)
    lo, hi = np.array(pl.default_bounds(p)["kp"])
    assert lo <= res.recommended["kp"] <= hi


def test_example_script_runs_outside_the_package():
    """run.py, in a fresh process, with the plant only in examples/: batch, metrics and tuning."""
    import subprocess

    out = subprocess.run([sys.executable, str(EX / "run.py")], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "64 instances" in out.stdout and "tuned gains" in out.stdout
    assert not any(f.name.startswith("cylinder") for f in (Path(pl.__file__).parent).rglob("*"))


def test_registering_a_user_plant_first_keeps_the_shipped_plants():
    # a fresh interpreter that registers its own plant before asking for any shipped one
    code = ("import pamtune.plants as pl, pamtune.plants.protocol as pr\n"
            "import runpy, pathlib\n"
            "mod = runpy.run_path(str(pathlib.Path('examples/custom_plant/cylinder.py')))\n"
            "pl.register(mod['PLANT'])\n"
            "print(sorted(pl.available()))\n")
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, timeout=120)
    assert res.returncode == 0, res.stderr
    names = eval(res.stdout.strip().splitlines()[-1])
    assert "cylinder" in names and "pam-valves" in names and "antagonistic-pair" in names
