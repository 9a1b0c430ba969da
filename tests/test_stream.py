"""UDP angle stream over loopback with real sockets."""
from __future__ import annotations

import logging
import math
import socket
import struct
import time

import pytest

from pamtune.errors import ConfigError
from pamtune.sensing import stream as st
from pamtune.sensing.stream import (
    AngleSample, AngleStreamReceiver, AngleStreamSender, decode, encode, parse_udp_url,
)


def _wait(rx, pred, timeout=2.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        s = rx.latest(wait_s=0.05)
        if pred(s):
            return s
    return rx.latest()


def test_encode_decode_roundtrip():
    s = AngleSample(7, 1.5e9, 123.25, 87.5, 0.75, "ambiguous", session=42, flags=1)
    data = encode(s)
    assert len(data) == st.SIZE == 48 and data[:4] == b"PAMA"
    d = decode(data)
    assert (d.seq, d.t_wall, d.t_mono, d.angle_deg, d.status, d.session, d.flags) == (7, 1.5e9, 123.25, 87.5, "ambiguous", 42, 1)
    assert d.confidence == pytest.approx(0.75)
    assert math.isnan(decode(encode(AngleSample(1, 0, 0, math.nan, 0, "lost"))).angle_deg)
    for bad in (b"", b"x" * 48, data[:-1], b"PAMA" + bytes([9]) + data[5:], data[:5] + bytes([77]) + data[6:]):
        with pytest.raises(ValueError):
            decode(bad)


def test_sender_receiver_latest_wins_and_drops_stale(caplog):
    with AngleStreamReceiver("127.0.0.1", 0) as rx, AngleStreamSender("127.0.0.1", rx.port) as tx:
        assert rx.latest() is None and rx.age_s() == math.inf
        tx.send(10.0, 0.9, "ok", seq=5)
        s = _wait(rx, lambda s: s is not None)
        assert s.seq == 5 and s.angle_deg == 10.0 and s.ok
        # out of order: 7 then 6 -> latest stays 7; a stale repeat of 5 is dropped too
        tx.send(12.0, 0.9, "ok", seq=7)
        tx.send(11.0, 0.9, "ok", seq=6)
        tx.send(10.0, 0.9, "ok", seq=5)
        s = _wait(rx, lambda s: rx.dropped_stale >= 2)
        assert s.seq == 7 and s.angle_deg == 12.0
        assert rx.dropped_stale == 2
        # malformed datagrams from a plain socket client: ignored with a warning
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with caplog.at_level(logging.WARNING, logger="pamtune.sensing.stream"):
            raw.sendto(b"hello", ("127.0.0.1", rx.port))
            raw.sendto(b"XXXX" + encode(AngleSample(8, 0, 0, 1, 1, "ok", session=tx.session))[4:], ("127.0.0.1", rx.port))
            s = _wait(rx, lambda s: rx.malformed >= 2)
        assert rx.malformed == 2 and s.seq == 7
        assert any("malformed" in r.message for r in caplog.records)
        # a hand-packed valid datagram from the raw client is accepted
        pkt = struct.pack(st.FORMAT, b"PAMA", 1, 1, 0, tx.session, 9, time.time(), time.monotonic(),
                          math.nan, 0.0, )
        raw.sendto(pkt, ("127.0.0.1", rx.port))
        s = _wait(rx, lambda s: s.seq == 9)
        assert s.seq == 9 and s.status == "lost" and math.isnan(s.angle_deg)
        raw.close()
        # age grows while nothing arrives (a stalled stream)
        a1 = rx.age_s()
        time.sleep(0.05)
        assert rx.age_s() > a1 and rx.age_s() >= 0.05


def test_restarted_sender_new_session_accepted():
    with AngleStreamReceiver() as rx:
        with AngleStreamSender("127.0.0.1", rx.port, session=1) as tx:
            tx.send(50.0, 1.0, "ok", seq=1000)
            assert _wait(rx, lambda s: s is not None).seq == 1000
        with AngleStreamSender("127.0.0.1", rx.port, session=2) as tx2:
            tx2.send(60.0, 1.0, "ok")  # seq restarts at 0
            s = _wait(rx, lambda s: s.session == 2)
            assert s.seq == 0 and s.angle_deg == 60.0
        # a late datagram of the old session is stale
        with AngleStreamSender("127.0.0.1", rx.port, session=1) as old:
            old.send(1.0, 1.0, "ok", seq=2000)
            _wait(rx, lambda s: rx.dropped_stale >= 1, timeout=0.5)
            assert rx.latest().session == 2 and rx.dropped_stale == 1


def test_send_result_and_auto_seq():
    from pamtune.sensing.vision import ColorTracker, TrackerConfig
    from pamtune.sensing.vision.synthetic import ArmScene, render_arm

    r = ColorTracker(TrackerConfig(link_lengths_px=(220, 200))).process(render_arm(ArmScene(), 45).image)
    with AngleStreamReceiver() as rx, AngleStreamSender("127.0.0.1", rx.port) as tx:
        tx.send_result(r)
        s = _wait(rx, lambda s: s is not None)
        assert s.seq == r.seq and s.angle_deg == pytest.approx(r.angle_deg) and s.t_wall == r.timestamp
        assert tx.send(1.0, 1.0, "ok").seq == r.seq + 1


def test_parse_udp_url():
    assert parse_udp_url("udp://127.0.0.1:5005") == ("127.0.0.1", 5005)
    assert parse_udp_url("localhost:9") == ("localhost", 9)
    for bad in ("tcp://a:1", "udp://host", "udp://:5", "udp://h:99999", "udp://h:x"):
        with pytest.raises(ConfigError):
            parse_udp_url(bad)
    with pytest.raises(ConfigError):
        encode(AngleSample(1, 0, 0, 0, 0, "weird"))
