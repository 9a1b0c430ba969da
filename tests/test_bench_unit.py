"""Bench pieces in-process: offline bench (same state machine), abort-and-restore, UDP stream
watchdog, limits from the config, protocol, metrics = simulator objectives."""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from pamtune.bench import protocol as pr
from pamtune.bench.drivers import Driver, UdpAngleInput, ValveOutput
from pamtune.bench.metrics import trajectory_metrics
from pamtune.bench.safety import BenchLimits
from pamtune.bench.server import BenchServer, OfflineBench
from pamtune.errors import ConfigError
from pamtune.params import load_params


def mass_params(tmp_path, bench: str = "", y_max: float = 0.06) -> object:
    p = tmp_path / "m.toml"
    p.write_text(f'base = "thesis-table1"\n[bench]\nrate_hz = 200.0\ny_min = -0.02\ny_max = {y_max}\n' + bench
                 + '\n[bench.virtual]\nsensor = "capacitive"\n')
    return load_params(str(p))


def test_offline_bench_runs_the_server_state_machine(tmp_path):
    b = OfflineBench(mass_params(tmp_path), seed=1)
    res, exp_s, reset_s = b.run("t1", {"kp": 300.0, "ki": 200.0, "kd": 5.0}, [(0.0, 0.02)], 2.0)
    assert res["status"] == "ok" and b.server.state == "idle"
    assert 2.0 <= exp_s <= 2.0 + 2 * b.Ts
    assert reset_s >= b.server.limits.reset_min_s  # vented, waited until at rest
    t = np.array(res["trajectory"]["t"])
    np.testing.assert_allclose(np.diff(t), b.Ts, rtol=1e-9)
    m = trajectory_metrics(res["trajectory"], res["status"], 2.0)
    assert 0 < m["iae"] < 0.02 * 2.0
    assert set(res["variation"]) == {"supply_factor", "friction_factor", "start_offset"}
    # same id again: the stored result, not a second experiment
    n = b.server.counters["experiments"]
    res2, _, _ = b.run("t1", {"kp": 300.0, "ki": 200.0, "kd": 5.0}, [(0.0, 0.02)], 2.0)
    assert res2 is res and b.server.counters["experiments"] == n
    with pytest.raises(pr.ProtocolError) as e:
        b.run("t1", {"kp": 301.0, "ki": 200.0, "kd": 5.0}, [(0.0, 0.02)], 2.0)
    assert e.value.code == "conflict"


def test_abort_restores_known_good_gains_in_hold_mode(tmp_path):
    p = mass_params(tmp_path, 'on_abort = "hold"\ngood_kp = 200.0\ngood_ki = 100.0\ngood_kd = 2.0', y_max=0.025)
    b = OfflineBench(p, seed=2)
    srv = b.server
    srv._handle_run({"trial_id": "hot", "gains": {"kp": 5000.0, "ki": 4000.0, "kd": 0.0},
                     "profile": [[0.0, 0.02]], "duration_s": 2.0})
    while "hot" not in srv.results:
        b.step()
    assert srv.results["hot"]["status"] == "aborted:range"
    assert srv.state == "resetting" and srv._hold is not None
    pid, target = srv._hold
    assert (pid.kp, pid.ki, pid.kd) == (200.0, 100.0, 2.0) and target == srv.results["hot"]["y0"]
    ys = []
    while srv.state == "resetting":
        b.step()
        ys.append(b.driver.plant.y)
    assert srv.state == "idle"
    assert np.all(np.array(ys) <= srv.limits.y_max + 0.01)  # held with the good gains, no fault
    assert srv.fault_reason is None


class RecordingValves(ValveOutput):
    def __init__(self):
        self.log: list[tuple[float, float]] = []

    def set_duties(self, fill: float, exhaust: float) -> None:
        self.log.append((fill, exhaust))


