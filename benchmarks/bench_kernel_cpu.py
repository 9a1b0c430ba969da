"""Kernel throughput per CPU-second on one thread: the Table 1 loop (PID every step), 1 024
instances x 20 000 steps (2 s at dt = 1e-4 s), best of 4 by ``time.process_time``. CPU time is
less sensitive than wall time to other jobs on a shared machine, so two kernel versions can be
compared by interleaved runs (e.g. with ``PYTHONPATH`` pointing at another checkout's ``src`` and
its own ``NUMBA_CACHE_DIR``).

Usage::

    .venv/bin/python benchmarks/bench_kernel_cpu.py
"""
from __future__ import annotations

import os
import time

import numpy as np

import pamtune


def main() -> None:
    rng = np.random.default_rng(5)
    n, steps = 1024, 20000
    kp, ki, kd = rng.uniform(300, 1500, n), rng.uniform(0, 400, n), rng.uniform(2, 20, n)
    p = pamtune.load_params("thesis-table1")
    pamtune.simulate_batch(p, kp=kp, ki=ki, kd=kd, duration_s=0.01, threads=1)  # compile / load
    best = float("inf")
    for _ in range(4):
        c = time.process_time()
        pamtune.simulate_batch(p, kp=kp, ki=ki, kd=kd, duration_s=steps * p["simulation.dt_s"], threads=1)
        best = min(best, time.process_time() - c)
    print(f"{n * steps / best / 1e6:.1f} M inst-steps per CPU-second (1 thread, {n} x {steps} steps, best of 4; "
          f"load {os.getloadavg()[0]:.1f}; pamtune from {os.path.dirname(pamtune.__file__)})")


if __name__ == "__main__":
    main()
