"""Sweeps on real processes: a Dask LocalCluster (scheduler and worker processes) and a
``pamtune sweep`` process killed with SIGKILL and resumed."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import zarr

import pamtune
from _procs import sigkill_when
from pamtune.sweep import SweepSettings, open_map, parse_grid, run_sweep


@pytest.fixture(scope="module")
def p():
    return pamtune.load_params("thesis-table1").replace({"scenario.duration_s": 0.3})


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    c = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                 scheduler_port=0, silence_logs=40)
    yield c
    c.close()


def test_local_cluster_gives_the_in_process_array(p, cluster, tmp_path):
    g = parse_grid("kp=0:1000:100,ki=0:900:150,kd=1;5")   # 11 x 7 x 2 in chunks of (1, 7, 2)
    s_local = SweepSettings(g, objective="iae", metrics=["t98"], chunk=20)
    a = run_sweep(p, s_local, str(tmp_path / "local.zarr"), progress=False)
    s_dask = SweepSettings(g, objective="iae", metrics=["t98"], chunk=20, scheduler=cluster.scheduler_address)
    b = run_sweep(p, s_dask, str(tmp_path / "dask.zarr"), progress=False)
    assert a.mode == "in-process" and b.mode == "dask" and b.workers == 2
    assert a.chunk_shape == b.chunk_shape and b.chunks_computed == b.n_chunks
    ra = zarr.open_group(str(tmp_path / "local.zarr"), mode="r")
    rb = zarr.open_group(str(tmp_path / "dask.zarr"), mode="r")
    for name in ("cost", "status", "metrics/t98", "coords/kp", "coords/ki", "coords/kd"):
        np.testing.assert_array_equal(ra[name][...], rb[name][...], err_msg=name)
    assert np.isfinite(rb["cost"][...]).all()
    runs = rb.attrs["pamtune_sweep"]["runs"]
    assert runs[-1]["mode"] == "dask" and runs[-1]["chunks_computed"] == b.n_chunks
    # the workers are separate processes (not this one)
    import distributed
    with distributed.Client(cluster.scheduler_address) as c:
        worker_pids = set(c.run(os.getpid).values())
    assert os.getpid() not in worker_pids and len(worker_pids) == 2


def test_scheduler_connection_is_announced(p, cluster, tmp_path):
    """Issue 10 item 17: say what a Dask sweep is waiting for."""
    said: list[str] = []
    run_sweep(p, SweepSettings(parse_grid("kp=0:1000:500,ki=0;400,kd=1"), scheduler=cluster.scheduler_address),
              str(tmp_path / "a.zarr"), progress=False, say=said.append)
    assert any(f"connecting to the Dask scheduler at {cluster.scheduler_address}" in t for t in said)
    assert any("on 2 Dask worker(s)" in t for t in said)


def test_closed_scheduler_port_fails_at_once(p, tmp_path):
    """Issue 10 item 17: connection refused is one clear line, not a 20-second retry loop, and no store
    is left behind (before: 'Timed out trying to connect ... after 20 s')."""
    import socket
    with socket.socket() as s:        # a port nothing listens on any more
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "never.zarr"
    r = subprocess.run([sys.executable, "-m", "pamtune", "sweep", "thesis-table1", "--grid", "kp=0:1000:500,kd=1",
                        "--out", str(out), "--scheduler", f"tcp://127.0.0.1:{port}"],
                       capture_output=True, text=True, timeout=240)
    lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("pamtune: compiling")]
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(lines) == 1
    assert f"connection refused at 127.0.0.1:{port}" in r.stderr and "dask scheduler" in r.stderr
    assert not out.exists()


def test_dask_resume_after_partial_run(p, cluster, tmp_path):
    g = parse_grid("kp=0:900:300,ki=0:500:100,kd=1")       # 4 x 6, chunks of 1 x 6
    out = str(tmp_path / "m.zarr")
    run_sweep(p, SweepSettings(g, chunk=6), out, progress=False, max_chunks=1)       # in-process, 1 chunk
    s = run_sweep(p, SweepSettings(g, scheduler=cluster.scheduler_address), out, progress=False)
    assert s.chunks_before == 1 and s.chunks_computed == 3
    root = zarr.open_group(out, mode="r")
    assert (root["chunks/count"][...] == 1).all()
    assert list(root["chunks/run"][...].ravel()) == [0, 1, 1, 1]
    ref = run_sweep(p, SweepSettings(g, chunk=6), str(tmp_path / "ref.zarr"), progress=False)
    assert ref.chunks_computed == 4
    np.testing.assert_array_equal(open_map(out).values, open_map(tmp_path / "ref.zarr").values)


def _done(path):
    try:
        return np.asarray(zarr.open_group(path, mode="r")["chunks/done"][...]).astype(bool)
    except Exception:   # the store is not created yet
        return None


def test_sigkill_mid_sweep_then_resume(tmp_path):
    out = str(tmp_path / "k.zarr")
    # 60 chunks of 128 simulations x 5 000 steps: a few seconds in one thread
    args = [sys.executable, "-m", "pamtune", "sweep", "thesis-table1", "--grid", "kp=0:5900:100,ki=0:635:5,kd=1",
            "--duration", "0.5", "--chunk", "128", "--workers", "1", "--out", out, "--json"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    def three_chunks_done():
        d = _done(out)
        return d is not None and d.sum() >= 3

    sigkill_when(proc, three_chunks_done, "the sweep (3 chunks)")
    root = zarr.open_group(out, mode="r")
    done_at_kill = root["chunks/done"][...].astype(bool)
    t_at_kill = root["chunks/computed_at"][...].copy()
    n_done = int(done_at_kill.sum())
    assert 3 <= n_done < done_at_kill.size            # killed mid-sweep
    assert "finished" not in root.attrs["pamtune_sweep"]["runs"][0]   # the killed run never ended
    # resume with the same command (the chunk shape and the settings come from the store)
    r = subprocess.run(args, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    summ = json.loads(r.stdout)
    assert summ["resumed"] and summ["chunks_before"] == n_done
    assert summ["chunks_computed"] == done_at_kill.size - n_done
    root = zarr.open_group(out, mode="r")
    assert root["chunks/done"][...].all()
    # finished chunks were not recomputed: written once, by the first run, at the same time
    np.testing.assert_array_equal(root["chunks/count"][...][done_at_kill], 1)
    np.testing.assert_array_equal(root["chunks/run"][...][done_at_kill], 0)
    np.testing.assert_array_equal(root["chunks/computed_at"][...][done_at_kill], t_at_kill[done_at_kill])
    assert (root["chunks/run"][...][~done_at_kill] == 1).all()
    # and the result equals an uninterrupted run
    ref = str(tmp_path / "ref.zarr")
    p1 = pamtune.load_params("thesis-table1").replace({"scenario.duration_s": 0.5})
    run_sweep(p1, SweepSettings(parse_grid("kp=0:5900:100,ki=0:635:5,kd=1"), chunk=128), ref, progress=False)
    np.testing.assert_array_equal(open_map(out).values, open_map(ref).values)
    np.testing.assert_array_equal(open_map(out).status, open_map(ref).status)


def test_cli_scheduler_local_starts_its_own_cluster(tmp_path):
    """``pamtune sweep --scheduler local --workers 2``: a LocalCluster of 2 processes, same array."""
    out = str(tmp_path / "cli.zarr")
    r = subprocess.run([sys.executable, "-m", "pamtune", "sweep", "thesis-table1",
                        "--grid", "kp=0:1000:250,ki=0;400,kd=1", "--duration", "0.3", "--chunk", "4",
                        "--scheduler", "local", "--workers", "2", "--out", out,
                        "--json"], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    d = json.loads(r.stdout)
    assert d["mode"] == "dask" and d["workers"] == 2 and d["chunks_computed"] == d["n_chunks"] == 3
    p = pamtune.load_params("thesis-table1").replace({"scenario.duration_s": 0.3})
    ref = run_sweep(p, SweepSettings(parse_grid("kp=0:1000:250,ki=0;400,kd=1"), chunk=4), str(tmp_path / "ref.zarr"),
                    progress=False)
    assert ref.chunks_computed == 3
    np.testing.assert_array_equal(open_map(out).values, open_map(tmp_path / "ref.zarr").values)
