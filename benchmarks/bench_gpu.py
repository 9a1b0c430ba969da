"""Benchmark of the GPU backend (``backend="cuda"``, :mod:`pamtune.sim.gpu`) against the CPU harness.

On a machine with an NVIDIA GPU (and ``pip install 'pamtune[gpu]'``): the first launch (compiling
the kernel, or loading it from numba's cache), then instance-steps per second of the Table 1 loop
(5 s at dt = 1e-4, PID every step) on the GPU for growing batches, the CPU harness on all cores for
the same gains, and the largest metric difference between them (relative, finite metrics of
instances that ran to the end). Without a GPU it says so and exits 0 (``--simulator`` runs a tiny
batch on numba's CUDA simulator instead: a check that the kernel runs, not a speed figure).

Usage::

    .venv/bin/python benchmarks/bench_gpu.py [--sizes 10000,100000,1000000] [--duration 5] [--json]
    NUMBA_ENABLE_CUDASIM=1 .venv/bin/python benchmarks/bench_gpu.py --simulator
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def _gains(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"kp": rng.uniform(300, 3000, n), "ki": rng.uniform(0, 1000, n), "kd": rng.uniform(0, 20, n)}


def _max_rel(a, b) -> float:
    from pamtune.sim.kernel import OUT_FIELDS

    ok = a.data[:, OUT_FIELDS.index("status")] == 0
    x, y = a.data[ok], b.data[ok]
    fin = np.isfinite(x) & np.isfinite(y)
    if not fin.any():
        return 0.0
    return float(np.max(np.abs(x[fin] - y[fin]) / np.maximum(np.abs(x[fin]), 1e-12)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="10000,100000,1000000", help="batch sizes, comma-separated")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per instance")
    ap.add_argument("--cpu-max", type=int, default=100000, help="largest batch also timed on the CPU harness")
    ap.add_argument("--simulator", action="store_true", help="run a tiny batch on numba's CUDA simulator")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)

    import pamtune
    from pamtune.errors import ConfigError
    from pamtune.sim import gpu

    res: dict = {"backend": "cuda"}
    try:
        gpu.check_available()
    except ConfigError as e:
        res.update(skipped=True, reason=str(e))
        print(json.dumps(res) if args.json else f"bench_gpu: skipped: {e}")
        return 0
    if gpu.simulator_enabled() and not args.simulator:
        res.update(skipped=True, reason="NUMBA_ENABLE_CUDASIM is set: the simulator is no speed measure (use --simulator)")
        print(json.dumps(res) if args.json else f"bench_gpu: skipped: {res['reason']}")
        return 0
    from numba import cuda

    if gpu.simulator_enabled():
        sizes, duration = [4], 0.02
        res["device"] = "numba CUDA simulator"
    else:
        sizes, duration = [int(s) for s in args.sizes.split(",")], args.duration
        dev = cuda.get_current_device()
        res["device"] = dev.name.decode() if isinstance(dev.name, bytes) else str(dev.name)
    p = pamtune.sim.as_params("thesis-table1")
    dt = float(p["simulation.dt_s"])
    steps = round(duration / dt)
    t0 = time.perf_counter()
    pamtune.simulate_batch(p, backend="cuda", duration_s=10 * dt, **_gains(2))
    res["first_launch_s"] = time.perf_counter() - t0
    pamtune.simulate_batch(p, backend="harness", duration_s=10 * dt, **_gains(2))   # CPU: compile or load
    res["runs"] = []
    for n in sizes:
        g = _gains(n)
        t0 = time.perf_counter()
        b = pamtune.simulate_batch(p, backend="cuda", duration_s=duration, **g)
        tg = time.perf_counter() - t0
        row = {"n": n, "steps": steps, "gpu_s": tg, "gpu_inst_steps_per_s": n * steps / tg}
        if n <= args.cpu_max:
            t0 = time.perf_counter()
            a = pamtune.simulate_batch(p, backend="harness", duration_s=duration, **g)
            tc = time.perf_counter() - t0
            row.update(cpu_s=tc, cpu_inst_steps_per_s=n * steps / tc, cpu_cores=os.cpu_count(), speedup=tc / tg,
                       max_rel_diff=_max_rel(a, b))
        res["runs"].append(row)
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"GPU backend on {res['device']}: first launch (compile or cache load) {res['first_launch_s']:.1f} s; "
          f"Table 1 loop, {duration:g} s at dt {dt:g} s ({steps} steps)")
    print("| instances | GPU s | GPU M inst-steps/s | CPU harness s (all cores) | CPU M inst-steps/s | GPU/CPU | max rel diff |")
    print("|---|---|---|---|---|---|---|")
    for r in res["runs"]:
        cpu = (f"{r['cpu_s']:.2f} | {r['cpu_inst_steps_per_s'] / 1e6:.1f} | {r['speedup']:.1f}x | {r['max_rel_diff']:.1e}"
               if "cpu_s" in r else "- | - | - | -")
        print(f"| {r['n']} | {r['gpu_s']:.2f} | {r['gpu_inst_steps_per_s'] / 1e6:.1f} | {cpu} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
