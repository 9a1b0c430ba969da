"""Brute-force sweeps, objective maps, gain scheduling and robust objectives (thesis 6.8.1.2).

Sweeps evaluate every point of a grid of per-instance inputs with the batched simulator, chunk by
chunk, in-process or on a Dask cluster, into a resumable Zarr store::

    import pamtune
    from pamtune.sweep import parse_grid, run_sweep, SweepSettings, open_map
    p = pamtune.load_params("thesis-table1")
    s = SweepSettings(parse_grid("kp=0:1000:10,ki=0:1000:10,kd=1"), objective="iae")
    run_sweep(p, s, "map.zarr")
    open_map("map.zarr").plot("map.png", log=True)

or in memory: ``pamtune.sweep.coarse_map(p, kp="0:1000:50", ki="0:1000:50", kd=1)``; as a saved
figure with tuned gains marked::

    f = pamtune.sweep.coarse_map_figure(p, kp=(0, 4000, 41), ki=(0, 4000, 41), kd=1.0, out_dir="out",
                                        mark={"swoa": (812.0, 95.0)})
    f.path, f.optimum        # 'out/map_iae.png', {'cost': ..., 'kp': ..., 'ki': ...}

Modules: :mod:`.grid` (grid specs, chunking), :mod:`.core` (:func:`evaluate_chunk`, the driver),
:mod:`.store` (Zarr layout, resume), :mod:`.maps` (maps and plots), :mod:`.schedule` (gain
scheduling tables), :mod:`.robust` (Monte Carlo robust objectives). See ``docs/sweeps.md``.
"""
from __future__ import annotations

from .core import (SweepSettings, SweepSummary, default_chunk, evaluate_chunk, evaluate_chunk_timed,
                   params_from_config, run_sweep, settings_from_params, sweep_config)
from .grid import MAX_POINTS, Axis, Grid, parse_grid
from .maps import MapFigure, SweepMap, coarse_map, coarse_map_figure, open_map

__all__ = ["Axis", "Grid", "parse_grid", "MAX_POINTS", "SweepSettings", "SweepSummary", "evaluate_chunk",
           "evaluate_chunk_timed", "params_from_config", "run_sweep", "settings_from_params", "sweep_config",
           "default_chunk", "SweepMap", "coarse_map", "coarse_map_figure", "MapFigure", "open_map", "robust_evaluate"]


def robust_evaluate(*args, **kwargs):
    """See :func:`pamtune.sweep.robust.robust_evaluate` (imported lazily)."""
    from .robust import robust_evaluate as _f
    return _f(*args, **kwargs)
