"""Bench server and client on loopback, with real processes and real sockets.

Every server here is ``pamtune bench serve --driver virtual`` in its own process, faster than
real time; clients are ``pamtune tune --bench`` processes or :class:`BenchClient` in the test.
Faults are injected for real: SIGKILL of either side, a TCP proxy that drops and garbles frames,
hand-made hostile frames, SIGUSR1 (the virtual driver's sensor-stall drill).
"""
from __future__ import annotations

import csv
import json
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from pamtune.bench import protocol as pr
from pamtune.bench.client import BenchClient, BenchEvaluator, BenchRefused
from pamtune.bench.server import Journal

PAMTUNE = [str(Path(sys.executable).with_name("pamtune"))]

CONFIG = """\
base = "thesis-table1"
[scenario]
duration_s = {duration}
[bench]
rate_hz = 100.0
reset_min_s = 0.3
rest_window_s = 0.1
y_min = -0.02
y_max = {y_max}
max_duration_s = 20.0
duty_max = {duty_max}
client_timeout_s = {client_timeout}
[bench.virtual]
sensor = "capacitive"
"""
SECRET = b"0123456789abcdef-test-secret"
GAINS = {"kp": 300.0, "ki": 200.0, "kd": 5.0}
PROFILE = [(0.0, 0.02)]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_config(tmp: Path, duration: float = 1.0, duty_max: float = 1.0, client_timeout: float = 3.0,
                 y_max: float = 0.1) -> Path:
    p = tmp / "bench.toml"
    p.write_text(CONFIG.format(duration=duration, duty_max=duty_max, client_timeout=client_timeout, y_max=y_max))
    return p


class Server:
    """A ``pamtune bench serve`` process."""

    def __init__(self, cfg: Path, state: Path, port: int, secret: Path | None = None, factor: float = 10.0,
                 log: Path | None = None, extra: tuple[str, ...] = ()):
        cmd = PAMTUNE + ["bench", "serve", "--driver", "virtual", str(cfg), "--port", str(port), "--json",
                         "--state-dir", str(state), "--realtime-factor", str(factor), "--seed", "3",
                         "--log-level", "WARNING", *extra]
        if secret is not None:
            cmd += ["--secret-file", str(secret)]
        if log is not None:
            cmd += ["--log", str(log)]
        self.stderr_path = state.parent / f"server-{port}-{time.monotonic_ns()}.err"
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=open(self.stderr_path, "w"), text=True)
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("server did not start: " + self.stderr_path.read_text())
        self.info = json.loads(line)
        self.url = self.info["listening"]

    def stderr(self) -> str:
        return self.stderr_path.read_text()

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(10)

    def stop(self) -> dict:
        self.proc.send_signal(signal.SIGTERM)
        out, _ = self.proc.communicate(timeout=20)
        assert self.proc.returncode == 0, self.stderr()
        return json.loads(out.strip().splitlines()[-1])


@pytest.fixture
def cleanup():
    procs: list[subprocess.Popen] = []
    yield procs
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait(10)


def start(cleanup, *a, **kw) -> Server:
    s = Server(*a, **kw)
    cleanup.append(s.proc)
    return s


def results_by_id(state: Path) -> Counter:
    return Counter(r["trial_id"] for r in Journal.load(state / "journal.jsonl") if r.get("event") == "result")


def wait_for(pred, timeout_s: float = 60.0, step: float = 0.05):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(step)
    raise AssertionError("condition not reached")


def study_trials(db: Path) -> list[tuple[str, float]]:
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    names = optuna.get_all_study_names(f"sqlite:///{db}")
    assert len(names) == 1
    st = optuna.load_study(study_name=names[0], storage=f"sqlite:///{db}")
    out = []
    for t in st.get_trials(deepcopy=False):
        a = t.user_attrs.get("pamtune") or {}
        if t.state.name == "COMPLETE" or a:
            out.append((a.get("trial_id"), a.get("cost")))
    return out


# ---- a study through the CLI, and the loop's timing log ------------------------------------------

