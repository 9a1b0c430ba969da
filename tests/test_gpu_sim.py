"""The GPU backend (``backend="cuda"``, :mod:`pamtune.sim.gpu`) against the CPU harness.

There is no GPU in CI: the kernel runs on numba's CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``, which
must be set before numba.cuda is first imported, hence a subprocess) on tiny batches, and its
metrics and recordings are compared with the compiled CPU harness's (the same generated code,
compiled by LLVM for the CPU) to 1e-9 relative. ``benchmarks/bench_gpu.py`` times it on a real GPU.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import pamtune.plants as pl
from pamtune.errors import ConfigError
from pamtune.sim import gpu
from pamtune.sim import harness as H

_SCRIPT = textwrap.dedent("""
    import json, numpy as np
    import pamtune, pamtune.plants as pl, pamtune.sim.kernel

    FY = pamtune.sim.kernel.OUT_FIELDS.index("final_y")
    ST = pamtune.sim.kernel.OUT_FIELDS.index("status")

    def rel(a, b, metrics=True):
        if metrics:   # final_y of an instance stopped early is its state when its block stopped
            a, b = a.copy(), b.copy()   # (the CPU harness's blocks run on while a neighbour is active)
            stopped = a[:, ST] != 0.0
            a[stopped, FY] = b[stopped, FY] = 0.0
        fa, fb = np.isfinite(a), np.isfinite(b)
        assert (fa == fb).all() and (np.isnan(a) == np.isnan(b)).all(), (a, b)
        d = np.abs(a[fa] - b[fa]) / np.maximum(np.abs(a[fa]), 1e-12)
        return float(d.max()) if d.size else 0.0

    res = {}
    # the thesis rig with a noisy, delayed, quantised sensor: PWM valves, delay line, noise stream
    g = dict(kp=np.array([400.0, 800.0, 2500.0]), ki=np.array([50.0, 100.0, 400.0]), kd=np.array([5.0, 16.0, 40.0]),
             duration_s=0.04, record=40, inputs={"sensor.noise_std": np.array([0.0, 2e-5, 5e-5])})
    over = {"sensor.delay_s": 3e-4, "sensor.quantisation": 1e-6}
    a = pl.simulate_batch(pl.load("thesis-table1", over), **g)
    b = pl.simulate_batch(pl.load("thesis-table1", over), backend="cuda", **g)
    res["table1"] = [rel(a.data, b.data), rel(a.trajectories, b.trajectories, False), a.status.tolist(), b.status.tolist(),
                     a.metrics["iae"].tolist()]
    # a regulator plant with command dead times (the command delay line), one instance stopped by a cap
    p = pl.load("regulator-dmsp10")
    kw = dict(kp=np.array([50.0, 150.0, 300.0]), ki=np.array([100.0, 500.0, 1000.0]), kd=0.0, duration_s=0.25,
              objective="iae", cap=np.array([np.inf, 2e-3, np.inf]), record=100)
    a = pl.simulate_batch(p, **kw)
    b = pl.simulate_batch(p, backend="cuda", **kw)
    # recorded up to each instance's end (after it, a stopped lane's record depends on its block)
    upto = a.trajectories[:, :, 0] <= a.metrics["t_end"][:, None] + 1e-12
    res["regulator"] = [rel(a.data, b.data), rel(a.trajectories[upto], b.trajectories[upto], False),
                        a.status.tolist(), b.status.tolist(), a.metrics["iae"].tolist()]
    # the classic API's cuda backend (the thesis rig through pamtune.simulate_batch)
    a = pamtune.simulate_batch("thesis-table1", kp=[600.0, 900.0], ki=80.0, kd=12.0, duration_s=0.03)
    b = pamtune.simulate_batch("thesis-table1", kp=[600.0, 900.0], ki=80.0, kd=12.0, duration_s=0.03, backend="cuda")
    res["classic"] = [rel(a.data, b.data), 0.0, a.status.tolist(), b.status.tolist(), a.iae.tolist()]
    print("RESULT " + json.dumps(res))
""")


@pytest.fixture(scope="module")
def simulated():
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1")
    env.pop("PAMTUNE_BACKEND", None)
    r = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


@pytest.mark.parametrize("case", ["table1", "regulator", "classic"])
def test_cuda_kernel_on_the_simulator_equals_the_cpu_harness(simulated, case):
    d_out, d_rec, st_cpu, st_gpu, iae = simulated[case]
    assert d_out <= 1e-9 and d_rec <= 1e-9
    assert st_cpu == st_gpu
    assert all(v > 0 for v in iae)   # the responses moved (a real comparison, not two zero arrays)
    if case == "regulator":
        assert st_cpu == [0, 2, 0]   # the capped instance stopped (status 2) on both


def test_kernel_source_for_every_plant_method_and_scenario_kind():
    """The GPU kernel is the harness's block function with its allocations replaced; every shipped
    plant, both integrators and every scenario kind must transform (no CPU allocation left)."""
    from pamtune.plants.protocol import ident

    kinds = [("step", "none"), ("staircase", "none"), ("table", "none"), ("step", "command")]
    for name in pl.available():
        plant = pl.get(name)
        replay = any("replay" in a for a in plant.function_args().values())
        sw = {ident(k): 0 for k in plant.switches}
        for method in ("euler", "rk4"):
            for kind in ([("step", "input")] if replay else kinds):
                g = H._Gen(plant, 1, method, sw, True, False, 0, kind)
                g.col = {nm: j for j, nm in enumerate(list(g.params) + [f"init_{s}" for s in (*plant.states, *plant.memory)])}
                src = gpu.kernel_source(g.source())
                assert "np." not in src and "cuda.local.array((NROWS, WIDTH), float64)" in src
                assert src.splitlines()[0].startswith("def run(P, opts, dt, seeds, out, rec, bufg, cbufg")
                compile(src, "<gpu kernel>", "exec")


def test_changed_harness_source_fails_loudly():
    with pytest.raises(RuntimeError, match="needs updating"):
        gpu.kernel_source("def run(P, opts, dt, seeds, out, rec):\n    pass\n")


def test_clear_error_without_a_gpu_or_the_simulator():
    from numba import cuda

    if gpu.simulator_enabled() or cuda.is_available():
        pytest.skip("a GPU (or the simulator) is present here")
    with pytest.raises(ConfigError, match="NVIDIA GPU") as e:
        pl.simulate_batch("thesis-table1", kp=np.array([1.0, 2.0]), duration_s=0.001, backend="cuda")
    assert "NUMBA_ENABLE_CUDASIM" in str(e.value) and "harness" in str(e.value)
    with pytest.raises(ConfigError, match="backend"):
        pl.simulate_batch("thesis-table1", duration_s=0.001, backend="opencl")
