"""UDP angle stream: the camera tracker publishes joint-angle samples, the bench server reads them.

Datagram format (version 1), 48 bytes, little-endian, ``struct`` format ``"<4sBBHIQdddf"``:

======  ======  =========================================================================
offset  type    field
======  ======  =========================================================================
0       4s      magic ``b"PAMA"``
4       u8      version (1)
5       u8      status: 0 ok, 1 lost, 2 ambiguous, 3 no_frame
6       u16     flags: bit 0 = angle is Kalman-filtered
8       u32     session id (random per sender; a new session restarts the seq order)
12      u64     seq (increases by one per frame)
20      f64     t_wall: sender's ``time.time()`` at capture (s)
28      f64     t_mono: sender's ``time.monotonic()`` at capture (s; same-host use only)
36      f64     angle_deg: interior elbow angle, 0..180 (NaN unless status is ok)
44      f32     confidence, 0..1
======  ======  =========================================================================

Semantics: *latest value wins*.  :meth:`AngleStreamReceiver.latest` drains the socket without
blocking and returns the sample with the highest seq of the current session; stale and
out-of-order datagrams are dropped, malformed ones ignored with a logged warning.  The age of
the latest sample (receiver's monotonic clock since it arrived) lets a bench watchdog detect a
stalled stream::

    rx = AngleStreamReceiver("127.0.0.1", 5005)
    s = rx.latest()
    if s is None or rx.age_s() > 0.1 or s.status != "ok":
        ...  # no fresh valid angle: hold / stop the valves

Loopback (127.0.0.1) is what the tests use; any reachable host works.
"""
from __future__ import annotations

import logging
import math
import os
import select
import socket
import struct
import time
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError

log = logging.getLogger(__name__)

MAGIC = b"PAMA"
VERSION = 1
FORMAT = "<4sBBHIQdddf"
SIZE = struct.calcsize(FORMAT)  # 48
STATUS_CODES = {"ok": 0, "lost": 1, "ambiguous": 2, "no_frame": 3}
STATUS_NAMES = {v: k for k, v in STATUS_CODES.items()}
FLAG_FILTERED = 1


@dataclass(frozen=True)
class AngleSample:
    """One decoded datagram.

    Attributes
    ----------
    seq : int
        Sequence number.
    t_wall, t_mono : float
        Sender's capture times (``time.time()``, ``time.monotonic()``), s.
    angle_deg : float
        Elbow angle (NaN unless ``status == "ok"``).
    confidence : float
        0..1.
    status : str
        ``"ok"``, ``"lost"``, ``"ambiguous"`` or ``"no_frame"``.
    session : int
        Sender session id.
    flags : int
        Bit field (bit 0: filtered angle).
    received_mono : float
        Receiver's ``time.monotonic()`` when the datagram was read (NaN before reception).
    """

    seq: int
    t_wall: float
    t_mono: float
    angle_deg: float
    confidence: float
    status: str
    session: int = 0
    flags: int = 0
    received_mono: float = math.nan

    @property
    def ok(self) -> bool:
        """True when the angle is valid."""
        return self.status == "ok"


def encode(sample: AngleSample) -> bytes:
    """Pack a sample into one 48-byte datagram."""
    if sample.status not in STATUS_CODES:
        raise ConfigError("status", sample.status, ", ".join(STATUS_CODES))
    return struct.pack(FORMAT, MAGIC, VERSION, STATUS_CODES[sample.status], int(sample.flags) & 0xFFFF,
                       int(sample.session) & 0xFFFFFFFF, int(sample.seq), float(sample.t_wall),
                       float(sample.t_mono), float(sample.angle_deg), float(sample.confidence))


def decode(data: bytes, received_mono: float = math.nan) -> AngleSample:
    """Unpack one datagram.

    Raises
    ------
    ValueError
        Wrong size, magic, version or status code.
    """
    if len(data) != SIZE:
        raise ValueError(f"datagram of {len(data)} bytes, expected {SIZE}")
    magic, ver, st, flags, session, seq, tw, tm, ang, conf = struct.unpack(FORMAT, data)
    if magic != MAGIC:
        raise ValueError(f"bad magic {magic!r}")
    if ver != VERSION:
        raise ValueError(f"unsupported version {ver}")
    if st not in STATUS_NAMES:
        raise ValueError(f"bad status code {st}")
    return AngleSample(int(seq), tw, tm, ang, conf, STATUS_NAMES[st], int(session), int(flags), received_mono)


def parse_udp_url(url: str, field: str = "--stream") -> tuple[str, int]:
    """``"udp://HOST:PORT"`` (or ``"HOST:PORT"``) -> ``(host, port)``.

    Raises
    ------
    pamtune.errors.ConfigError
        For anything else.
    """
    allowed = "udp://HOST:PORT, e.g. udp://127.0.0.1:5005"
    s = str(url)
    if s.startswith("udp://"):
        s = s[6:]
    elif "://" in s:
        raise ConfigError(field, url, allowed)
    host, sep, port = s.rpartition(":")
    if not sep or not host or not port.isdigit() or not (0 < int(port) < 65536):
        raise ConfigError(field, url, allowed)
    return host.strip("[]"), int(port)


