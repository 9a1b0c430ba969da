"""Regression tests of the bench faults of issue 10 (items 6-12 and the bench parts of 16, 17).

Real ``pamtune bench serve`` processes on loopback, real sockets, real files and file systems
(a 256 KiB tmpfs where mounting is allowed, else the process's file-size limit), no mocks.
"""
from __future__ import annotations

import json
import os
import resource
import signal
import socket
import struct
import subprocess
import threading
import time
from collections import Counter
from pathlib import Path

import pytest

from pamtune.bench import protocol as pr
from pamtune.bench.client import BenchClient, BenchRefused, BenchUnavailable
from pamtune.bench.server import Journal

from test_bench_loopback import (GAINS, PAMTUNE, PROFILE, SECRET, cleanup, free_port,  # noqa: F401
                                 results_by_id, start, wait_for, write_config)


def _cfg(tmp: Path, extra: str = "", **kw) -> Path:
    """The loopback tests' config with ``[bench]`` lines added or replaced (``KEY = VALUE``)."""
    p = write_config(tmp, **kw)
    lines = p.read_text().splitlines()
    for item in [x.strip() for x in extra.strip().splitlines() if x.strip()]:
        key = item.split("=", 1)[0].strip()
        hit = [i for i, ln in enumerate(lines) if ln.split("=", 1)[0].strip() == key]
        if hit:
            lines[hit[0]] = item
        else:
            lines.insert(lines.index("[bench.virtual]"), item)
    p.write_text("\n".join(lines) + "\n")
    return p


def _secret(tmp: Path) -> Path:
    sf = tmp / "secret"
    sf.write_bytes(SECRET)
    return sf


def _no_traceback(text: str) -> bool:
    return "Traceback" not in text


# ---- item 6: idle / trickling connections never lock clients out --------------------------------

