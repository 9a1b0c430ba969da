"""Benchmark of brute-force sweeps: the thesis's 1000 x 1000 map at Kd = 1 (fig. 41).

The target (issue 4): the full map, kp = 0:1000:1 x ki = 0:1000:1 at kd = 1 (1 002 001
simulations x 50 000 steps of the thesis-table1 scenario, 5 s at dt = 1e-4 s), in under 5 minutes
on a 2-core machine, with the time for 1 and 2 workers in-process and through a Dask
LocalCluster, the scheduling overhead per chunk, and a resumed sweep recomputing no finished chunk.

What it does (all through :func:`pamtune.sweep.run_sweep`, the code ``pamtune sweep`` runs):

1. **Per-chunk overhead**: a sweep of many chunks of near-zero work (``--overhead-duration``, default
   1 ms of simulated time = 10 steps): wall time per chunk, in-process and through the cluster.
   These runs also warm the Dask workers (imports, numba cache load).
2. **Throughput** on a strided subset of the full map, kp = 0:1000:S x ki = 0:1000:S (S =
   ``--stride``, default 5: 201 x 201 = 40 401 points spread over the whole map, so slow and fast
   regions are in it in proportion), full 5 s scenario: in-process with 1 and 2 numba threads, and
   through a Dask LocalCluster (processes) of 1 and 2 single-threaded workers. Each gives
   simulations per second and, **extrapolated**, the time of the full 1 002 001-point map
   (points / rate; plus the per-chunk overhead times the full map's chunk count).
3. **Resume**: a ``pamtune sweep`` process is killed with SIGKILL part-way and the same command
   re-run; the store's per-chunk counters show how many chunks each run computed and whether any
   finished chunk was computed twice.
4. ``--full``: run the full map once (2 threads in-process) and report the measured time.

Figures are lower bounds on speed when the machine is shared (the load average is printed with
each one).

Usage::

    nice .venv/bin/python benchmarks/bench_sweep.py                      # about 3-4 min on 2 cores
    nice .venv/bin/python benchmarks/bench_sweep.py --stride 7 --json    # 143 x 143 subset
    nice .venv/bin/python benchmarks/bench_sweep.py --full --skip-dask   # + the measured full map
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

FULL_GRID = "kp=0:1000:1,ki=0:1000:1,kd=1"
FULL_POINTS = 1001 * 1001


def _load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def _sweep(params, grid, out, *, chunk=None, threads=None, scheduler=None, workers=None, max_chunks=None, cap=None):
    from pamtune.sweep import SweepSettings, parse_grid, run_sweep
    s = SweepSettings(parse_grid(grid, force=True), objective="iae", chunk=chunk, threads=threads,
                      scheduler=scheduler, workers=workers, cap=cap)
    return run_sweep(params, s, str(out), progress=False, max_chunks=max_chunks)


def _cpu(scheduler: str | None) -> float:
    """CPU seconds used so far by this process (all its threads) or by the cluster's workers."""
    if scheduler is None:
        return time.process_time()
    from distributed import Client
    with Client(scheduler) as c:
        return float(sum(c.run(time.process_time).values()))


def overhead(params, tmp: Path, scheduler: str | None, n_chunks: int, duration_s: float) -> dict:
    """Wall time per chunk of chunks with (almost) no simulation work: 64 points x 10 steps."""
    p = params.replace({"scenario.duration_s": duration_s})
    grid = f"kp=0:{64 * n_chunks - 1}:1,kd=1"
    tag = "dask" if scheduler else "inproc"
    load0 = _load()
    s = _sweep(p, grid, tmp / f"ovh-{tag}-{time.time_ns()}.zarr", chunk=64, scheduler=scheduler)
    return {"mode": s.mode, "chunks": s.chunks_computed, "wall_s": s.wall_s,
            "wall_per_chunk_ms": 1e3 * s.wall_s / s.chunks_computed,
            "compute_per_chunk_ms": 1e3 * s.compute_s / s.chunks_computed,
            "overhead_per_chunk_ms": 1e3 * (s.wall_s - s.compute_s / max(1, s.workers if s.mode == "dask" else 1))
            / s.chunks_computed, "load_before": load0, "load_after": _load()}


