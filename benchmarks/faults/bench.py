"""Issue 10, the bench (items 6-12, and the bench parts of 16 and 17), reproduced as a user or an
attacker would: real ``pamtune bench serve`` processes on loopback, raw sockets, real files.

Each check returns ``(ok, detail)``; ``benchmarks/fault_list.py`` runs them.
"""
from __future__ import annotations

import csv
import json
import os
import resource
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any, Callable

from pamtune.bench import protocol as pr
from pamtune.bench.client import BenchClient, BenchError, BenchUnavailable
from pamtune.bench.server import Journal

PAMTUNE = str(Path(sys.executable).with_name("pamtune"))
SECRET = b"0123456789abcdef-fault-list-secret"
GAINS = {"kp": 300.0, "ki": 200.0, "kd": 5.0}
PROFILE = [(0.0, 0.02)]
CONFIG = """\
base = "thesis-table1"
[scenario]
duration_s = {duration}
[bench]
rate_hz = 100.0
reset_min_s = {reset_min}
rest_window_s = 0.1
y_min = -0.02
y_max = 0.1
max_duration_s = 20.0
client_timeout_s = {client_timeout}
{extra}
[bench.virtual]
sensor = "capacitive"
"""


class _Tmp:
    """A temporary folder and the processes started in it (all ended on exit)."""

    def __init__(self) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="pamtune-faults-bench-"))
        self.procs: list[subprocess.Popen] = []
        self.mounts: list[Path] = []

    def __enter__(self) -> "_Tmp":
        return self

    def __exit__(self, *exc: Any) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)
        for m in self.mounts:
            subprocess.run(["umount", "-l", str(m)], capture_output=True)
        shutil.rmtree(self.dir, ignore_errors=True)

    def config(self, duration: float = 1.0, reset_min: float = 0.3, client_timeout: float = 3.0,
               extra: str = "") -> Path:
        p = self.dir / "bench.toml"
        p.write_text(CONFIG.format(duration=duration, reset_min=reset_min, client_timeout=client_timeout,
                                   extra=extra))
        return p

    def serve(self, cfg: Path, state: Path, port: int = 0, secret: Path | None = None, factor: float = 10.0,
              log: Path | None = None, preexec: Callable[[], None] | None = None) -> "_Server":
        cmd = [PAMTUNE, "bench", "serve", "--driver", "virtual", str(cfg), "--port", str(port), "--json",
               "--state-dir", str(state), "--realtime-factor", str(factor), "--seed", "3"]
        if secret is not None:
            cmd += ["--secret-file", str(secret)]
        if log is not None:
            cmd += ["--log", str(log)]
        s = _Server(cmd, self.dir / f"server-{time.monotonic_ns()}.err", preexec)
        self.procs.append(s.proc)
        return s

    def secret(self) -> Path:
        p = self.dir / "secret"
        p.write_bytes(SECRET)
        return p


class _Server:
    def __init__(self, cmd: list[str], err: Path, preexec: Callable[[], None] | None):
        self.err = err
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=open(err, "w"), text=True,
                                     preexec_fn=preexec)
        line = self.proc.stdout.readline()
        info = json.loads(line) if line else {}
        if "listening" not in info:
            raise RuntimeError(f"server did not start: {line.strip()} {err.read_text()[-500:]}")
        self.url = info["listening"]
        self.port = info["port"]

    def stderr(self) -> str:
        return self.err.read_text()

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(10)

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.communicate(timeout=30)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(pred: Callable[[], Any], timeout_s: float = 30.0) -> Any:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    return None


def _send(url: str, frame: bytes) -> dict:
    host, port = pr.parse_url(url)
    with socket.create_connection((host, port), timeout=10) as s:
        s.sendall(frame)
        return pr.recv_frame(s, 1 << 30)


def _results(state: Path) -> Counter:
    return Counter(r["trial_id"] for r in Journal.load(state / "journal.jsonl") if r.get("event") == "result")


def _tune(cfg: Path, url: str, db: Path, budget: int, timeout: float = 120.0) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    out = subprocess.run([PAMTUNE, "tune", str(cfg), "--bench", url, "--optimizer", "random", "--budget",
                          str(budget), "--bounds", "kp=100:400,ki=50:300,kd=1:8", "--study", str(db)],
                         capture_output=True, text=True, timeout=timeout)
    return out, time.monotonic() - t0