def test_idle_connections_do_not_lock_clients_out(tmp_path, cleanup):
    cfg = _cfg(tmp_path)  # the default connection cap (16) and timeouts
    sf = _secret(tmp_path)
    srv = start(cleanup, cfg, tmp_path / "state", 0, secret=sf)
    host, port = pr.parse_url(srv.url)
    idle = [socket.create_connection((host, port), timeout=5) for _ in range(16)]
    try:
        c = BenchClient(srv.url, secret=SECRET, retries=3)
        st = c.status()  # gets through: the idlest unauthenticated connection gives way
        assert st["counters"]["evicted"] >= 1
        out = subprocess.run(PAMTUNE + ["bench", "status", srv.url, "--secret-file", str(sf), "--json"],
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
    finally:
        for s in idle:
            s.close()
    srv.stop()


def test_trickling_sender_cannot_hold_a_connection(tmp_path, cleanup):
    cfg = _cfg(tmp_path, "frame_timeout_s = 2.0")
    sf = _secret(tmp_path)
    srv = start(cleanup, cfg, tmp_path / "state", 0, secret=sf)
    host, port = pr.parse_url(srv.url)
    c = BenchClient(srv.url, secret=SECRET)
    idle: list = []
    # a sender trickling one byte per 0.2 s cannot hold a connection past frame_timeout_s
    stop = threading.Event()
    trick = [socket.create_connection((host, port), timeout=5) for _ in range(4)]

    def trickle(s: socket.socket) -> None:
        try:
            s.sendall(struct.pack(">I", 100))
            while not stop.is_set():
                s.sendall(b" ")
                time.sleep(0.2)
        except OSError:
            pass  # the server closed the connection
    ths = [threading.Thread(target=trickle, args=(s,), daemon=True) for s in trick]
    for t in ths:
        t.start()
    try:
        wait_for(lambda: not any(t.is_alive() for t in ths), 60, 0.2)
        assert c.status()["counters"]["frame_timeouts"] >= 4
        assert c.run_trial("lock:ok", GAINS, PROFILE, 1.0)["status"] == "ok"
    finally:
        stop.set()
        for s in idle + trick:
            s.close()
    srv.stop()


def test_busy_answered_with_a_reply_when_every_connection_is_handling(tmp_path):
    """The one admitted connection is inside a request (the test holds the server's state lock, so
    the request waits in the server): a newcomer gets a ``busy`` error reply, not a silent close."""
    from pamtune.bench.drivers import VirtualDriver
    from pamtune.bench.server import BenchServer
    from pamtune.params import load_params
    p = load_params(str(_cfg(tmp_path, "max_connections = 1")))
    srv = BenchServer(p, VirtualDriver(p, seed=1), port=0, state_dir=tmp_path / "st", realtime_factor=10.0)
    srv.start()
    host, port = srv.address
    try:
        with socket.create_connection((host, port), timeout=20) as a:
            with srv.lock:
                a.sendall(pr.encode_frame(pr.make_message("status", {})))
                wait_for(lambda: any(c.phase == "handling" for c in list(srv._conns.values())), 20)
                with socket.create_connection((host, port), timeout=20) as b:
                    r = pr.recv_frame(b)
                assert r["type"] == "error" and r["body"]["code"] == "busy"
            assert pr.recv_frame(a)["type"] == "reply"  # the request in progress was answered
        wait_for(lambda: srv.counters["rejected"].get("busy") == 1, 20)  # counted once the lock is free
    finally:
        srv.stop()


# ---- item 7: captured signed requests are replays after a restart too ----------------------------

def _send(url: str, frame: bytes) -> dict:
    host, port = pr.parse_url(url)
    with socket.create_connection((host, port), timeout=10) as s:
        s.sendall(frame)
        return pr.recv_frame(s, 1 << 30)


def test_replays_rejected_after_a_restart(tmp_path, cleanup):
    cfg = _cfg(tmp_path, duration=6.0)
    sf = _secret(tmp_path)
    state, port = tmp_path / "state", free_port()
    srv = start(cleanup, cfg, state, port, secret=sf, factor=5.0)
    captured = {t: pr.encode_frame(pr.make_message(t, b, SECRET)) for t, b in
                (("reset", {}), ("abort", {}),
                 ("run", {"trial_id": "rp:1", "gains": GAINS, "profile": [[0.0, 0.02]], "duration_s": 1.0}))}
    for t, f in captured.items():  # sent while no fault is latched, accepted
        assert _send(srv.url, f)["type"] == "reply", t
    c = BenchClient(srv.url, secret=SECRET, poll_s=0.02)
    assert wait_for(lambda: c.request("result", {"trial_id": "rp:1"}).get("result"), 60)["status"] == "ok"
    c.submit("rp:2", GAINS, PROFILE, 6.0)
    wait_for(lambda: c.request("result", {"trial_id": "rp:2"})["state"] == "running", 60)
    srv.proc.send_signal(signal.SIGUSR1)  # sensor stall: a latched fault
    wait_for(lambda: c.status()["state"] == "fault", 30)
    srv.kill()
    srv = start(cleanup, cfg, state, port, secret=sf, factor=5.0)
    assert c.status()["state"] == "fault"
    for t, f in captured.items():  # the same frames after the restart: replays
        r = _send(srv.url, f)
        assert r["type"] == "error" and r["body"]["code"] == "replay", (t, r)
    time.sleep(0.3)
    st = c.status()
    assert st["state"] == "fault" and "sensor_stall" in st["fault"]  # the replayed reset cleared nothing
    assert results_by_id(state)["rp:1"] == 1
    srv.stop()


# ---- item 8: a journal whose last line lost its newline -----------------------------------------

def test_journal_tail_repaired_before_appending(tmp_path):
    path = tmp_path / "journal.jsonl"
    r1 = {"event": "accepted", "trial_id": "a", "digest": "d", "request": {}}
    r2 = {"event": "result", "trial_id": "a", "digest": "d", "result": {"status": "ok"}}
    path.write_text(json.dumps(r1) + "\n" + json.dumps(r2))  # the last newline lost
    j = Journal(path, lambda rec: None)
    r3 = {"event": "accepted", "trial_id": "b", "digest": "e", "request": {}}
    j.append(r3)
    j.close()
    assert Journal.load(path) == [r1, r2, r3]
    # a torn partial record: cut off (kept aside), the next record readable
    with open(path, "a") as fh:
        fh.write('{"event": "result", "trial_id": "b", "dig')
    j = Journal(path, lambda rec: None)
    j.append(r2)
    j.close()
    assert Journal.load(path) == [r1, r2, r3, r2]
    assert len(list(tmp_path.glob("journal.jsonl.torn-*"))) == 1


def test_journal_glued_records_and_non_records_are_read(tmp_path):
    path = tmp_path / "journal.jsonl"
    r1 = {"event": "accepted", "trial_id": "a", "digest": "d", "request": {}}
    r2 = {"event": "result", "trial_id": "a", "digest": "d", "result": {"status": "ok"}}
    # two records glued on one line (a journal written by an older version), and valid JSON that
    # is not a record (item 10): read what can be read, never fail
    path.write_text(json.dumps(r1) + json.dumps(r2) + "\n[1, 2]\n{\"event\": \"result\"}\n\"x\"\n{}\n")
    assert Journal.load(path) == [r1, r2]


def test_server_starts_on_a_journal_with_non_records(tmp_path, cleanup):
    cfg = _cfg(tmp_path)
    state = tmp_path / "state"
    state.mkdir()
    (state / "journal.jsonl").write_text('[1, 2]\n{"event": "accepted", "trial_id": 5}\n{"event": "result"}\n')
    srv = start(cleanup, cfg, state, 0)
    assert BenchClient(srv.url).run_trial("nr:1", GAINS, PROFILE, 1.0)["status"] == "ok"
    srv.stop()
    assert _no_traceback(srv.stderr()) and "skipped" in srv.stderr()


# ---- item 9: disk full -----------------------------------------------------------------------------

def _tune_cmd(cfg: Path, url: str, db: Path, budget: int = 8) -> list[str]:
    return PAMTUNE + ["tune", str(cfg), "--bench", url, "--optimizer", "random", "--budget", str(budget),
                      "--bounds", "kp=100:400,ki=50:300,kd=1:8", "--study", str(db)]


def _check_disk_fault(srv, cfg: Path, tmp: Path, expect: str) -> None:
    out = subprocess.run(_tune_cmd(cfg, srv.url, tmp / "study.db", budget=30), capture_output=True, text=True,
                         timeout=300)
    assert out.returncode != 0 and _no_traceback(out.stderr), out.stderr
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("pamtune tune: error:") and "journal" in last and expect in last, out.stderr
    st = BenchClient(srv.url).status()
    assert st["state"] == "fault" and expect in st["fault"] and st["journal_error"]
    assert _no_traceback(srv.stderr())


def test_disk_full_latches_a_fault_and_the_client_fails_clearly(tmp_path, cleanup):
    mnt = tmp_path / "state"  # the state folder is the small file system (the server's stderr is not)
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({r.stderr.strip() or 'not permitted'}); "
                    "test_journal_write_failure_file_size_limit covers the same path with RLIMIT_FSIZE")
    try:
        cfg = _cfg(tmp_path)
        srv = start(cleanup, cfg, mnt, 0)
        c = BenchClient(srv.url)
        assert c.run_trial("full:0", GAINS, PROFILE, 1.0)["status"] == "ok"
        fd = os.open(mnt / "filler", os.O_WRONLY | os.O_CREAT)
        try:  # fill the file system to the last byte
            while True:
                os.write(fd, b"\0" * 512)
        except OSError:
            pass
        finally:
            os.close(fd)
        _check_disk_fault(srv, cfg, tmp_path, "No space left")
        # space again: an operator reset writes what waited and clears the fault
        os.remove(mnt / "filler")
        out = subprocess.run(PAMTUNE + ["bench", "reset", srv.url], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        wait_for(lambda: c.status()["state"] == "idle", 60)
        assert c.run_trial("full:1", GAINS, PROFILE, 1.0)["status"] == "ok"
        srv.stop()
        assert max(results_by_id(mnt).values()) == 1
    finally:
        for p in cleanup:
            if p.poll() is None:
                p.kill()
                p.wait(10)
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_journal_write_failure_file_size_limit(tmp_path, cleanup):
    """The same failure path without root: the server's file-size limit (RLIMIT_FSIZE) makes a
    journal write fail with EFBIG at the OS level."""
    cfg = _cfg(tmp_path)
    state = tmp_path / "state"
    limit = 48 * 1024

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    cmd = PAMTUNE + ["bench", "serve", "--driver", "virtual", str(cfg), "--port", "0", "--json", "--state-dir",
                     str(state), "--realtime-factor", "10", "--seed", "3"]
    err = open(tmp_path / "srv.err", "w")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, preexec_fn=small_files)
    cleanup.append(proc)
    info = json.loads(proc.stdout.readline())

    c = BenchClient(info["listening"], poll_s=0.02)
    with pytest.raises(BenchRefused) as e:  # trials until the journal cannot grow: then a clear refusal
        for i in range(40):
            assert c.run_trial(f"fs:{i}", GAINS, PROFILE, 1.0)["status"] == "ok"
    assert e.value.code == "fault" and "journal" in str(e.value) and "File too large" in str(e.value)
    st = c.status()
    assert st["state"] == "fault" and "File too large" in st["fault"]
    assert (state / "journal.jsonl").stat().st_size <= limit
    recs = Journal.load(state / "journal.jsonl")  # no torn line was left behind
    assert recs and "unreadable" not in (tmp_path / "srv.err").read_text()