def test_udp_angle_stream_stall_vents_and_latches(tmp_path):
    """A real UDP angle stream (the camera tracker's protocol) that stops mid-experiment."""
    from pamtune.sensing.stream import AngleStreamSender
    params = load_params("thesis-arm")
    valves = RecordingValves()
    pos = UdpAngleInput("127.0.0.1", 0)
    srv = BenchServer(params, Driver(valves, pos, "udp-test"), host=None, state_dir=None)
    stop = threading.Event()

    def send() -> None:
        with AngleStreamSender("127.0.0.1", pos.rx.port) as tx:
            while not stop.is_set():
                tx.send(83.0, 1.0, "ok")
                time.sleep(1 / 30)
    th = threading.Thread(target=send, daemon=True)
    th.start()
    try:
        # the stream must be flowing before the server starts: it starts with a reset, and a
        # sensor that has not spoken yet during that reset is (rightly) a stall
        deadline = time.monotonic() + 20
        while pos.read(0.0).age_s > 0.1 and time.monotonic() < deadline:
            time.sleep(0.02)
        srv.start()
        while srv.state == "resetting" and time.monotonic() < deadline:   # the start-up reset
            time.sleep(0.02)
        assert srv.state == "idle", (srv.state, srv.fault_reason)
        with srv.lock:
            srv._handle_run({"trial_id": "udp1", "gains": {"kp": 0.0, "ki": 0.0, "kd": 0.0},
                             "profile": [[0.0, 83.0]], "duration_s": 8.0})
        while srv.state != "running" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert srv.state == "running"
        stop.set()  # the tracker dies
        while srv.state != "fault" and time.monotonic() < deadline:
            srv.last_request_wall = time.monotonic()  # the client is alive; only the sensor stalled
            time.sleep(0.01)
        assert srv.state == "fault" and srv.fault_reason == "sensor_stall"
        assert srv.results["udp1"]["status"] == "aborted:sensor_stall"
        time.sleep(0.1)
        assert valves.log[-1] == (0.0, 1.0)  # vented, and kept vented
        srv._cmds.put(("reset", {}))  # the fault stays until reset; with no sensor it cannot finish a reset
    finally:
        stop.set()
        srv.stop()


def test_limits_from_config_and_errors(tmp_path):
    lim = BenchLimits.from_params(mass_params(tmp_path, "duty_max = 0.5\nkp_max = 3000.0"))
    assert lim.duty_max == 0.5 and lim.kp_max == 3000.0 and lim.y_max == 0.06
    body = {"gains": {"kp": 3001.0, "ki": 0.0, "kd": 0.0}, "profile": [[0.0, 0.02]], "duration_s": 1.0}
    assert lim.check_request(body) == "gain_limit"
    for bad, field in (("duty_max = 1.5", "bench.duty_max"), ("on_abort = 'pray'", "bench.on_abort"),
                       ("reset_max_s = 0.5", "bench.reset_max_s"), ("speed = 3", "bench.speed"),
                       ("latch_on = ['range', 'moon']", "bench.latch_on")):
        with pytest.raises(ConfigError) as e:
            BenchLimits.from_params(mass_params(tmp_path, bad))
        assert e.value.field == field


def test_server_refuses_remote_without_secret_and_short_secret(tmp_path):
    from pamtune.bench.drivers import VirtualDriver
    p = mass_params(tmp_path)
    with pytest.raises(ConfigError) as e:
        BenchServer(p, VirtualDriver(p), host="0.0.0.0", port=0, state_dir=None)
    assert e.value.field == "--host"
    with pytest.raises(ConfigError) as e:
        BenchServer(p, VirtualDriver(p), host="127.0.0.1", port=0, secret=b"short", state_dir=None)
    assert e.value.field == "secret"


def test_replay_guard_window_and_remembered_nonces():
    secret = b"k" * 20
    g = pr.ReplayGuard(secret, window_s=5.0)
    m = pr.make_message("status", {}, secret, now=1000.0)
    assert g.check(m, now=1001.0) == m["auth"]["nonce"]
    with pytest.raises(pr.ProtocolError) as e:
        g.check(m, now=1001.5)
    assert e.value.code == "replay"
    with pytest.raises(pr.ProtocolError) as e:
        g.check(pr.make_message("status", {}, secret, now=1000.0), now=1010.0)
    assert e.value.code == "unauthorised" and "timestamp" in e.value.message
    g2 = pr.ReplayGuard(secret, window_s=5.0)  # a restarted server that journalled a reset nonce
    r = pr.make_message("reset", {}, secret, now=1000.0)
    g2.remember(r["auth"]["nonce"], 1000.0)
    with pytest.raises(pr.ProtocolError) as e:
        g2.check(r, now=1001.0)
    assert e.value.code == "replay"
    with pytest.raises(pr.ProtocolError):
        pr.frame_length(b"\xff\xff\xff\xff")


def test_trajectory_metrics_use_the_simulator_objectives():
    from pamtune import objectives
    t = np.arange(0, 2.0, 0.01)
    y = 0.02 * (1 - np.exp(-t / 0.1))
    traj = {"t": t.tolist(), "y": y.tolist(), "setpoint": [0.02] * t.size}
    m = trajectory_metrics(traj, "ok", 2.0)
    iae = float(np.sum(np.abs(0.02 - y) * 0.01))
    assert m["iae"] == pytest.approx(iae)
    assert float(np.asarray(objectives.get("iae")(m))) == pytest.approx(iae)
    bad = trajectory_metrics(traj, "aborted:range", 2.0)
    assert math.isinf(bad["iae"]) and bad["status"] == 5
