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
    .venv/bin/python benchmarks/bench_gpu.py --ptx 9.0     # no GPU: compile the kernels to PTX only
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


def ptx_report(cc: tuple[int, int], as_json: bool) -> int:
    """Compile each shipped set's GPU kernel to PTX (numba-cuda, no driver needed) and count what
    stays in local memory (``ld.local``/``st.local``) and the double divisions per kernel."""
    import re

    from numba import cuda
    from numba import types as T

    import numba.cuda.dispatcher as disp
    import pamtune.plants as pl
    from pamtune.sim import gpu

    class _Device:   # device functions ask the current device for its compute capability: there is none
        compute_capability = cc

    disp.get_current_device = lambda: _Device()
    gpu.check_available = lambda: None
    rows = []
    done = set()
    for name in pl.available_sets():
        p = pl.load(name)
        plant = pl.plant_of(p)
        scn = None
        if any("replay" in a for a in plant.function_args().values()):
            from pamtune.sim.scenario import Scenario
            scn = Scenario.replay_input([[0.0, 0.0], [1.0, 0.0]])
        c = gpu.compile_plant(plant, method=p["simulation.method"], switches={k: p[k] for k in plant.switches},
                              progress=False, scenario=None if scn is None else scn.kind)
        if c.path in done:
            continue
        done.add(c.path)
        f64 = T.float64
        sig = [f64[:, ::1], T.int64[::1], f64, T.uint64[::1], f64[:, ::1], f64[:, :, ::1], f64[:, ::1], f64[:, ::1]]
        if scn is not None:
            sig += [f64[::1]] * 5
        t0 = time.perf_counter()
        ptx, _ = cuda.compile_ptx(c.fn.py_func, tuple(sig), cc=cc)
        rows.append({"set": name, "plant": plant.name, "ptx_kib": len(ptx) / 1024, "compile_s": time.perf_counter() - t0,
                     "ld_local": ptx.count("ld.local"), "st_local": ptx.count("st.local"),
                     "div_f64": len(re.findall(r"div\.rn\.f64", ptx))})
    if as_json:
        print(json.dumps({"cc": cc, "kernels": rows}))
        return 0
    print(f"GPU kernels compiled to PTX for compute capability {cc[0]}.{cc[1]} (no GPU used)")
    print("| set | plant | PTX KiB | compile s | ld.local | st.local | div.rn.f64 |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['set']} | {r['plant']} | {r['ptx_kib']:.0f} | {r['compile_s']:.1f} | {r['ld_local']} | "
              f"{r['st_local']} | {r['div_f64']} |")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="10000,100000,1000000", help="batch sizes, comma-separated")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per instance")
    ap.add_argument("--cpu-max", type=int, default=100000, help="largest batch also timed on the CPU harness")
    ap.add_argument("--simulator", action="store_true", help="run a tiny batch on numba's CUDA simulator")
    ap.add_argument("--ptx", metavar="CC", default=None,
                    help="no GPU needed: compile every shipped set's kernel to PTX for compute capability CC "
                         "(e.g. 9.0; needs pamtune[gpu]: numba-cuda and the CUDA toolkit's NVVM) and report its size")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    if args.ptx:
        return ptx_report(tuple(int(x) for x in args.ptx.split(".")), args.json)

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