class AngleStreamSender:
    """Send angle samples as UDP datagrams.

    Parameters
    ----------
    host : str
        Destination host (e.g. ``"127.0.0.1"``).
    port : int
        Destination port.
    session : int, optional
        Session id (default: random).
    """

    def __init__(self, host: str, port: int, session: int | None = None) -> None:
        self.addr = (host, int(port))
        info = socket.getaddrinfo(host, int(port), type=socket.SOCK_DGRAM)
        self.sock = socket.socket(info[0][0], socket.SOCK_DGRAM)
        self.addr = info[0][4]
        self.session = int.from_bytes(os.urandom(4), "little") if session is None else int(session)
        self._seq = 0
        self.sent = 0
        self.errors = 0

    def send(self, angle_deg: float, confidence: float, status: str, seq: int | None = None,
             t_wall: float | None = None, t_mono: float | None = None, filtered: bool = False) -> AngleSample:
        """Send one sample; returns what was sent.  Network errors are counted, not raised."""
        if seq is None:
            seq = self._seq
        self._seq = int(seq) + 1
        s = AngleSample(int(seq), time.time() if t_wall is None else t_wall,
                        time.monotonic() if t_mono is None else t_mono, float(angle_deg),
                        float(confidence), status, self.session, FLAG_FILTERED if filtered else 0)
        try:
            self.sock.sendto(encode(s), self.addr)
            self.sent += 1
        except OSError as exc:  # e.g. ECONNREFUSED from a previous datagram, no route
            self.errors += 1
            if self.errors in (1, 10, 100) or self.errors % 1000 == 0:
                log.warning("angle stream to %s:%s: send failed (%s); %d failures", *self.addr[:2], exc, self.errors)
        return s

    def send_result(self, result: Any, filtered: bool = False) -> AngleSample:
        """Send a :class:`pamtune.sensing.vision.TrackResult` (duck-typed)."""
        return self.send(result.angle_deg, result.confidence, result.status, seq=result.seq,
                         t_wall=result.timestamp, t_mono=result.t_mono, filtered=filtered)

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()

    def __enter__(self) -> "AngleStreamSender":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class AngleStreamReceiver:
    """Receive angle samples; ``latest()`` never blocks (unless asked to wait).

    Parameters
    ----------
    host : str
        Local address to bind (``"127.0.0.1"`` for loopback, ``"0.0.0.0"`` for all).
    port : int
        Local port; 0 picks a free one (read it back from :attr:`port`).

    Attributes
    ----------
    received, dropped_stale, malformed : int
        Counters of accepted, stale/out-of-order and malformed datagrams.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        info = socket.getaddrinfo(host, int(port), type=socket.SOCK_DGRAM)
        self.sock = socket.socket(info[0][0], socket.SOCK_DGRAM)
        self.sock.bind(info[0][4])
        self.sock.setblocking(False)
        self.host, self.port = self.sock.getsockname()[:2]
        self._latest: AngleSample | None = None
        self._retired: set[int] = set()
        self.received = 0
        self.dropped_stale = 0
        self.malformed = 0

    def _drain(self) -> None:
        while True:
            try:
                data, _ = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # pragma: no cover - e.g. ICMP errors on some platforms
                log.warning("angle stream: receive error %s", exc)
                return
            now = time.monotonic()
            try:
                s = decode(data, now)
            except (ValueError, struct.error) as exc:
                self.malformed += 1
                if self.malformed <= 10 or self.malformed % 1000 == 0:
                    log.warning("angle stream: ignoring malformed datagram (%s); %d so far", exc, self.malformed)
                continue
            cur = self._latest
            if cur is not None and s.session != cur.session:
                if s.session in self._retired:
                    self.dropped_stale += 1
                    continue
                self._retired.add(cur.session)  # a restarted sender: new seq order
            elif cur is not None and s.seq <= cur.seq:
                self.dropped_stale += 1
                continue
            self._latest = s
            self.received += 1

    def latest(self, wait_s: float = 0.0) -> AngleSample | None:
        """The newest sample (highest seq of the current session), or ``None`` if none yet.

        Parameters
        ----------
        wait_s : float
            If > 0 and no new datagram is pending, wait up to this long for one.
        """
        before = self._latest
        self._drain()
        if wait_s > 0 and self._latest is before:
            deadline = time.monotonic() + wait_s
            while self._latest is before:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                r, _, _ = select.select([self.sock], [], [], left)
                if r:
                    self._drain()
        return self._latest

    def age_s(self, now: float | None = None) -> float:
        """Seconds since the latest sample arrived (receiver's monotonic clock); inf if none.

        Reads pending datagrams first, so it is current even without a :meth:`latest` call.
        """
        self._drain()
        if self._latest is None:
            return math.inf
        return (time.monotonic() if now is None else now) - self._latest.received_mono

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()

    def __enter__(self) -> "AngleStreamReceiver":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
