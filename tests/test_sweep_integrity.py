"""Sweep stores under damage (issue 10 item 13): a chunk file deleted, truncated or altered under a
done flag is found on resume and recomputed (and said on stderr), ``open_map`` refuses it with a
message naming the chunk and the repair, ``pamtune sweep --repair`` repairs it from the store alone."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest
import zarr

import pamtune
from pamtune.errors import DataError
from pamtune.sweep import SweepSettings, open_map, parse_grid, run_sweep
from pamtune.sweep.maps import IncompleteMapWarning
from pamtune.sweep.store import verify_store

GRID = "kp=0:1000:250,ki=0:600:300,kd=1"      # 5 x 3, chunks of (1, 3): 5 chunks


@pytest.fixture(scope="module")
def p():
    return pamtune.load_params("thesis-table1").replace({"scenario.duration_s": 0.3})


@pytest.fixture(scope="module")
def ref(p, tmp_path_factory):
    """An intact store and its values (computed once per module)."""
    out = tmp_path_factory.mktemp("ref") / "ref.zarr"
    run_sweep(p, SweepSettings(parse_grid(GRID), metrics=["t98"], chunk=3), str(out), progress=False)
    m = open_map(out)
    return out, m.values.copy(), m.metrics["t98"].copy(), m.status.copy()


def _copy(ref, tmp_path):
    out = tmp_path / "m.zarr"
    shutil.copytree(ref[0], out)
    return out


def _flip_byte(path):
    b = bytearray(path.read_bytes())
    b[-3] ^= 0x01            # a zstd frame without checksum still decodes: only the CRC can see it
    path.write_bytes(bytes(b))


def _damage(out):
    (out / "cost" / "c" / "3" / "0").unlink()                                    # deleted
    f = out / "status" / "c" / "1" / "0"
    f.write_bytes(f.read_bytes()[:7])                                            # truncated
    _flip_byte(out / "metrics" / "t98" / "c" / "4" / "0")                        # altered


def test_intact_store_verifies_clean(ref):
    assert verify_store(ref[0]) == []
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert open_map(ref[0]).notes == []


def test_damage_is_found_named_and_refused(ref, tmp_path):
    out = _copy(ref, tmp_path)
    _damage(out)
    probs = {tuple(pr.index): pr for pr in verify_store(out)}
    assert set(probs) == {(1, 0), (3, 0), (4, 0)}
    assert probs[(3, 0)].kind == "missing" and probs[(3, 0)].array == "cost"
    assert probs[(1, 0)].kind == "unreadable" and probs[(1, 0)].array == "status"
    assert probs[(4, 0)].kind == "altered"
    with pytest.raises(DataError) as e:
        open_map(out)
    msg = str(e.value)
    assert "chunk (3, 0) of 'cost' is missing" in msg and "chunk (1, 0) of 'status' is unreadable" in msg
    assert f"pamtune sweep --repair --out {out}" in msg
    with pytest.warns(IncompleteMapWarning, match="damaged"):
        m = open_map(out, damaged="warn")
    assert np.isnan(m.values[3]).all() and (m.status[1] == -1).all() and np.isnan(m.values[4]).all()
    np.testing.assert_array_equal(m.values[[0, 2]], ref[1][[0, 2]])


def test_resume_recomputes_damaged_chunks_and_says_so(p, ref, tmp_path):
    out = _copy(ref, tmp_path)
    _damage(out)
    said: list[str] = []
    s = run_sweep(p, SweepSettings(parse_grid(GRID), metrics=["t98"]), str(out), progress=False, say=said.append)
    assert sorted(map(tuple, s.repaired)) == [(1, 0), (3, 0), (4, 0)] and s.chunks_computed == 3
    assert any("(3, 0)" in t and "missing" in t for t in said) and any("recomputing" in t for t in said)
    m = open_map(out)
    np.testing.assert_array_equal(m.values, ref[1])
    np.testing.assert_array_equal(m.status, ref[3])
    np.testing.assert_array_equal(m.metrics["t98"], ref[2])
    assert list(zarr.open_group(str(out), mode="r")["chunks/count"][...].ravel()) == [1, 2, 1, 2, 2]
    again = run_sweep(p, SweepSettings(parse_grid(GRID), metrics=["t98"]), str(out), progress=False, say=said.append)
    assert again.chunks_computed == 0 and again.repaired == []


def test_damaged_done_flag_is_recomputed(p, ref, tmp_path):
    out = _copy(ref, tmp_path)
    f = out / "chunks" / "done" / "c" / "2" / "0"
    f.write_bytes(b"\x00garbage")
    s = run_sweep(p, SweepSettings(parse_grid(GRID), metrics=["t98"]), str(out), progress=False, say=lambda t: None)
    assert s.chunks_computed == 1
    np.testing.assert_array_equal(open_map(out).values, ref[1])


def test_store_without_checksums_still_checked(p, ref, tmp_path):
    """A store written before the CRC array existed: holes under done flags are still found."""
    out = _copy(ref, tmp_path)
    shutil.rmtree(out / "chunks" / "crc32")
    assert "crc32" not in zarr.open_group(str(out), mode="r")["chunks"]
    (out / "cost" / "c" / "0" / "0").unlink()
    with pytest.raises(DataError, match=r"chunk \(0, 0\) of 'cost' is missing"):
        open_map(out)
    s = run_sweep(p, SweepSettings(parse_grid(GRID), metrics=["t98"]), str(out), progress=False, say=lambda t: None)
    assert [tuple(k) for k in s.repaired] == [(0, 0)]
    np.testing.assert_array_equal(open_map(out).values, ref[1])


def test_incomplete_store_warns(p, tmp_path):
    out = tmp_path / "part.zarr"
    run_sweep(p, SweepSettings(parse_grid(GRID), chunk=3), str(out), progress=False, max_chunks=2)
    with pytest.warns(IncompleteMapWarning, match="3 of 5 chunks not computed yet"):
        m = open_map(out)
    assert np.isnan(m.values[2:]).all() and np.isfinite(m.values[:2]).all()


def test_cli_plot_and_repair_on_a_damaged_store(ref, tmp_path):
    """As a user: `pamtune plot` says which chunk and how to repair (exit 2, no traceback);
    `pamtune sweep --repair --out STORE` repairs from the store alone."""
    out = _copy(ref, tmp_path)
    _damage(out)
    run = lambda *a: subprocess.run([sys.executable, "-m", "pamtune", *a], capture_output=True, text=True,
                                    timeout=240)
    r = run("plot", str(out), "--out", str(tmp_path / "m.png"))
    # one line (besides a "pamtune: compiling ..." note when the kernel cache is cold)
    lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("pamtune: compiling")]
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(lines) == 1
    assert "damaged chunk" in r.stderr and "--repair" in r.stderr
    r = run("sweep", "--repair", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "(3, 0)" in r.stderr and "recomputing" in r.stderr
    d = json.loads(r.stdout)
    assert d["chunks_computed"] == 3 and sorted(map(tuple, d["repaired"])) == [(1, 0), (3, 0), (4, 0)]
    np.testing.assert_array_equal(open_map(out).values, ref[1])
    r = run("plot", str(out), "--out", str(tmp_path / "m.png"))
    assert r.returncode == 0, r.stderr