def _last(text: str) -> str:
    lines = text.strip().splitlines()
    return lines[-1] if lines else ""


# ---- the checks --------------------------------------------------------------------------------

def check_lockout() -> tuple[bool, str]:
    with _Tmp() as t:
        sf = t.secret()
        srv = t.serve(t.config(), t.dir / "state", secret=sf)
        host, port = pr.parse_url(srv.url)
        held = [socket.create_connection((host, port), timeout=5) for _ in range(16)]
        stop = threading.Event()

        def trickle() -> None:
            try:
                with socket.create_connection((host, port), timeout=5) as s:
                    s.sendall(struct.pack(">I", 1000))
                    while not stop.is_set():
                        s.sendall(b" ")
                        time.sleep(1.0)
            except OSError:
                pass
        ths = [threading.Thread(target=trickle, daemon=True) for _ in range(4)]
        for th in ths:
            th.start()
        try:
            out = subprocess.run([PAMTUNE, "bench", "status", srv.url, "--secret-file", str(sf), "--json"],
                                 capture_output=True, text=True, timeout=60)
        finally:
            stop.set()
            for h in held:
                h.close()
        if out.returncode != 0:
            return False, f"bench status locked out: {_last(out.stderr)}"
        c = json.loads(out.stdout)["counters"]
        return True, (f"status answered with 16 idle + 4 trickling connections open (evicted {c['evicted']}, "
                      f"idle closed {c['idle_closed']}, frame timeouts {c['frame_timeouts']})")


def check_replay_after_restart() -> tuple[bool, str]:
    with _Tmp() as t:
        sf, cfg, state, port = t.secret(), t.config(), t.dir / "state", _free_port()
        srv = t.serve(cfg, state, port, secret=sf)
        frames = {k: pr.encode_frame(pr.make_message(k, b, SECRET)) for k, b in
                  (("reset", {}), ("abort", {}),
                   ("run", {"trial_id": "rp:1", "gains": GAINS, "profile": [[0.0, 0.02]], "duration_s": 1.0}))}
        first = {k: _send(srv.url, f)["type"] for k, f in frames.items()}
        srv.kill()
        srv = t.serve(cfg, state, port, secret=sf)
        after = {k: (lambda r: r["body"].get("code") if r["type"] == "error" else "accepted")(_send(srv.url, f))
                 for k, f in frames.items()}
        ok = all(v == "reply" for v in first.values()) and all(v == "replay" for v in after.values())
        return ok, f"before the restart {first}; the same frames after it: {after}"


def check_torn_newline() -> tuple[bool, str]:
    with _Tmp() as t:
        cfg, state, port = t.config(), t.dir / "state", _free_port()
        srv = t.serve(cfg, state, port)
        BenchClient(srv.url).run_trial("tn:1", GAINS, PROFILE, 1.0)
        srv.stop()
        j = state / "journal.jsonl"
        j.write_bytes(j.read_bytes().rstrip(b"\n"))  # the last line loses only its newline
        srv = t.serve(cfg, state, port)
        BenchClient(srv.url).run_trial("tn:2", GAINS, PROFILE, 1.0)
        srv.kill()
        srv = t.serve(cfg, state, port)
        c = BenchClient(srv.url)
        states: dict[str, str] = {}
        for tid in ("tn:1", "tn:2"):
            try:
                states[tid] = c.request("result", {"trial_id": tid}).get("state")
            except BenchError as exc:
                states[tid] = str(exc)
        n = _results(state)
        srv.stop()
        ok = all(v == "done" for v in states.values()) and n == Counter({"tn:1": 1, "tn:2": 1})
        return ok, f"after two restarts: {states}; results in the journal {dict(n)}"


def _disk_fault(t: _Tmp, srv: _Server, cfg: Path, expect: str) -> tuple[bool, str]:
    out, wall = _tune(cfg, srv.url, t.dir / "study.db", 30, timeout=240)
    st = BenchClient(srv.url).status()
    ok = (out.returncode != 0 and "Traceback" not in out.stderr and "journal" in _last(out.stderr)
          and st["state"] == "fault" and expect in str(st["fault"]))
    return ok, (f"pamtune tune exit {out.returncode} after {wall:.0f} s: {_last(out.stderr)[:160]!r}; "
                f"status {st['state']}: {str(st['fault'])[:80]}")