def throughput(params, tmp: Path, stride: int, chunk: int, *, threads=None, scheduler=None, label="",
               cap=None) -> dict:
    from pamtune.sweep import open_map
    grid = f"kp=0:1000:{stride},ki=0:1000:{stride},kd=1"
    load0 = _load()
    out = tmp / f"tp-{time.time_ns()}.zarr"
    cpu0 = _cpu(scheduler)
    s = _sweep(params, grid, out, chunk=chunk, threads=threads, scheduler=scheduler, cap=cap)
    cpu_s = _cpu(scheduler) - cpu0
    rate = s.simulations / s.wall_s
    n_steps = int(round(params["scenario.duration_s"] / params["simulation.dt_s"]))
    return {"label": label, "mode": s.mode, "points": s.simulations, "chunks": s.chunks_computed,
            "chunk_points": chunk, "wall_s": s.wall_s, "sims_per_s": rate,
            "instance_steps_per_s": rate * n_steps, "overhead_per_chunk_s": s.overhead_per_chunk_s,
            "cpu_s": cpu_s, "sims_per_cpu_s": s.simulations / cpu_s, "slots": int(threads or s.workers or 1),
            "optimum": s.optimum, "load_before": load0, "load_after": _load(), "cap": cap,
            "capped_fraction": float(open_map(out).capped.mean()), "values": open_map(out).values}