# ---- item 10: hostile frames ----------------------------------------------------------------------

def test_deep_and_wide_frames(tmp_path, cleanup):
    cfg = _cfg(tmp_path)
    srv = start(cleanup, cfg, tmp_path / "state", 0)
    deep = b"[" * 100_000 + b"]" * 100_000
    r = _send(srv.url, struct.pack(">I", len(deep)) + deep)
    assert r["body"]["code"] == "malformed"
    wide = {"v": 1, "type": "status", "body": {f"k{i}": 0 for i in range(130_000)}}
    data = json.dumps(wide).encode()
    host, port = pr.parse_url(srv.url)
    with socket.create_connection((host, port), timeout=10) as s:
        s.sendall(struct.pack(">I", len(data)) + data)
        n = struct.unpack(">I", pr.recv_exact(s, 4))[0]
        r = json.loads(pr.recv_exact(s, n))
    assert r["body"]["code"] == "schema" and n < 2000 and "129995 more" in r["body"]["message"]
    assert BenchClient(srv.url).status()["state"] in ("idle", "resetting")
    srv.stop()
    err = srv.stderr()
    assert _no_traceback(err) and len(err) < 20_000


# ---- item 11: a killed client's trial is not run twice; never start before at rest -------------

def test_client_killed_mid_trial_is_not_run_twice(tmp_path, cleanup):
    cfg = _cfg(tmp_path, duration=3.0, client_timeout=0.5)
    state = tmp_path / "state"
    srv = start(cleanup, cfg, state, 0, factor=2.0)
    c = BenchClient(srv.url, poll_s=0.02)
    c.submit("kc:1", GAINS, PROFILE, 3.0)
    wait_for(lambda: c.request("result", {"trial_id": "kc:1"})["state"] == "running", 60)
    c.close()  # the client dies; it comes back after the client watchdog's time
    time.sleep(1.5)
    res = BenchClient(srv.url, poll_s=0.02).run_trial("kc:1", GAINS, PROFILE, 3.0)
    assert res["status"] == "ok"
    srv.stop()
    assert results_by_id(state) == Counter({"kc:1": 1})


