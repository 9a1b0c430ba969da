"""Sweeps use every core (issue 12 item 3): chunk sizes from the grid and the slots, chunks handed
to the cores as they free up, the same array as one chunk at a time."""
from __future__ import annotations

import numpy as np
import pytest

import pamtune
from pamtune.sweep import SweepSettings, default_chunk, open_map, parse_grid, run_sweep
from pamtune.sweep.core import TARGET_CHUNK_WORK


@pytest.fixture(scope="module")
def p():
    return pamtune.load_params("thesis-table1").replace({"scenario.duration_s": 0.3})


def _padding(grid, c):
    from pamtune.sweep.core import _padded
    return sum(_padded(int(np.prod([s.stop - s.start for s in sl]))) for _, sl in grid.chunks(grid.chunk_shape(c)))


def test_default_chunk_follows_cores_and_grid():
    p5 = pamtune.load_params("thesis-table1")                      # 5 s at 1e-4 s: 50 000 steps
    g4 = parse_grid("kp=0:990:10,ki=0:990:10,kd=1")                # 10^4 points
    for slots in (1, 2, 4, 16):
        c = default_chunk(p5, g4, slots)
        n_chunks = int(np.prod(g4.chunk_grid(g4.chunk_shape(c))))
        assert n_chunks >= 4 * slots and c * 50_000 <= TARGET_CHUNK_WORK
        assert _padding(g4, c) <= 1.05 * g4.size                  # whole 64-lane blocks: little padding
    # before: one fixed size, 2496 points (4 chunks: 2 cores idle half the tail); 200-point chunks
    # would run 256 lanes each (28 % padding)
    assert g4.chunk_shape(default_chunk(p5, g4, 2)) == (7, 100)
    g6 = parse_grid("kp=0:1000:1,ki=0:1000:1,kd=1")                 # 10^6: bounded by the work per chunk
    assert default_chunk(p5, g6, 2) * 50_000 <= TARGET_CHUNK_WORK
    assert default_chunk(p5, parse_grid("kp=0:100:10,kd=1"), 2) == 11  # tiny grid: one chunk


def test_parallel_chunks_give_the_serial_array(p, tmp_path):
    g = parse_grid("kp=0:1000:100,ki=0:900:150,kd=1;5")             # 11 x 7 x 2, chunks of 7 x 2 -> 11 chunks
    a = run_sweep(p, SweepSettings(g, metrics=["t98"], chunk=14, threads=1), str(tmp_path / "one.zarr"),
                  progress=False)
    b = run_sweep(p, SweepSettings(g, metrics=["t98"], chunk=14, threads=2), str(tmp_path / "two.zarr"),
                  progress=False)
    assert a.workers == 1 and b.workers == 2 and b.chunks_computed == b.n_chunks == 11
    ma, mb = open_map(tmp_path / "one.zarr"), open_map(tmp_path / "two.zarr")
    np.testing.assert_array_equal(ma.values, mb.values)
    np.testing.assert_array_equal(ma.status, mb.status)
    np.testing.assert_array_equal(ma.metrics["t98"], mb.metrics["t98"])


def test_progress_lines_without_a_terminal(p, tmp_path):
    said: list[str] = []
    run_sweep(p, SweepSettings(parse_grid("kp=0:1000:100,ki=0;300,kd=1"), chunk=2), str(tmp_path / "l.zarr"),
              progress="log", say=said.append)
    assert said[0].startswith("sweep: 11 of 11 chunks to compute (22 simulations")
    assert said[-1].startswith("sweep: chunks 11/11, 22/22 simulations") and "left" in said[-1]