def test_cli_study_client_killed_and_resumed_tick_log(tmp_path, cleanup):
    """``pamtune tune --bench``: kill the client mid-study, run the same command again; every
    study trial ran exactly once on the bench; the loop logged every tick on absolute deadlines."""
    cfg = write_config(tmp_path)
    state, ticks = tmp_path / "state", tmp_path / "ticks.csv"
    srv = start(cleanup, cfg, state, 0, log=ticks)
    db = tmp_path / "study.db"
    cmd = PAMTUNE + ["tune", str(cfg), "--bench", srv.url, "--optimizer", "random", "--budget", "6",
                     "--study", str(db), "--json"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cleanup.append(p)
    wait_for(lambda: sum(results_by_id(state).values()) >= 2, 90)
    p.kill()
    p.wait(10)
    assert sum(results_by_id(state).values()) < 6
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["evaluations"] == 6 and res["replayed"] >= 1 and res["noisy"] is True
    ids = [t for t, _ in study_trials(db)]
    assert len(ids) == 6 and len(set(ids)) == 6
    # each study trial ran exactly once: a trial whose result the killed client never stored is
    # replayed from the server's journal, not run again
    assert results_by_id(state) == Counter({t: 1 for t in ids})
    st = BenchClient(srv.url).status()
    assert st["counters"]["experiments"] == 6 and st["driver"] == "virtual"
    stats = srv.stop()
    assert stats["stopped"] and stats["counters"]["ticks"] > 0
    # every tick is logged, on absolute deadlines k * Ts (late ticks skip deadlines, counted)
    with open(ticks) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == stats["counters"]["ticks"]
    ks = np.array([int(r["k"]) for r in rows])
    dl = np.array([float(r["deadline_s"]) for r in rows])
    act = np.array([float(r["actual_s"]) for r in rows])
    skipped = np.array([int(r["skipped"]) for r in rows])
    Ts = 1.0 / 100.0
    np.testing.assert_allclose(np.diff(dl), np.diff(ks) * Ts, atol=1e-5)
    np.testing.assert_array_equal(np.diff(ks), 1 + skipped[1:])  # a skip is logged on the next tick
    assert np.all(act >= dl - 1e-6)  # never early
    assert skipped.sum() == stats["counters"]["skipped"]
    running = [r for r in rows if r["state"] == "running"]
    assert {r["trial_id"] for r in running} == set(ids)
    assert all(float(r["dt_s"]) > 0 for r in running)  # the PID got the measured, positive dt


# ---- crash of either side -------------------------------------------------------------------------

def test_server_killed_mid_trial_and_restarted(tmp_path, cleanup):
    cfg = write_config(tmp_path, duration=3.0)
    state, port = tmp_path / "state", free_port()
    srv = start(cleanup, cfg, state, port, factor=5.0)
    ev = BenchEvaluator(srv.url, str(cfg), "iae", timeout_s=0.5, retries=60, poll_s=0.02, max_backoff_s=0.2)
    X = np.array([[300.0, 200.0, 5.0], [400.0, 100.0, 4.0], [250.0, 300.0, 6.0]])
    ids = ["crash:a", "crash:b", "crash:c"]
    box: dict = {}
    th = threading.Thread(target=lambda: box.setdefault("res", ev.evaluate(X, ids)))
    th.start()
    c = BenchClient(srv.url, timeout_s=1.0)
    wait_for(lambda: c.request("status").get("trial") == "crash:b")  # second trial running
    c.close()
    srv.kill()
    time.sleep(0.3)
    srv2 = start(cleanup, cfg, state, port, factor=5.0)
    th.join(120)
    assert not th.is_alive()
    res = box["res"]
    assert np.all(res.status == 0) and np.all(np.isfinite(res.costs))
    counts = results_by_id(state)
    assert counts == Counter({"crash:a": 1, "crash:b": 1, "crash:c": 1})  # none lost, none twice
    recs = Journal.load(state / "journal.jsonl")
    assert any(r.get("event") == "interrupted" and r["trial_id"] == "crash:b" for r in recs)
    st = BenchClient(srv2.url).status()
    assert st["stored_results"] == 3 and st["state"] in ("idle", "resetting")
    srv2.stop()


# ---- network faults -------------------------------------------------------------------------------

class FaultyProxy:
    """A TCP proxy that, per client->server frame, passes, drops the request, drops the reply or
    garbles the request or the reply (bytes flipped inside the JSON), in a fixed cycle."""

    CYCLE = ("pass", "drop_req", "pass", "garble_req", "pass", "drop_reply", "pass", "garble_reply", "pass", "pass")

    def __init__(self, target: tuple[str, int]):
        self.target = target
        self.ls = socket.socket()
        self.ls.bind(("127.0.0.1", 0))
        self.ls.listen(16)
        self.url = f"tcp://127.0.0.1:{self.ls.getsockname()[1]}"
        self.n = 0
        self.actions = Counter()
        self.lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    def _next(self) -> str:
        with self.lock:
            a = self.CYCLE[self.n % len(self.CYCLE)]
            self.n += 1
            self.actions[a] += 1
            return a

    @staticmethod
    def _garble(frame: bytes) -> bytes:
        b = bytearray(frame)
        for i in (len(b) // 2, len(b) // 2 + 7, len(b) - 3):
            b[i] ^= 0x5A
        return bytes(b)

    def _accept(self) -> None:
        while True:
            try:
                c, _ = self.ls.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(c,), daemon=True).start()

    def _serve(self, c: socket.socket) -> None:
        s = socket.create_connection(self.target)
        try:
            while True:
                h = pr.recv_exact(c, 4)
                req = h + pr.recv_exact(c, struct.unpack(">I", h)[0])
                act = self._next()
                if act == "drop_req":
                    continue  # the client times out and retries on a new connection
                s.sendall(self._garble(req) if act == "garble_req" else req)
                h2 = pr.recv_exact(s, 4)
                rep = h2 + pr.recv_exact(s, struct.unpack(">I", h2)[0])
                if act == "drop_reply":
                    continue
                c.sendall(self._garble(rep) if act == "garble_reply" else rep)
        except (OSError, ConnectionError):
            pass
        finally:
            c.close()
            s.close()


def test_dropped_and_garbled_messages(tmp_path, cleanup):
    cfg = write_config(tmp_path)
    sf = tmp_path / "secret"
    sf.write_bytes(SECRET)
    state = tmp_path / "state"
    srv = start(cleanup, cfg, state, 0, secret=sf)
    proxy = FaultyProxy((srv.info["host"], srv.info["port"]))
    ev = BenchEvaluator(proxy.url, str(cfg), "iae", secret=SECRET, timeout_s=0.3, retries=40, poll_s=0.02,
                        max_backoff_s=0.1)
    X = np.array([[300.0, 200.0, 5.0], [350.0, 150.0, 5.0], [250.0, 250.0, 4.0], [320.0, 180.0, 6.0]])
    ids = [f"net:{i}" for i in range(len(X))]
    res = ev.evaluate(X, ids)
    assert np.all(res.status == 0), res.info
    assert all(proxy.actions[a] >= 1 for a in ("drop_req", "garble_req", "drop_reply", "garble_reply"))
    assert ev.client.stats["retries"] >= 4
    assert results_by_id(state) == Counter({t: 1 for t in ids})
    st = BenchClient(srv.url, secret=SECRET).status()
    rejected = st["counters"]["rejected"]
    assert sum(rejected.get(k, 0) for k in ("malformed", "unauthorised", "schema")) >= 1
    assert st["counters"]["experiments"] == 4
    srv.stop()


# ---- security -------------------------------------------------------------------------------------

def _raw(url: str, frame: bytes, read: bool = True) -> dict | None:
    host, port = pr.parse_url(url)
    with socket.create_connection((host, port), timeout=5) as s:
        s.sendall(frame)
        if not read:
            return None
        return pr.recv_frame(s, 1 << 30)


def test_security_rejections_never_stop_the_loop(tmp_path, cleanup):
    cfg = write_config(tmp_path)
    sf = tmp_path / "secret"
    sf.write_bytes(SECRET)
    srv = start(cleanup, cfg, tmp_path / "state", 0, secret=sf)
    ok = BenchClient(srv.url, secret=SECRET)
    ticks0 = ok.status()["counters"]["ticks"]
    # wrong secret: refused, not retried forever
    with pytest.raises(BenchRefused) as e:
        BenchClient(srv.url, secret=b"another-secret-of-16+bytes", retries=1).status()
    assert e.value.code == "unauthorised"
    # unsigned
    r = _raw(srv.url, pr.encode_frame(pr.make_message("status", {})))
    assert r["type"] == "error" and r["body"]["code"] == "unauthorised"
    # replayed: the same signed frame twice
    frame = pr.encode_frame(pr.make_message("status", {}, SECRET))
    assert _raw(srv.url, frame)["type"] == "reply"
    r = _raw(srv.url, frame)
    assert r["type"] == "error" and r["body"]["code"] == "replay"
    # oversized: refused from the header alone, connection closed
    r = _raw(srv.url, struct.pack(">I", pr.MAX_FRAME_BYTES + 1) + b"{}")
    assert r["body"]["code"] == "oversized"
    # malformed JSON, schema violations (negative gain, unknown field, bad trial id)
    bad = b"{not json"
    assert _raw(srv.url, struct.pack(">I", len(bad)) + bad)["body"]["code"] == "malformed"
    for body in ({"trial_id": "x", "gains": {"kp": -1.0, "ki": 0.0, "kd": 0.0}, "profile": [[0, 0.02]], "duration_s": 1.0},
                 {"trial_id": "x", "gains": GAINS, "profile": [[0, 0.02]], "duration_s": 1.0, "evil": 1},
                 {"trial_id": "a b/c", "gains": GAINS, "profile": [[0, 0.02]], "duration_s": 1.0}):
        r = _raw(srv.url, pr.encode_frame(pr.make_message("run", body, SECRET)))
        assert r["type"] == "error" and r["body"]["code"] == "schema", r
    # a tampered signed message (body changed after signing)
    m = pr.make_message("run", {"trial_id": "t1", "gains": GAINS, "profile": [[0, 0.02]], "duration_s": 1.0}, SECRET)
    m["body"]["gains"] = {"kp": 1e6, "ki": 0.0, "kd": 0.0}
    assert _raw(srv.url, pr.encode_frame(m))["body"]["code"] == "unauthorised"
    # a half-sent frame and a dropped connection
    _raw(srv.url, struct.pack(">I", 100) + b"{", read=False)
    # too many open connections: idle unauthenticated ones are evicted to admit new ones (cap 16)
    ok.close()
    host, port = pr.parse_url(srv.url)
    import select
    held = [socket.create_connection((host, port), timeout=5) for _ in range(20)]
    closed: set = set()
    t_end = time.monotonic() + 20
    while len(closed) < 4 and time.monotonic() < t_end:
        r, _, _ = select.select([h for h in held if h not in closed], [], [], 0.5)
        closed.update(h for h in r if h.recv(1) == b"")
    assert len(closed) >= 4  # connections over the cap: the idlest unauthenticated ones were evicted
    for h in held:
        h.close()
    # the loop kept running and a proper trial still works
    st = ok.status()
    assert st["counters"]["ticks"] > ticks0 and st["state"] in ("idle", "resetting")
    rej = st["counters"]["rejected"]
    for code in ("unauthorised", "replay", "oversized", "malformed", "schema"):
        assert rej.get(code, 0) >= 1, rej
    assert st["counters"]["evicted"] >= 4
    res = ok.run_trial("sec:ok", GAINS, PROFILE, 1.0)
    assert res["status"] == "ok"
    err = srv.stderr()
    assert "rejected message" in err and "replay" in err and "oversized" in err  # clear logged errors
    srv.stop()


def test_non_loopback_needs_a_secret(tmp_path):
    cfg = write_config(tmp_path)
    out = subprocess.run(PAMTUNE + ["bench", "serve", "--driver", "virtual", str(cfg), "--host", "0.0.0.0",
                                    "--port", "0", "--state-dir", str(tmp_path / "s")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "--host" in out.stderr and "secret" in out.stderr


# ---- safety ---------------------------------------------------------------------------------------

def test_safety_limits_enforced_by_the_server(tmp_path, cleanup):
    cfg = write_config(tmp_path, duty_max=0.4, y_max=0.03)  # at duty 0.4 the mass can reach ~41 mm
    # x2 only: a late tick on a loaded machine holds the valve open for (lateness x factor) plant seconds
    srv = start(cleanup, cfg, tmp_path / "state", 0, factor=2.0, log=tmp_path / "ticks.csv")
    c = BenchClient(srv.url, timeout_s=2.0)
    ok = c.run_trial("safe:ok", GAINS, [(0.0, 0.01)], 1.5)  # peaks about 0.02 < y_max
    tr = ok["trajectory"]
    assert ok["status"] == "ok", (max(tr["y"]), min(tr["y"]), c.status())
    assert max(tr["duty_fill"]) <= 0.4 + 1e-12 and max(tr["duty_exh"]) <= 0.4 + 1e-12  # duty limit
    assert max(tr["duty_fill"]) > 0.39  # it was reached (the step saturates the PID)
    assert tr["t"][-2] < 1.5 <= tr["t"][-1]  # ended at the first tick at or after the requested length
    lim = c.status()["limits"]
    # gains above the limit: refused without running
    r = c.run_trial("safe:gain", {"kp": lim["kp_max"] * 2, "ki": 0.0, "kd": 0.0}, PROFILE, 1.0)
    assert r["status"] == "aborted:gain_limit" and r["trajectory"] == {}
    r = c.run_trial("safe:long", GAINS, PROFILE, 15.0 + lim["max_duration_s"])
    assert r["status"] == "aborted:duration" and r["trajectory"] == {}
    r = c.run_trial("safe:sp", GAINS, [(0.0, lim["y_max"] + 0.01)], 1.0)
    assert r["status"] == "aborted:setpoint_range"
    # gains that overshoot past the position range: aborted at the limit and vented, not latched
    r = c.run_trial("safe:range", {"kp": 5000.0, "ki": 4000.0, "kd": 0.0}, [(0.0, 0.028)], 1.5)
    assert r["status"] == "aborted:range"
    y = np.array([v for v in r["trajectory"]["y"]])
    assert np.all((y >= lim["y_min"]) & (y <= lim["y_max"]))  # recorded up to the tick that tripped
    assert c.status()["state"] != "fault"
    stats = srv.stop()
    with open(tmp_path / "ticks.csv") as fh:
        rows = list(csv.DictReader(fh))
    trip = [i for i, row in enumerate(rows) if row["safety"] == "range"]
    assert trip and not (lim["y_min"] <= float(rows[trip[0]]["y"]) <= lim["y_max"])
    assert float(rows[trip[0]]["duty_fill"]) == 0.0 and float(rows[trip[0]]["duty_exh"]) == 1.0  # vented at once
    assert all(float(r["duty_fill"]) <= 0.4 + 1e-9 for r in rows)
    assert stats["counters"]["aborts"] >= 1


def test_sensor_stall_watchdog_vents_and_latches(tmp_path, cleanup):
    cfg = write_config(tmp_path, duration=6.0)
    state, port = tmp_path / "state", free_port()
    srv = start(cleanup, cfg, state, port, factor=5.0, log=tmp_path / "ticks.csv")
    c = BenchClient(srv.url, timeout_s=2.0, poll_s=0.02)
    c.submit("stall:1", GAINS, PROFILE, 6.0)
    wait_for(lambda: c.request("result", {"trial_id": "stall:1"})["state"] == "running")
    srv.proc.send_signal(signal.SIGUSR1)  # the sensor stream stops
    r = wait_for(lambda: c.request("result", {"trial_id": "stall:1"}).get("result"), 30)
    assert r["status"] == "aborted:sensor_stall"
    st = c.status()
    assert st["state"] == "fault" and "sensor_stall" in st["fault"]
    with pytest.raises(BenchRefused) as e:
        c.submit("stall:2", GAINS, PROFILE, 1.0)
    assert e.value.code == "fault"
    # a latched fault survives a server restart
    srv.kill()
    srv = start(cleanup, cfg, state, port, factor=5.0)
    st = c.status()
    assert st["state"] == "fault" and "restart" in st["fault"]
    # explicit reset clears it (through the CLI, as an operator would)
    out = subprocess.run(PAMTUNE + ["bench", "reset", srv.url, "--json"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    wait_for(lambda: c.status()["state"] == "idle", 30)
    assert c.run_trial("stall:2", GAINS, PROFILE, 1.0)["status"] == "ok"
    srv.stop()
    # the tick log of the first server: from the trip on, the valves were vented
    with open(tmp_path / "ticks.csv") as fh:
        rows = list(csv.DictReader(fh))
    i = next(i for i, row in enumerate(rows) if row["safety"] == "sensor_stall")
    assert all(float(row["duty_fill"]) == 0.0 and float(row["duty_exh"]) == 1.0 for row in rows[i:])
    assert all(row["state"] in ("running", "fault") for row in rows[i:])


def test_client_stall_aborts_and_rerun_on_request(tmp_path, cleanup):
    """With ``on_client_stall = "abort"`` a silent client's experiment is aborted and vented, and
    runs again when asked (the default, ``"finish"``, is tested in test_bench_faults.py)."""
    cfg = write_config(tmp_path, duration=30.0, client_timeout=0.5)
    cfg.write_text(cfg.read_text().replace("[bench.virtual]", 'on_client_stall = "abort"\n[bench.virtual]'))
    state = tmp_path / "state"
    srv = start(cleanup, cfg, state, 0, factor=2.0)
    c = BenchClient(srv.url, timeout_s=2.0)
    c.submit("cs:1", GAINS, PROFILE, 10.0)
    c.close()
    time.sleep(2.0)  # silent client: the server aborts and vents (not latched)
    r = c.request("result", {"trial_id": "cs:1"})
    assert r["state"] == "retry" and r["result"]["status"] == "aborted:client_stall"
    assert c.status()["state"] != "fault"
    # the client asks again: the trial runs again (a client-stall abort is not a result)
    assert c.submit("cs:1", GAINS, PROFILE, 10.0)["state"] in ("queued", "running")
    wait_for(lambda: c.status()["trial"] == "cs:1", 30)
    c.abort()
    r = wait_for(lambda: c.request("result", {"trial_id": "cs:1"}).get("result"), 30)
    assert r["status"] == "aborted:client_abort"
    srv.stop()