def test_server_starts_with_a_reset(tmp_path, cleanup):
    cfg = _cfg(tmp_path, "reset_min_s = 1.0")
    state, port, ticks = tmp_path / "state", free_port(), tmp_path / "ticks.csv"
    srv = start(cleanup, cfg, state, port, factor=2.0)
    c = BenchClient(srv.url, poll_s=0.02, retries=60, max_backoff_s=0.2)
    c.submit("rs:1", GAINS, PROFILE, 1.0)
    wait_for(lambda: c.request("result", {"trial_id": "rs:1"}).get("result"), 60)
    srv.kill()  # in the middle of the reset after rs:1
    srv = start(cleanup, cfg, state, port, factor=2.0, log=ticks)
    assert c.run_trial("rs:2", GAINS, PROFILE, 1.0)["status"] == "ok"
    srv.stop()
    import csv
    with open(ticks) as fh:
        rows = list(csv.DictReader(fh))
    first_run = next(i for i, r in enumerate(rows) if r["state"] == "running")
    before = rows[:first_run]
    assert before and all(r["state"] in ("resetting", "idle") for r in before)
    assert before[0]["state"] == "resetting"
    resetting = [float(r["actual_s"]) for r in before if r["state"] == "resetting"]
    assert resetting[-1] - resetting[0] >= 1.0 - 0.05  # vented at least reset_min_s before starting


