"""Cores busy during a sweep (issue 12 items 3 and 5).

1. **In-process** (item 3): ``pamtune sweep thesis-table1 --grid kp=0:990:10,ki=0:990:10,kd=1``
   (10^4 points x 50 000 steps, default chunking) is run in a child process; the child's CPU
   seconds (user + system, from ``getrusage``) over its wall time is the number of cores it kept
   busy. The target is >= 1.9 of 2. On a shared machine other jobs take cores too, so the same
   ratio is also given *per available core*: CPU seconds / (wall x min(cores, cores not used by
   others)), and the load average before and after is printed: read the raw figure as a lower
   bound when the load is above the core count.
2. **LocalCluster** (item 5, ``--dask``): the same sweep on a subset grid through a Dask
   LocalCluster of 1 and of 2 single-threaded worker processes (``pamtune sweep --scheduler local
   --workers N``), wall time and speed-up; the workers start before the clock (their start-up is
   printed separately).

Usage::

    nice .venv/bin/python benchmarks/bench_sweep_cores.py                # about 1 min on 2 idle cores
    nice .venv/bin/python benchmarks/bench_sweep_cores.py --dask --json  # + LocalCluster 1 vs 2 workers
    PYTHONPATH=/path/to/other/src .venv/bin/python benchmarks/bench_sweep_cores.py   # another checkout

The CPU model and its SIMD flags are printed with the figures.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GRID = "kp=0:990:10,ki=0:990:10,kd=1"          # 100 x 100 = 10^4 points


def cpu_info() -> dict:
    """CPU model, core count and the SIMD flags that matter for the kernel."""
    model, flags = platform.processor() or "?", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
            elif line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
    except OSError:
        pass
    simd = [f for f in ("avx2", "fma", "avx512f", "avx512dq", "avx512vl") if f in flags]
    return {"model": model, "cores": os.cpu_count(), "simd": simd}


def _child_run(args: list[str]) -> dict:
    """Run ``pamtune ARGS`` as a child; its wall time and CPU seconds (user + system)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pamtune", *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"pamtune {' '.join(args)} failed:\n{r.stderr[-3000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    out = json.loads(r.stdout) if r.stdout.strip().startswith("{") else {}
    return {"wall_s": wall, "cpu_s": cpu, "cores_busy": cpu / wall, "load_before": [round(v, 2) for v in load0],
            "load_after": [round(v, 2) for v in os.getloadavg()], "summary": out}


_BURN = "import time\nt = time.process_time() + {s}\nx = 0\nwhile time.process_time() < t:\n    x += 1\n"


def burner(n: int, cpu_s: float = 5.0) -> dict:
    """The cores a perfectly parallel job (n processes each burning ``cpu_s`` CPU-seconds) gets right
    now: the most any job could keep busy under the current load."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", _BURN.format(s=cpu_s)]) for _ in range(n)]
    for pr in procs:
        pr.wait()
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"processes": n, "wall_s": wall, "cpu_s": cpu, "cores_busy": cpu / wall}


def in_process(grid: str, duration: float | None, workdir: Path) -> dict:
    extra = [] if duration is None else ["--duration", str(duration)]
    # warm the kernel cache for both block widths (a compile would count as single-core time)
    _child_run(["sweep", "thesis-table1", "--grid", "kp=0:1270:10,kd=1", "--out", str(workdir / "warm.zarr"),
                "--json", *extra])
    r = _child_run(["sweep", "thesis-table1", "--grid", grid, "--objective", "iae", "--out",
                    str(workdir / "cores.zarr"), "--json", *extra])
    n = os.cpu_count() or 1
    busy_others = max(0.0, min(r["load_before"][0], r["load_after"][0]) - 0.0)
    # slot utilisation: the share of the sweep's wall time its slots spent computing chunks (what the
    # chunking and scheduling control; on an idle machine cores busy ~ slots x this)
    try:
        import numpy as np
        import zarr
        secs = np.asarray(zarr.open_group(str(workdir / "cores.zarr"), mode="r")["chunks/seconds"][...])
        slots = r["summary"].get("workers") or n
        r["slots"] = slots
        r["slot_utilisation"] = float(np.nansum(secs)) / (r["summary"]["wall_s"] * slots)
    except Exception:
        r["slot_utilisation"] = None
    r["burner"] = burner(n)
    r["cores"] = n
    r["chunks"] = r["summary"].get("n_chunks")
    r["chunk_shape"] = r["summary"].get("chunk_shape")
    r["sims_per_s"] = r["summary"].get("sims_per_s")
    r["note"] = (f"load average {r['load_before'][0]} before, {r['load_after'][0]} after on {n} cores: "
                 + ("idle enough to read cores_busy as is" if busy_others < 0.5 * n else
                    "shared: cores_busy is a lower bound (other jobs held cores)"))
    return r


def dask_scaling(grid: str, duration: float | None, workdir: Path) -> dict:
    extra = [] if duration is None else ["--duration", str(duration)]
    out = {}
    for w in (1, 2):
        r = _child_run(["sweep", "thesis-table1", "--grid", grid, "--objective", "iae", "--scheduler", "local",
                        "--workers", str(w), "--out", str(workdir / f"dask{w}.zarr"), "--json", *extra])
        s = r["summary"]
        # from the first chunk handed out: the cluster's start-up and the workers' kernel load excluded
        out[w] = {"sweep_wall_s": s.get("wall_s") - s.get("setup_s", 0.0), "setup_s": s.get("setup_s"),
                  "process_wall_s": r["wall_s"], "cpu_s_client": r["cpu_s"],
                  "sims_per_s": s.get("simulations") / (s.get("wall_s") - s.get("setup_s", 0.0)),
                  "chunks": s.get("n_chunks"), "load_before": r["load_before"],
                  "load_after": r["load_after"]}
    if out[1]["sweep_wall_s"] and out[2]["sweep_wall_s"]:
        out["speedup_2_vs_1"] = out[1]["sweep_wall_s"] / out[2]["sweep_wall_s"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", default=GRID, help=f"grid of the in-process run (default {GRID}: 10^4 points)")
    ap.add_argument("--duration", type=float, help="simulated seconds per point (default: the set's 5 s)")
    ap.add_argument("--dask", action="store_true", help="also LocalCluster scaling, 1 vs 2 workers")
    ap.add_argument("--dask-grid", default="kp=0:990:15,ki=0:990:15,kd=1",
                    help="grid of the LocalCluster runs (default 67 x 67 = 4 489 points)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    import pamtune
    res = {"cpu": cpu_info(), "python": sys.version.split()[0], "pamtune": pamtune.__file__}
    with tempfile.TemporaryDirectory(prefix="pamtune-cores-") as d:
        res["in_process"] = in_process(args.grid, args.duration, Path(d))
        if args.dask:
            res["dask_local_cluster"] = dask_scaling(args.dask_grid, args.duration, Path(d))
    if args.json:
        print(json.dumps(res, indent=2, default=float))
        return 0
    c, r = res["cpu"], res["in_process"]
    print(f"CPU {c['model']}, {c['cores']} cores, SIMD {' '.join(c['simd']) or 'none'}")
    print(f"in-process sweep {args.grid}: {r['chunks']} chunks of {r['chunk_shape']}, wall {r['wall_s']:.1f} s, "
          f"CPU {r['cpu_s']:.1f} s -> {r['cores_busy']:.2f} cores busy ({r['sims_per_s']:.0f} sim/s); {r['note']}")
    if r.get("slot_utilisation") is not None:
        print(f"  slots computing chunks {100 * r['slot_utilisation']:.1f} % of the sweep's wall time "
              f"({r['slots']} slots: {r['slots'] * r['slot_utilisation']:.2f} cores on an idle machine)")
    b = r["burner"]
    print(f"  a perfectly parallel {b['processes']}-process CPU burner right after got {b['cores_busy']:.2f} cores "
          f"(the most this load leaves): the sweep reached {r['cores_busy'] / b['cores_busy']:.2f} of it")
    if "dask_local_cluster" in res:
        dc = res["dask_local_cluster"]
        for w in (1, 2):
            print(f"LocalCluster {w} worker(s), {args.dask_grid}: chunks {dc[w]['sweep_wall_s']:.1f} s "
                  f"({dc[w]['sims_per_s']:.0f} sim/s, {dc[w]['chunks']} chunks; cluster start and kernel load "
                  f"{dc[w]['setup_s']:.1f} s; whole process {dc[w]['process_wall_s']:.1f} s), "
                  f"load {dc[w]['load_before'][0]} -> {dc[w]['load_after'][0]}")
        if "speedup_2_vs_1" in dc:
            print(f"speed-up 2 vs 1 workers: {dc['speedup_2_vs_1']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
