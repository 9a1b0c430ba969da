"""Compile the shipped plants' harnesses ahead of time (``python -m pamtune.plants.precompile``).

Each configuration is compiled once per machine and cached on disk (see
:func:`pamtune.sim.harness.cache_dir`); running this after installing (``make`` can) makes the first
simulation of every shipped parameter set a cache load (about 0.5 s) instead of a compile
(10-30 s each). Prints one progress line per configuration.
"""
from __future__ import annotations

import sys
import time


def main(argv: list[str] | None = None) -> int:
    import pamtune.plants as pl

    sets = pl.available_sets()
    methods = ("euler", "rk4") if argv and "--rk4" in argv else ("euler",)
    todo = [(s, m) for s in sets for m in methods]
    for k, (name, method) in enumerate(todo, 1):
        t0 = time.perf_counter()
        print(f"pamtune: [{k}/{len(todo)}] {name} ({pl.available_sets()[name]}, {method}) ...", end=" ",
              file=sys.stderr, flush=True)
        plant = pl.get(pl.available_sets()[name])
        needs_replay = any("replay" in a for a in plant.function_args().values())
        scn = None
        if needs_replay:   # a plant driven by a replayed trace (prescribed-pressure): any trace compiles it
            from ..sim.scenario import Scenario
            scn = Scenario.replay_input([[0.0, 0.0], [1.0, 0.0]])
        pl.simulate_batch(name, duration_s=0.001, method=method, scenario=scn)
        print(f"{time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