# ---- item 12: a study whose every trial failed -----------------------------------------------------

def test_bench_study_with_every_trial_failed_exits_nonzero(tmp_path, cleanup):
    cfg = _cfg(tmp_path, "kp_max = 10.0")
    srv = start(cleanup, cfg, tmp_path / "state", 0)
    out = subprocess.run(_tune_cmd(cfg, srv.url, tmp_path / "s.db", budget=3), capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 2 and _no_traceback(out.stderr), out.stderr
    last = out.stderr.strip().splitlines()[-1]
    assert "aborted:gain_limit x3" in last and "bench.kp_max" in last and "nothing is recommended" in last
    assert "recommended" not in out.stdout
    srv.stop()


def test_simulation_study_with_no_finite_evaluation_raises():
    from pamtune.study import SimEvaluator, Study, StudyFailedError
    ev = SimEvaluator("thesis-table1", "rise_time", ["kp", "ki", "kd"], duration_s=1e-3)  # never rises
    st = Study(ev, {"kp": (100, 200), "ki": (0, 10), "kd": (0, 1)}, optimizer="random", budget=4, batch=4,
               study_name="nofinite")
    with pytest.raises(StudyFailedError) as e:
        st.run()
    assert e.value.n_evaluations == 4 and "nothing is recommended" in str(e.value)
    assert sum(e.value.reasons.values()) == 4
    assert st.store.get_attr("recommended")["gains"] is None


# ---- items 16, 17: bad ports, closed ports ---------------------------------------------------------

def test_bad_and_busy_port_exit_2_with_one_line(tmp_path):
    cfg = _cfg(tmp_path)
    base = PAMTUNE + ["bench", "serve", "--driver", "virtual", str(cfg), "--state-dir", str(tmp_path / "s")]
    out = subprocess.run(base + ["--port", "99999"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "--port" in out.stderr, out.stderr
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        out = subprocess.run(base + ["--port", str(port)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "in use" in out.stderr, out.stderr


def test_closed_port_fails_fast_with_a_clear_message(tmp_path):
    port = free_port()
    c = BenchClient(f"tcp://127.0.0.1:{port}", retries=20)
    with pytest.raises(BenchUnavailable) as e:
        c.status()
    assert "connection refused" in str(e.value) and c.stats["retries"] == 0
    cfg = _cfg(tmp_path)
    out = subprocess.run(_tune_cmd(cfg, f"tcp://127.0.0.1:{port}", tmp_path / "c.db", 3), capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 2 and _no_traceback(out.stderr)
    assert "no bench server at" in out.stderr.strip().splitlines()[-1]