def check_disk_full() -> tuple[bool, str]:
    with _Tmp() as t:
        cfg = t.config()
        mnt = t.dir / "state"
        mnt.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True, text=True)
        if r.returncode == 0:
            t.mounts.append(mnt)
            srv = t.serve(cfg, mnt)
            BenchClient(srv.url).run_trial("df:0", GAINS, PROFILE, 1.0)
            fd = os.open(mnt / "filler", os.O_WRONLY | os.O_CREAT)
            try:
                while True:
                    os.write(fd, b"\0" * 512)
            except OSError:
                pass
            finally:
                os.close(fd)
            ok, d = _disk_fault(t, srv, cfg, "No space left")
            return ok, "full 256 KiB tmpfs: " + d
        limit = 48 * 1024

        def small() -> None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        srv = t.serve(cfg, mnt, preexec=small)
        ok, d = _disk_fault(t, srv, cfg, "File too large")
        return ok, f"(no tmpfs: {r.stderr.strip()[:60]}) RLIMIT_FSIZE {limit} B: " + d


def check_hostile_input() -> tuple[bool, str]:
    with _Tmp() as t:
        cfg, state = t.config(), t.dir / "state"
        state.mkdir()
        (state / "journal.jsonl").write_text('[1, 2]\n{"event": "accepted", "trial_id": 5}\n"x"\n')
        try:
            srv = t.serve(cfg, state)
        except RuntimeError as exc:
            return False, f"journal with non-records: {exc}"
        deep = b"[" * 100_000 + b"]" * 100_000
        r1 = _send(srv.url, struct.pack(">I", len(deep)) + deep)["body"]["code"]
        wide = json.dumps({"v": 1, "type": "status", "body": {f"k{i}": 0 for i in range(130_000)}}).encode()
        host, port = pr.parse_url(srv.url)
        t0 = time.monotonic()
        with socket.create_connection((host, port), timeout=10) as s:
            for _ in range(5):
                s.sendall(struct.pack(">I", len(wide)) + wide)
                n = struct.unpack(">I", pr.recv_exact(s, 4))[0]
                pr.recv_exact(s, n)
        spent = time.monotonic() - t0
        srv.stop()
        err = srv.stderr()
        ok = r1 == "malformed" and n < 2000 and "Traceback" not in err and len(err) < 20_000
        return ok, (f"non-record journal lines skipped; 100 000-deep frame -> {r1}; 130 000 unknown keys -> "
                    f"a {n}-byte reply; server log {len(err)} bytes after 5 such frames in {spent:.1f} s, "
                    f"traceback: {'Traceback' in err}")


def check_killed_client_and_restart_in_reset() -> tuple[bool, str]:
    with _Tmp() as t:
        cfg, state, port = t.config(duration=3.0, reset_min=1.0, client_timeout=0.5), t.dir / "state", _free_port()
        srv = t.serve(cfg, state, port, factor=2.0)
        c = BenchClient(srv.url, poll_s=0.02)
        c.submit("kc:1", GAINS, PROFILE, 3.0)
        _wait(lambda: c.request("result", {"trial_id": "kc:1"})["state"] == "running")
        c.close()  # the client is killed; rerun after the client watchdog's time
        time.sleep(1.5)
        res = BenchClient(srv.url, poll_s=0.02).run_trial("kc:1", GAINS, PROFILE, 3.0)
        twice = _results(state)["kc:1"]
        # a server restart in the middle of the reset after a trial
        c = BenchClient(srv.url, poll_s=0.02, retries=60, max_backoff_s=0.2)
        c.submit("kc:2", GAINS, PROFILE, 1.0)
        _wait(lambda: c.request("result", {"trial_id": "kc:2"}).get("result"), 60)
        srv.kill()
        ticks = t.dir / "ticks.csv"
        srv = t.serve(cfg, state, port, factor=2.0, log=ticks)
        c.run_trial("kc:3", GAINS, PROFILE, 1.0)
        srv.stop()
        with open(ticks) as fh:
            rows = list(csv.DictReader(fh))
        i = next((i for i, r in enumerate(rows) if r["state"] == "running"), None)
        rs = [float(r["actual_s"]) for r in rows[:i or 0] if r["state"] == "resetting"]
        rest_s = rs[-1] - rs[0] if len(rs) > 1 else 0.0
        ok = res["status"] == "ok" and twice == 1 and rows[0]["state"] == "resetting" and rest_s >= 0.95
        return ok, (f"killed client's trial: {res['status']}, {twice} result(s) for its id; after a restart "
                    f"mid-reset the first state is {rows[0]['state']!r} and the next trial started after "
                    f"{rest_s:.2f} s of reset (reset_min_s 1.0)")


