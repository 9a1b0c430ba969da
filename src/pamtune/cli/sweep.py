"""``pamtune sweep``: brute-force map of an objective over a grid of gains (thesis fig. 41)."""
from __future__ import annotations

import argparse
import os
import sys

from ._common import add_json_flag, print_json


def register(subparsers) -> None:
    """Add the ``sweep`` sub-command."""
    p = subparsers.add_parser(
        "sweep", help="brute-force objective map over a grid (Zarr store, resumable, Dask-ready)",
        description="Evaluate every point of a grid of per-instance inputs with the batched simulator, in chunks, "
                    "into a resumable chunked Zarr store. Re-running the same command on the same --out computes "
                    "only the missing chunks.",
        epilog="example: pamtune sweep thesis-table1 --grid kp=0:1000:1,ki=0:1000:1,kd=1 --objective iae "
               "--out map.zarr")
    p.add_argument("config", nargs="?", help="parameter-set name or TOML config (its [sweep] table gives defaults); "
                                             "not needed with --repair")
    p.add_argument("--grid", help="name=lo:hi:step | name=v | name=v1;v2;... items separated by commas; names: "
                                  "kp, ki, kd, setpoint, supply, initial_y or section.name of a per-instance field")
    p.add_argument("--objective", help="objective name (default iae)")
    p.add_argument("--out", required=True, help="Zarr store directory (created, or resumed if it holds this sweep)")
    p.add_argument("--scheduler", help="Dask scheduler address tcp://HOST:PORT, or 'local' for a LocalCluster of "
                                       "--workers processes (default: in-process on all local cores)")
    p.add_argument("--chunk", type=int, help="grid points per chunk (default: from the grid's shape and the cores or "
                                            "--workers, at most about 2e8 instance-steps)")
    p.add_argument("--workers", type=int, help="in-process: cores, one chunk each at a time (default: all); with "
                                               "--scheduler local: worker processes; with a scheduler address or "
                                               "[sweep.cluster]: the workers the default chunking plans for")
    p.add_argument("--metrics", help="secondary metrics to store, e.g. iae,t98,overshoot")
    p.add_argument("--cap", type=float, help="early-stop an instance once its integral objective exceeds CAP: faster, "
                                             "but values above CAP are lower bounds (status 2); off by default")
    p.add_argument("--seed", type=int, help="sensor-noise seed")
    p.add_argument("--robust", action="store_true", help="robust objective: reduce each point over the Monte Carlo "
                                                         "plant samples of the config's [robust] table (extra batch "
                                                         "instances; mean, max = worst case, or qNN)")
    p.add_argument("--backend", choices=["harness", "numba", "reference", "cuda"],
                   help="simulator backend (default $PAMTUNE_BACKEND or harness; cuda: an NVIDIA GPU, pamtune[gpu], "
                        "with large --chunk)")
    p.add_argument("--duration", type=float, help="override scenario.duration_s [s]")
    p.add_argument("--force", action="store_true", help="allow grids above the size limit")
    p.add_argument("--overwrite", action="store_true", help="replace a store holding a different sweep")
    p.add_argument("--max-chunks", type=int, help="compute at most this many chunks, then stop (resumable)")
    p.add_argument("--repair", action="store_true",
                   help="resume the sweep recorded in the --out store itself (no CONFIG or --grid needed): chunks "
                        "whose files are missing, unreadable or altered (checked against the CRC-32 stored with "
                        "each chunk) are recomputed, and unfinished ones computed. Any resume verifies the store too")
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the sweep; print a summary (or JSON)."""
    from ..errors import ConfigError
    from ..params import load_params
    from ..sweep.core import run_sweep, settings_from_params, settings_from_store
    threads = None
    workers = args.workers
    if args.workers is not None and not args.scheduler:
        threads, workers = args.workers, None
    if args.config is None and args.repair:
        clash = [f"--{k}" for k in ("grid", "objective", "metrics", "cap", "seed", "duration", "chunk")
                 if getattr(args, k) is not None] + (["--robust"] if args.robust else []) + \
            (["--overwrite"] if args.overwrite else [])
        if clash:
            raise ConfigError(clash[0], getattr(args, clash[0][2:], True),
                              "nothing that changes the sweep with --repair and no CONFIG (the store records it)")
        params, s = settings_from_store(args.out)
        s.scheduler, s.workers = args.scheduler, workers
        s.threads = threads if threads is not None else s.threads
        if args.backend:
            s.backend = args.backend
    else:
        if args.config is None:
            raise ConfigError("config", None, "a parameter-set name or TOML config (or --repair --out STORE to "
                                              "resume the sweep a store records)")
        params = load_params(args.config)
        if args.duration is not None:
            params = params.replace({"scenario.duration_s": args.duration})
        s = settings_from_params(params, grid=args.grid, objective=args.objective, metrics=args.metrics,
                                 cap=args.cap, chunk=args.chunk, scheduler=args.scheduler, workers=workers,
                                 threads=threads, backend=args.backend, seed=args.seed, force=args.force,
                                 robust=True if args.robust else None)
    # a bar on a terminal; lines on stderr every 30 s otherwise (a log, a batch job); nothing with --json
    progress: bool | str = "bar" if (not args.json and sys.stderr.isatty() or os.environ.get("PAMTUNE_PROGRESS")) \
        else (False if args.json else "log")
    summ = run_sweep(params, s, args.out, overwrite=args.overwrite, progress=progress, max_chunks=args.max_chunks)
    d = summ.to_dict()
    d["load_average"] = list(os.getloadavg())
    if args.json:
        print_json(d)
    else:
        opt = summ.optimum
        print(f"{summ.out}: grid {'x'.join(map(str, summ.shape))} ({', '.join(s.grid.names)}), "
              f"chunks {summ.chunk_shape} -> {summ.chunks_before + summ.chunks_computed}/{summ.n_chunks} done "
              f"({summ.chunks_computed} computed now{', resumed' if summ.resumed else ''}"
              f"{f', {len(summ.repaired)} damaged recomputed' if summ.repaired else ''})")
        print(f"{summ.simulations} simulations in {summ.wall_s:.1f} s ({summ.sims_per_s:.1f} sim/s, {summ.mode})")
        if opt:
            print("grid optimum: " + ", ".join(f"{k}={v:g}" for k, v in opt.items() if k not in ("index",)))
    return 0