def resume_check(tmp: Path, duration_s: float) -> dict:
    """SIGKILL a ``pamtune sweep`` process mid-run, re-run the same command, read the counters."""
    import zarr
    out = tmp / "resume.zarr"
    cmd = [sys.executable, "-m", "pamtune", "sweep", "thesis-table1", "--grid", "kp=0:1000:10,ki=0:1000:25,kd=1",
           "--duration", str(duration_s), "--chunk", "123", "--out", str(out), "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    n_total = None
    while time.monotonic() - t0 < 300:
        try:
            d = np.asarray(zarr.open_group(str(out), mode="r")["chunks/done"][...])
            n_total = d.size
            if d.sum() >= d.size // 3:
                break
        except Exception:
            pass
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    killed = proc.poll() is None
    if killed:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    root = zarr.open_group(str(out), mode="r")
    done0 = np.asarray(root["chunks/done"][...]).astype(bool)
    t_done0 = np.asarray(root["chunks/computed_at"][...])
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"resume failed: {r.stderr}")
    summ = json.loads(r.stdout)
    root = zarr.open_group(str(out), mode="r")
    count = np.asarray(root["chunks/count"][...])
    t1 = np.asarray(root["chunks/computed_at"][...])
    return {"chunks": int(n_total or done0.size), "killed": killed, "done_at_kill": int(done0.sum()),
            "computed_on_resume": summ["chunks_computed"], "all_done": bool(np.asarray(root["chunks/done"][...]).all()),
            "finished_chunks_recomputed": int(np.sum(count[done0] != 1) + np.sum(t1[done0] != t_done0[done0])),
            "max_count": int(count.max())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stride", type=int, default=5, help="subset stride on both axes (default 5: 201 x 201)")
    ap.add_argument("--chunk", type=int, default=1024, help="grid points per chunk of the subset (default 1024)")
    ap.add_argument("--overhead-chunks", type=int, default=100, help="chunks of the overhead run (default 100)")
    ap.add_argument("--overhead-duration", type=float, default=0.001, help="scenario length of the overhead run [s]")
    ap.add_argument("--skip-dask", action="store_true", help="no LocalCluster runs")
    ap.add_argument("--skip-inproc", action="store_true", help="no in-process throughput runs (and no capped run)")
    ap.add_argument("--skip-1", action="store_true", help="no single-worker runs")
    ap.add_argument("--skip-resume", action="store_true", help="no kill/resume run")
    ap.add_argument("--cap-factor", type=float, default=3.0,
                    help="also run the subset (2 threads) with the IAE capped at this factor x the subset's optimum "
                         "(exact below the cap, lower bounds above); 0: skip (default 3)")
    ap.add_argument("--full", action="store_true", help="also run the full 1001 x 1001 map (2 threads, in-process)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)

    import pamtune
    from pamtune.sweep import default_chunk, parse_grid
    params = pamtune.load_params("thesis-table1")
    n_steps = int(round(params["scenario.duration_s"] / params["simulation.dt_s"]))
    full_grid = parse_grid(FULL_GRID)
    full_chunk = default_chunk(params, full_grid, 2)
    full_chunks = int(np.prod(full_grid.chunk_grid(full_grid.chunk_shape(full_chunk))))
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).parent, timeout=10).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    res: dict = {"machine": {"cpus": os.cpu_count(), "load_at_start": _load()},
                 "pamtune": {"version": pamtune.__version__, "commit": commit},
                 "scenario": {"config": "thesis-table1", "duration_s": params["scenario.duration_s"],
                              "dt_s": params["simulation.dt_s"], "steps": n_steps, "objective": "iae", "kd": 1.0},
                 "full_map": {"points": FULL_POINTS, "default_chunk_points": full_chunk, "chunks": full_chunks},
                 "overhead": [], "throughput": []}
    say = (lambda *a: None) if args.json else (lambda *a: print(*a, flush=True))
    # warm the numba kernel of this process
    pamtune.simulate_batch(params.replace({"scenario.duration_s": 0.01}), objective="iae", kp=np.full(64, 100.0))

    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as td:
        tmp = Path(td)
        res["overhead"].append(overhead(params, tmp, None, args.overhead_chunks, args.overhead_duration))
        say("overhead in-process:", res["overhead"][-1])
        configs = []
        if args.skip_inproc:
            pass
        elif not args.skip_1:
            configs.append(("in-process, 1 thread", {"threads": 1}))
        if not args.skip_inproc:
            configs.append(("in-process, 2 threads", {"threads": 2}))
        for label, kw in configs:
            res["throughput"].append(throughput(params, tmp, args.stride, args.chunk, label=label, **kw))
            say(label, {k: v for k, v in res["throughput"][-1].items() if k != "values"})
        exact = res["throughput"][-1] if res["throughput"] else None
        if args.cap_factor > 0 and exact is not None:
            cap = args.cap_factor * exact["optimum"]["cost"]
            label = f"in-process, 2 threads, cap {args.cap_factor:g} x optimum"
            t = throughput(params, tmp, args.stride, args.chunk, label=label, threads=2, cap=cap)
            below = exact["values"] < cap
            t["exact_below_cap"] = bool(np.array_equal(t["values"][below], exact["values"][below]))
            t["same_optimum"] = t["optimum"] == exact["optimum"]
            res["throughput"].append(t)
            say(label, {k: v for k, v in t.items() if k != "values"})
        if not args.skip_dask:
            from distributed import LocalCluster
            for nw in ((1, 2) if not args.skip_1 else (2,)):
                t0 = time.perf_counter()
                with LocalCluster(n_workers=nw, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cl:
                    start_s = time.perf_counter() - t0
                    o = overhead(params, tmp, cl.scheduler_address, args.overhead_chunks, args.overhead_duration)
                    o.update({"workers": nw, "cluster_start_s": start_s})
                    res["overhead"].append(o)
                    say(f"overhead dask {nw} worker(s):", o)
                    label = f"Dask LocalCluster, {nw} worker process{'es' if nw > 1 else ''}"
                    t = throughput(params, tmp, args.stride, args.chunk, scheduler=cl.scheduler_address, label=label)
                    t["cluster_start_s"] = start_s
                    res["throughput"].append(t)
                    say(label, {k: v for k, v in t.items() if k != "values"})
        if not args.skip_resume:
            res["resume"] = resume_check(tmp, 0.5)
            say("resume:", res["resume"])
        if args.full:
            load0 = _load()
            s = _sweep(params, FULL_GRID, tmp / "full.zarr", threads=2)
            res["full_measured"] = {"wall_s": s.wall_s, "chunks": s.chunks_computed, "chunk_shape": s.chunk_shape,
                                    "sims_per_s": s.sims_per_s, "optimum": s.optimum, "load_before": load0,
                                    "load_after": _load()}
            say("full map measured:", res["full_measured"])
    ovh = {o["mode"] + (f"-{o.get('workers')}" if o["mode"] == "dask" else ""): o["overhead_per_chunk_ms"]
           for o in res["overhead"]}
    for t in res["throughput"]:
        key = "in-process" if t["mode"] == "in-process" else f"dask-{'2' if '2 worker' in t['label'] else '1'}"
        t["overhead_used_ms"] = ovh.get(key, 0.0)
        extra = ovh.get(key, 0.0) * 1e-3 * full_chunks
        t["full_map_extrapolated_s"] = FULL_POINTS / t["sims_per_s"] + max(0.0, extra)
        # the same process with its cores to itself: CPU seconds per simulation / slots
        t["full_map_extrapolated_cpu_s"] = FULL_POINTS / t["sims_per_cpu_s"] / t["slots"] + max(0.0, extra)
    res["machine"]["load_at_end"] = _load()
    for t in res["throughput"]:
        t.pop("values", None)
    if args.json:
        print(json.dumps(res, indent=2, default=float))
        return 0
    print()
    print(f"thesis fig. 41 map: {FULL_POINTS} simulations x {n_steps} steps; subset kp, ki = 0:1000:{args.stride} "
          f"(machine: {os.cpu_count()} CPUs, shared; load averages shown; pamtune {res['pamtune']})")
    print("full map EXTRAPOLATED from the subset: 'wall' = at the measured rate and load; 'cpu' = from the CPU "
          "seconds per simulation, as if the slots (threads/workers) had their cores to themselves")
    print(f"{'configuration':44s} {'sim/s':>7s} {'sim/cpu-s':>9s} {'subset wall':>11s} {'full, wall':>11s} "
          f"{'full, cpu':>10s}  load")
    for t in res["throughput"]:
        print(f"{t['label']:44s} {t['sims_per_s']:7.0f} {t['sims_per_cpu_s']:9.0f} {t['wall_s']:10.1f}s "
              f"{t['full_map_extrapolated_s'] / 60:7.1f} min {t['full_map_extrapolated_cpu_s'] / 60:6.1f} min  "
              f"{t['load_before'][0]}->{t['load_after'][0]}")
        if t.get("cap") is not None:
            print(f"    cap = {t['cap']:.4g}: {100 * t['capped_fraction']:.1f} % of points capped (lower bounds); "
                  f"exact below the cap: {t['exact_below_cap']}; same grid optimum: {t['same_optimum']}")
    for o in res["overhead"]:
        print(f"per-chunk overhead {o['mode']}{' ' + str(o.get('workers')) + ' worker(s)' if 'workers' in o else ''}: "
              f"{o['overhead_per_chunk_ms']:.1f} ms/chunk over {o['chunks']} chunks"
              + (f" (cluster start {o['cluster_start_s']:.1f} s)" if "cluster_start_s" in o else ""))
    if "resume" in res:
        r = res["resume"]
        print(f"resume: {r['chunks']} chunks, {r['done_at_kill']} done when SIGKILLed, {r['computed_on_resume']} "
              f"computed on resume, finished chunks recomputed: {r['finished_chunks_recomputed']}")
    if "full_measured" in res:
        f = res["full_measured"]
        print(f"full map MEASURED: {f['wall_s']:.0f} s ({f['wall_s'] / 60:.1f} min), {f['sims_per_s']:.0f} sim/s, "
              f"load {f['load_before'][0]}->{f['load_after'][0]}; optimum {f['optimum']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