def check_all_failed_study() -> tuple[bool, str]:
    with _Tmp() as t:
        cfg = t.config(extra="kp_max = 10.0")
        srv = t.serve(cfg, t.dir / "state")
        out, _ = _tune(cfg, srv.url, t.dir / "s.db", 3)
        srv.stop()
        last = _last(out.stderr)
        ok = (out.returncode == 2 and "Traceback" not in out.stderr and "gain_limit" in last
              and "nothing is recommended" in last and "recommended" not in out.stdout)
        return ok, f"exit {out.returncode}: {last[:220]!r}"


def check_all_failed_sim_study() -> tuple[bool, str]:
    out = subprocess.run([PAMTUNE, "tune", "thesis-table1", "--objective", "rise_time", "--duration", "0.001",
                          "--budget", "4", "--batch", "4", "--optimizer", "random"],
                         capture_output=True, text=True, timeout=300)
    last = _last(out.stderr)
    ok = out.returncode == 2 and "Traceback" not in out.stderr and "nothing is recommended" in last
    return ok, f"exit {out.returncode}: {last[:200]!r}"


def check_bad_ports() -> tuple[bool, str]:
    with _Tmp() as t:
        cfg = t.config()
        base = [PAMTUNE, "bench", "serve", "--driver", "virtual", str(cfg), "--state-dir", str(t.dir / "s")]
        a = subprocess.run(base + ["--port", "99999"], capture_output=True, text=True, timeout=120)
        with socket.socket() as busy:
            busy.bind(("127.0.0.1", 0))
            busy.listen(1)
            b = subprocess.run(base + ["--port", str(busy.getsockname()[1])], capture_output=True, text=True,
                               timeout=120)
        ok = all(o.returncode == 2 and o.stderr.count("\n") == 1 and "Traceback" not in o.stderr for o in (a, b))
        return ok, f"--port 99999: exit {a.returncode} {a.stderr.strip()!r}; port in use: exit {b.returncode} {b.stderr.strip()!r}"


def check_closed_port() -> tuple[bool, str]:
    with _Tmp() as t:
        port = _free_port()
        c = BenchClient(f"tcp://127.0.0.1:{port}")
        try:
            c.status()
            return False, "a closed port answered?"
        except BenchUnavailable as exc:
            msg = str(exc)
        out, wall = _tune(t.config(), f"tcp://127.0.0.1:{port}", t.dir / "c.db", 3)
        ok = (c.stats["retries"] == 0 and "connection refused" in msg and out.returncode == 2
              and "no bench server at" in _last(out.stderr) and "Traceback" not in out.stderr)
        return ok, (f"client: {c.stats['retries']} retries, {msg!r}; pamtune tune exit {out.returncode} after "
                    f"{wall:.1f} s (start-up included): {_last(out.stderr)[:120]!r}")


CHECKS = [
    ("6", "idle and trickling connections do not lock clients out", check_lockout),
    ("7", "captured signed reset/abort/run are replays after a restart", check_replay_after_restart),
    ("8", "a journal line without its newline: nothing lost or run again after restarts", check_torn_newline),
    ("9", "disk full: fault latched, in status, pamtune tune fails clearly", check_disk_full),
    ("10", "non-record journal lines, 100 000-deep and 130 000-key frames", check_hostile_input),
    ("11", "killed client's trial not run twice; restart mid-reset waits until at rest",
     check_killed_client_and_restart_in_reset),
    ("12", "bench study with every trial failed: exit 2, reasons, nothing recommended", check_all_failed_study),
    ("12", "simulation study with no finite evaluation: exit 2, nothing recommended", check_all_failed_sim_study),
    ("16", "bench serve --port 99999 / a port in use: exit 2, one line", check_bad_ports),
    ("17", "tune --bench to a closed port fails fast, one line", check_closed_port),
]
