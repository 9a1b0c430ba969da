"""Compile the shipped plants' harnesses ahead of time (``python -m pamtune.plants.precompile``).

Each configuration is compiled once per machine and cached on disk (see
:func:`pamtune.sim.harness.cache_dir`, ``$PAMTUNE_CACHE_DIR``); ``make demo`` and ``make test`` run
this after installing, so the first simulation of every shipped parameter set is a cache load
(about 0.5 s) instead of a compile (10-30 s each). What is compiled is the configuration each
shipped set runs by default (its ``simulation.method``, switches and controller options): the one
``pamtune simulate SET``, ``pamtune tune SET``, ``pamtune demo`` and ``pamtune.simulate_batch(SET)``
use. Sets sharing a configuration (``thesis-table1`` and ``thesis-arm``) compile once.

The configurations compile in parallel, one process per core (numba compiles on one thread), and
one line per configuration reports its time on stderr. A configuration already in the cache
costs a load (about 0.5 s), so running this again after an update compiles only what changed.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed


def _compile_set(name: str, method: str | None) -> tuple[str, str, float, bool]:
    """Compile (or load) set ``name``'s default harness (``method`` overrides the set's method).

    Returns
    -------
    (method, plant name, seconds, compiled) ; ``compiled`` is False for a cache load.
    """
    import pamtune.plants as pl
    from pamtune.sim import harness as H

    t0 = time.perf_counter()
    p = pl.load(name)
    plant = pl.plant_of(p)
    scn = None
    if any("replay" in a for a in plant.function_args().values()):
        # a plant driven by a replayed trace (prescribed-pressure): any trace compiles it
        from pamtune.sim.scenario import Scenario
        scn = Scenario.replay_input([[0.0, 0.0], [1.0, 0.0]])
    before = set(H._COMPILED)
    pl.simulate_batch(name, duration_s=0.001, method=method, scenario=scn)
    new = [H._COMPILED[k] for k in set(H._COMPILED) - before]
    compiled = any(not any(c.fn.stats.cache_hits.values()) for c in new)
    return method or str(p["simulation.method"]), plant.name, time.perf_counter() - t0, compiled


def config_key(name: str, method: str | None) -> tuple:
    """What a set's default harness is compiled for: plant, method, switches, controller options
    (the compile-time part of :func:`pamtune.plants.simulate_batch`)."""
    import pamtune.plants as pl

    p = pl.load(name)
    plant = pl.plant_of(p)
    sw = tuple(sorted((k, str(p[k])) for k in plant.switches))
    ctrl = tuple(str(p[k]) for k in ("controller.anti_windup", "controller.derivative", "controller.correction"))
    return plant.name, method or str(p["simulation.method"]), sw, ctrl


def _quiet() -> None:
    """Worker initialiser: the harness's own "compiling ..." notice is replaced by this module's
    per-configuration line (printed by the parent)."""
    sys.stderr = open(os.devnull, "w")  # noqa: SIM115 - lives as long as the worker process


def default_jobs() -> int:
    """Worker processes: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def main(argv: list[str] | None = None) -> int:
    """Compile the shipped sets' harnesses; one progress line per configuration on stderr."""
    import pamtune.plants as pl
    from pamtune.sim import harness as H

    ap = argparse.ArgumentParser(prog="python -m pamtune.plants.precompile", description=__doc__.split("\n\n")[0])
    ap.add_argument("sets", nargs="*", help="parameter sets to compile (default: every shipped set)")
    ap.add_argument("--rk4", action="store_true", help="also compile the RK4 variant of each set")
    ap.add_argument("--jobs", "-j", type=int, default=None,
                    help="parallel compile processes (default: the cores available)")
    args = ap.parse_args(argv)
    shipped = pl.available_sets()
    names = args.sets or list(shipped)
    unknown = [s for s in names if s not in shipped]
    if unknown:
        print(f"pamtune precompile: unknown set(s) {', '.join(unknown)}; shipped: {', '.join(shipped)}",
              file=sys.stderr)
        return 2
    todo: list[tuple[str, str | None]] = [(s, None) for s in names]
    if args.rk4:
        todo += [(s, "rk4") for s in names]
    # sets may share a configuration (thesis-arm and thesis-table1): compile each one once
    groups: dict[tuple, list[tuple[str, str | None]]] = {}
    for s, m in todo:
        groups.setdefault(config_key(s, m), []).append((s, m))
    batch = [g[0] for g in groups.values()]
    same = {g[0][0] + "/" + str(g[0][1]): [x for x, _ in g[1:]] for g in groups.values()}
    jobs = max(1, min(args.jobs or default_jobs(), len(batch)))
    print(f"pamtune: precompiling {len(batch)} configuration(s) of {len(names)} shipped set(s) into {H.cache_dir()} "
          f"on {jobs} process(es) (once per machine and version; a cached one loads in ~0.5 s) ...",
          file=sys.stderr, flush=True)
    t_all = time.perf_counter()
    k = 0
    failed = 0
    with ProcessPoolExecutor(max_workers=jobs, initializer=_quiet) as ex:
        futs = {ex.submit(_compile_set, s, m): (s, m) for s, m in batch}
        for f in as_completed(futs):
            k += 1
            name, m = futs[f]
            try:
                method, plant, secs, compiled = f.result()
            except Exception as exc:  # a broken set must not stop the others
                failed += 1
                print(f"pamtune: [{k}/{len(batch)}] {name}: FAILED ({type(exc).__name__}: {exc})",
                      file=sys.stderr, flush=True)
                continue
            what = "compiled" if compiled else "loaded from the cache"
            also = same[name + "/" + str(m)]
            also_s = f" (also {', '.join(also)})" if also else ""
            print(f"pamtune: [{k}/{len(batch)}] {name}{also_s} ({plant}, {method}) {what} in {secs:.1f} s",
                  file=sys.stderr, flush=True)
    print(f"pamtune: precompile done in {time.perf_counter() - t_all:.1f} s", file=sys.stderr, flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
