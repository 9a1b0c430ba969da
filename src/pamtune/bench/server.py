"""The bench server: a fixed-rate control loop in its own thread, a TCP request server beside it.

Threads
-------
* **control** (:meth:`BenchServer._loop`): sleeps to absolute deadlines ``t0 + k Ts`` (on an
  overrun it skips the missed deadlines and counts them), reads the sensor, runs the safety
  checks and the state machine, feeds the :class:`pamtune.control.pid.PID` the *measured*
  ``dt``, commands the valves, logs the tick. It never waits on the network or the disk: requests
  reach it through a queue, finished results leave through another.
* **journal** (:class:`Journal`): appends every accepted request and every result to
  ``STATE_DIR/journal.jsonl`` and fsyncs; a result becomes visible to clients only once durable.
* **network** (``socketserver.ThreadingTCPServer``, one thread per connection): reads frames,
  validates, authenticates, answers from the shared state under a short lock.

States: ``idle`` (vented), ``running`` (an experiment), ``resetting`` (vent, wait until at rest;
``hold`` on abort if configured), ``fault`` (latched, vented, until a ``reset`` request).
A ``run`` request that arrives while the bench resets (or runs another trial) is queued (one
deep): the client gets the previous result as soon as its experiment ends and can compute the
next point while the load comes to rest.

Idempotency: a trial id with a stored result returns that result (same request content; a
different content with a reused id is a ``conflict``). A trial interrupted by a server crash has
no result and runs when requested again; a trial aborted because the client went silent
(``aborted:client_stall``) is stored but re-runs on a new request from the client.
"""
from __future__ import annotations

import csv
import json
import logging
import math
import os
import queue
import socket
import socketserver
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..control.pid import PID
from ..errors import ConfigError
from . import protocol as pr
from .drivers import Driver, Reading
from .safety import BenchLimits, SafetyMonitor

log = logging.getLogger("pamtune.bench.server")

TICK_FIELDS = ["k", "deadline_s", "actual_s", "dt_s", "late_s", "skipped", "state", "trial_id", "setpoint", "y",
               "age_s", "u", "duty_fill", "duty_exh", "pressure_pa", "safety"]
LOOPBACK = ("127.0.0.1", "::1", "localhost")


class Clock:
    """The loop's time base: seconds of plant time, ``factor`` times faster than wall time.

    Parameters
    ----------
    factor : float
        Real-time factor (1 on hardware; e.g. 20 for a virtual bench in tests).
    """

    def __init__(self, factor: float = 1.0):
        if not (factor > 0 and math.isfinite(factor)):
            raise ConfigError("--realtime-factor", factor, "a positive number (1 = real time)")
        self.factor = float(factor)
        self._m0 = time.monotonic()

    def now(self) -> float:
        """Current time [s of plant time]."""
        return (time.monotonic() - self._m0) * self.factor

    def sleep_until(self, t: float) -> None:
        """Sleep until plant time ``t`` (returns at once if it has passed)."""
        left = (t - self.now()) / self.factor
        if left > 0:
            time.sleep(left)


#: Journal events and the fields each must carry (type names), checked when the journal is read.
JOURNAL_EVENTS: dict[str, dict[str, type]] = {
    "accepted": {"trial_id": str, "digest": str, "request": dict},
    "result": {"trial_id": str, "digest": str, "result": dict},
    "interrupted": {"trial_id": str},
    "fault": {},
    "fault_cleared": {},
}


def _record_problem(rec: Any) -> str | None:
    """Why ``rec`` is not a journal record (None if it is one)."""
    if not isinstance(rec, dict):
        return f"a JSON {type(rec).__name__}, not a record"
    ev = rec.get("event")
    if ev not in JOURNAL_EVENTS:
        return f"unknown event {str(ev)[:40]!r}"
    for k, t in JOURNAL_EVENTS[ev].items():
        if not isinstance(rec.get(k), t):
            return f"event {ev!r} without a valid {k!r}"
    if ev == "result" and not isinstance(rec["result"].get("status"), str):
        return "result without a status"
    return None


class Journal:
    """Append-only JSONL journal of requests and results, with a writer thread.

    A record is written in one ``write`` and fsynced; a write that fails (disk full, I/O error)
    is cut back off the file, kept with the records after it, and retried before the next record
    (or by :meth:`retry`); ``on_error(exc)`` is called once per failure episode and
    ``on_durable(record)`` after each record is on disk, in order.

    Parameters
    ----------
    path : Path
        The journal file (created with its folder). A torn last line left by a crash is repaired
        before anything is appended (:meth:`repair_tail`).
    on_durable : callable
        ``on_durable(record)`` after a record is written and fsynced.
    on_error : callable, optional
        ``on_error(exc)`` when a write fails.
    """

    def __init__(self, path: Path, on_durable: Any, on_error: Any = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.on_durable = on_durable
        self.on_error = on_error
        self.error: OSError | None = None
        self.repair_tail(self.path)
        self._q: queue.Queue = queue.Queue()
        self._backlog: deque = deque()
        self._wlock = threading.Lock()
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        self._thread = threading.Thread(target=self._run, name="bench-journal", daemon=True)
        self._thread.start()

    @staticmethod
    def repair_tail(path: Path) -> str | None:
        """Make the journal end with a complete line before anything is appended to it.

        A last line that lost only its newline (the record is complete JSON) gets its newline;
        a torn partial record is moved to ``journal.jsonl.torn-<unix time>`` and cut off. The
        file is fsynced. Returns what was done (None: nothing to do).
        """
        p = Path(path)
        if not p.exists():
            return None
        if not p.is_file():
            raise ConfigError("--state-dir", str(p.parent), f"a folder whose {p.name} is a regular file")
        with open(p, "rb+") as fh:
            size = fh.seek(0, os.SEEK_END)
            if size == 0:
                return None
            fh.seek(size - 1)
            if fh.read(1) == b"\n":
                return None
            start, pos = 0, size
            while pos > 0:  # the start of the last line
                step = min(pos, 1 << 16)
                pos -= step
                fh.seek(pos)
                chunk = fh.read(step)
                j = chunk.rfind(b"\n")
                if j >= 0:
                    start = pos + j + 1
                    break
            fh.seek(start)
            tail = fh.read()
            try:
                complete = _record_problem(json.loads(tail.decode("utf-8"))) is None
            except (UnicodeDecodeError, ValueError, RecursionError):
                complete = False
            if complete:
                fh.seek(size)
                fh.write(b"\n")
                what = f"journal {p}: the last record had lost its newline; newline restored"
            else:
                torn = p.with_name(f"{p.name}.torn-{time.time():.0f}")
                torn.write_bytes(tail)
                fh.truncate(start)
                what = f"journal {p}: torn last line ({len(tail)} bytes) cut off, kept in {torn.name}"
            fh.flush()
            os.fsync(fh.fileno())
        log.warning("%s", what)
        return what

    @staticmethod
    def load(path: Path) -> list[dict[str, Any]]:
        """All valid records. Records glued onto one line (a journal written before torn tails
        were repaired) are split; unreadable text and JSON that is not a journal record are
        skipped with a warning, never fatal."""
        recs: list[dict[str, Any]] = []
        p = Path(path)
        if not p.exists():
            return recs
        dec = json.JSONDecoder()
        with open(p, encoding="utf-8", errors="replace") as fh:
            for i, line in enumerate(fh):
                line = line.strip()
                j = 0
                while j < len(line):
                    try:
                        rec, end = dec.raw_decode(line, j)
                    except (ValueError, RecursionError):
                        log.warning("journal %s line %d: unreadable text at column %d (torn write?); skipped",
                                    p, i + 1, j + 1)
                        break
                    why = _record_problem(rec)
                    if why is None:
                        recs.append(rec)
                    else:
                        log.warning("journal %s line %d: %s; skipped", p, i + 1, why)
                    j = end
                    while j < len(line) and line[j].isspace():
                        j += 1
        return recs

    def append(self, rec: Mapping[str, Any]) -> None:
        """Queue a record for writing (never blocks the caller on the disk)."""
        self._q.put(dict(rec))

    def _write_backlog(self) -> OSError | None:
        with self._wlock:
            while self._backlog:
                rec = self._backlog[0]
                data = (json.dumps(rec, allow_nan=True) + "\n").encode()
                size = None
                try:
                    size = os.fstat(self._fd).st_size
                    view = memoryview(data)
                    while view:
                        n = os.write(self._fd, view)
                        view = view[n:]
                    os.fsync(self._fd)
                except OSError as exc:
                    if size is not None:
                        try:
                            os.ftruncate(self._fd, size)  # no torn line left behind
                        except OSError:
                            pass
                    first = self.error is None
                    self.error = exc
                    if first and self.on_error is not None:
                        try:
                            self.on_error(exc)
                        except Exception:  # pragma: no cover - defensive
                            log.exception("journal error callback failed")
                    return exc
                self._backlog.popleft()
                try:
                    self.on_durable(rec)
                except Exception:  # pragma: no cover - defensive
                    log.exception("journal callback failed")
            if self.error is not None:
                log.warning("journal %s: writes succeed again", self.path)
            self.error = None
            return None

    def retry(self) -> OSError | None:
        """Write what is waiting now (after a failure); returns the error if it still fails."""
        return self._write_backlog()

    def _run(self) -> None:
        while True:
            rec = self._q.get()
            if rec is None:
                return
            self._backlog.append(rec)
            self._write_backlog()

    def close(self) -> None:
        """Write what is queued, then stop."""
        self._q.put(None)
        self._thread.join(timeout=10)
        if self._backlog:
            log.error("journal %s: %d records could not be written (%s)", self.path, len(self._backlog), self.error)
        os.close(self._fd)


class NonceStore:
    """Nonces of signed state-changing requests (``run``, ``reset``, ``abort``), on disk.

    Each nonce is appended to ``STATE_DIR/nonces.jsonl`` and fsynced *before* its request acts,
    so a message captured before a restart is a replay after it too. Nonces older than the
    replay horizon are dropped when the store is opened (the file is rewritten atomically).

    Parameters
    ----------
    path : Path
    horizon_s : float
        How long a nonce must be remembered (twice the timestamp window).
    """

    def __init__(self, path: Path, horizon_s: float):
        self.path = Path(path)
        self._lock = threading.Lock()
        now = time.time()
        keep: list[tuple[str, float]] = []
        if self.path.exists():
            with open(self.path, encoding="utf-8", errors="replace") as fh:
                for line in fh:
                    try:
                        rec = json.loads(line)
                        nonce, ts = str(rec["nonce"]), float(rec["ts"])
                    except (ValueError, KeyError, TypeError, RecursionError):
                        continue  # a torn last line
                    if ts >= now - horizon_s - 60.0:
                        keep.append((nonce, ts))
        keep.sort(key=lambda x: x[1])
        self.loaded = keep
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "w", encoding="utf-8") as fh:
            for nonce, ts in keep:
                fh.write(json.dumps({"nonce": nonce, "ts": ts}) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)
        dfd = os.open(self.path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)

    def add(self, nonce: str, ts: float) -> None:
        """Persist one nonce (raises ``OSError`` if it cannot be made durable)."""
        data = (json.dumps({"nonce": str(nonce), "ts": float(ts)}) + "\n").encode()
        with self._lock:
            size = os.fstat(self._fd).st_size
            try:
                view = memoryview(data)
                while view:
                    view = view[os.write(self._fd, view):]
                os.fsync(self._fd)
            except OSError:
                try:
                    os.ftruncate(self._fd, size)
                except OSError:
                    pass
                raise

    def close(self) -> None:
        os.close(self._fd)


class _NoJournal:
    """Stand-in journal of a server without a state folder (offline benchmarks): durable at once."""

    def __init__(self, on_durable: Any):
        self.on_durable = on_durable

    def append(self, rec: Mapping[str, Any]) -> None:
        self.on_durable(dict(rec))

    def close(self) -> None:
        pass


@dataclass
class Experiment:
    """The running experiment's state and recording."""

    trial_id: str
    body: dict[str, Any]
    digest: str
    t_start: float
    pid: Any   # the control law: PID, or a learned policy (pamtune.control.policy.PolicyController)
    y0: float = math.nan
    variation: dict[str, float] = field(default_factory=dict)
    rec: dict[str, list] = field(default_factory=lambda: {k: [] for k in
                                 ("t", "setpoint", "y", "u", "duty_fill", "duty_exh", "pressure_pa", "dt", "y_true")})
    started_wall: float = field(default_factory=time.time)

    def setpoint(self, t_rel: float) -> float:
        """Piecewise-constant set-point of the profile at ``t_rel``."""
        v = self.body["profile"][0][1]
        for t, val in self.body["profile"]:
            if t <= t_rel + 1e-12:
                v = val
            else:
                break
        return float(v)


def _bind_error(exc: OSError, host: str, port: int) -> ConfigError:
    import errno
    if exc.errno == errno.EADDRINUSE:
        return ConfigError("--port", port, f"a port nothing else listens on ({host}:{port} is in use; "
                           "--port 0 picks a free one)")
    if exc.errno == errno.EACCES:
        return ConfigError("--port", port, "a port >= 1024 (lower ports need privileges)")
    return ConfigError("--host", host, f"an address of this machine to listen on ({exc.strerror or exc})")


def check_address(host: str, port: int) -> None:
    """Raise the :class:`ConfigError` that listening on ``host:port`` would give (checked before
    a slow start-up; the server binds again itself)."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ConfigError("--port", port, "a TCP port 0-65535 (0: a free one)")
    try:
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind((host, port))
    except OSError as exc:  # includes socket.gaierror
        raise _bind_error(exc, host, port) from None


class _Conn:
    """One client connection: its socket, whether it has authenticated, what it is doing."""

    __slots__ = ("sock", "peer", "opened", "last", "authed", "phase", "evicted")

    def __init__(self, sock: socket.socket, peer: Any):
        self.sock, self.peer = sock, peer
        self.opened = self.last = time.monotonic()
        self.authed = False  # a valid (with a secret: correctly signed) request was received
        self.phase = "idle"  # idle | receiving | handling
        self.evicted = False


def _fnum(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


class BenchServer:
    """The bench: control loop, journal and request server.

    Parameters
    ----------
    params : ParameterSet
        The system; its ``[bench]`` table sets the limits (:class:`BenchLimits`).
    driver : Driver
    host, port : str, int
        Listening address (``port=0`` picks a free port: read :attr:`address`).
    secret : bytes, optional
        Shared secret; required for a non-loopback ``host``.
    realtime_factor : float
        Clock speed-up (virtual driver only; hardware must run at 1).
    state_dir : path
        Where the journal lives.
    tick_log : path, optional
        CSV file of every tick (:data:`TICK_FIELDS`).
    rate_hz : float, optional
        Control rate (default ``[bench] rate_hz``, else ``controller.rate_hz``, else 30).
    """

    def __init__(self, params: Any, driver: Driver, host: str = "127.0.0.1", port: int = 5555,
                 secret: bytes | None = None, realtime_factor: float = 1.0, state_dir: str | os.PathLike = "bench-state",
                 tick_log: str | os.PathLike | None = None, rate_hz: float | None = None,
                 replay_window_s: float = 30.0):
        if host is not None and host not in LOOPBACK and not secret:
            raise ConfigError("--host", host, "127.0.0.1 (loopback) unless a shared secret is given (--secret-file)")
        if secret is not None and len(secret) < 16:
            raise ConfigError("secret", f"{len(secret)} bytes", "a shared secret of at least 16 bytes")
        if driver.name != "virtual" and realtime_factor != 1.0:
            raise ConfigError("--realtime-factor", realtime_factor, "1.0 with a hardware driver")
        self.params = params
        self.driver = driver
        self.limits = BenchLimits.from_params(params)
        self.safety = SafetyMonitor(self.limits)
        b = params.extra.get("bench") or {}
        rate = float(rate_hz or b.get("rate_hz") or params["controller.rate_hz"] or 30.0)
        if not (0 < rate <= 10000):
            raise ConfigError("rate_hz", rate, "a control rate in (0, 10000] Hz")
        self.Ts = 1.0 / rate
        self.clock = Clock(realtime_factor)
        self.secret = secret
        self.guard = pr.ReplayGuard(secret, replay_window_s) if secret else None
        self.max_frame = int(b.get("max_frame_bytes", pr.MAX_FRAME_BYTES))
        self.max_connections = int(b.get("max_connections", 16))
        if self.max_connections < 1:
            raise ConfigError("bench.max_connections", self.max_connections, "an integer >= 1")
        self.frame_timeout_s = float(b.get("frame_timeout_s", 10.0))
        self.idle_timeout_s = float(b.get("idle_timeout_s", 120.0))
        for key, v in (("frame_timeout_s", self.frame_timeout_s), ("idle_timeout_s", self.idle_timeout_s)):
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"bench.{key}", v, "a positive number of seconds")
        self.lock = threading.RLock()
        # the server starts by venting and waiting until the load is at rest (as after an
        # experiment): "idle" always means "at rest", also after a restart in the middle of a reset
        self.state = "resetting"
        self.fault_reason: str | None = None
        self.journal_error: str | None = None
        self.results: dict[str, dict[str, Any]] = {}
        self.digests: dict[str, str] = {}
        self.pending: dict[str, Any] | None = None
        self.current: Experiment | None = None
        self._stage: dict[str, dict[str, Any]] = {}  # finished, not yet durable
        self.counters = {"ticks": 0, "skipped": 0, "max_late_s": 0.0, "experiments": 0, "aborts": 0, "rejected": {},
                         "requests": 0, "evicted": 0, "frame_timeouts": 0, "idle_closed": 0}
        self.last_request_wall = time.monotonic()
        self._cmds: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._reset_t0: float | None = None  # None: the reset starts at the first tick
        self._reset_window: deque = deque()
        self._hold: tuple[PID, float] | None = None
        self.state_dir = Path(state_dir) if state_dir is not None else None
        self._interrupted: list[str] = []
        self._reset_nonces: list[tuple[str, float]] = []
        self._conns: dict[int, _Conn] = {}
        self._conn_lock = threading.Lock()
        self._log_budget = [0.0, 0]  # [window start, lines] of rejection logging
        self._srv = None
        self.nonces: NonceStore | None = None
        self._tick_fh = None
        self.journal: Journal | _NoJournal = _NoJournal(self._durable)
        try:
            # bind first: a bad or busy port fails before any state is touched
            self._srv = self._make_tcp(host, port) if host is not None else None
            if self.state_dir is not None:
                try:
                    self.state_dir.mkdir(parents=True, exist_ok=True)
                    self._recover()
                    self.journal = Journal(self.state_dir / "journal.jsonl", self._durable, self._journal_failed)
                    if self.guard is not None:
                        self.nonces = NonceStore(self.state_dir / "nonces.jsonl", 2 * self.guard.window_s)
                except OSError as exc:
                    raise ConfigError("--state-dir", str(self.state_dir),
                                      f"a writable folder ({exc.strerror or exc})") from None
            if self.guard is not None:
                remembered = sorted(self._reset_nonces + (self.nonces.loaded if self.nonces else []),
                                    key=lambda x: x[1])
                for nonce, ts in remembered:
                    self.guard.remember(nonce, ts)
            for tid in self._interrupted:
                self.journal.append({"event": "interrupted", "trial_id": tid, "wall": time.time()})
            if self.state == "fault":
                log.error("bench: starting with the fault latched before the restart (%s); vented until a 'reset' "
                          "request", self.fault_reason)
            if tick_log:
                try:
                    self._tick_fh = open(tick_log, "w", newline="")
                except OSError as exc:
                    raise ConfigError("--log", str(tick_log),
                                      f"a writable file in an existing folder ({exc.strerror or exc})") from None
        except BaseException:
            self._close_files()
            raise
        self._tick_csv = csv.writer(self._tick_fh) if self._tick_fh else None
        if self._tick_csv:
            self._tick_csv.writerow(TICK_FIELDS)
        self.address = self._srv.server_address[:2] if self._srv is not None else None
        self._threads: list[threading.Thread] = []

    def _close_files(self) -> None:
        if self._srv is not None:
            self._srv.server_close()
        self.journal.close()
        if self.nonces is not None:
            self.nonces.close()
        if self._tick_fh is not None:
            self._tick_fh.close()

    # ---- persistence ---------------------------------------------------------------------------
    def _recover(self) -> None:
        accepted: dict[str, dict] = {}
        self._interrupted: list[str] = []
        for rec in Journal.load(self.state_dir / "journal.jsonl"):
            tid = rec.get("trial_id")
            if rec.get("event") == "accepted":
                accepted[tid] = rec
                self.digests[tid] = rec["digest"]
            elif rec.get("event") == "result":
                self.results[tid] = rec["result"]
                self.digests[tid] = rec["digest"]
                accepted.pop(tid, None)
            elif rec.get("event") == "interrupted":
                accepted.pop(tid, None)
            elif rec.get("event") == "fault":
                self.state, self.fault_reason = "fault", str(rec.get("reason"))
            elif rec.get("event") == "fault_cleared":
                self.state, self.fault_reason = "resetting", None
                if rec.get("nonce"):
                    self._reset_nonces.append((str(rec["nonce"]), float(rec.get("ts", rec.get("wall", 0.0)))))
        self._interrupted = list(accepted)
        if self.state == "fault":
            self.fault_reason = f"{self.fault_reason} (latched before a restart)"
        if self.results or self._interrupted:
            log.info("journal: %d stored results, %d interrupted trials (will re-run on request)",
                     len(self.results), len(self._interrupted))

    def _durable(self, rec: dict[str, Any]) -> None:
        if rec.get("event") == "result":
            with self.lock:
                self.results[rec["trial_id"]] = rec["result"]
                self._stage.pop(rec["trial_id"], None)

    def _journal_failed(self, exc: OSError, where: Path | None = None) -> None:
        """The journal (or the nonce store) cannot be written: latch a fault at the next tick.

        Results that are not durable are never answered; clients polling them get ``fault``."""
        where = getattr(exc, "filename", None) or where or (self.state_dir / "journal.jsonl")
        msg = f"journal: {exc.strerror or exc} ({where})"
        with self.lock:
            self.journal_error = msg
        log.error("bench: %s; latching a fault (free space / fix the disk, then 'pamtune bench reset')", msg)
        self._cmds.put(("journal_error", msg))

    # ---- network -------------------------------------------------------------------------------
    def _make_tcp(self, host: str, port: int) -> socketserver.ThreadingTCPServer:
        server = self
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise ConfigError("--port", port, "a TCP port 0-65535 (0: a free one)")

        class Handler(socketserver.BaseRequestHandler):
            def handle(self) -> None:  # one connection
                conn = server._admit(self.request, self.client_address)
                if conn is None:
                    return
                try:
                    server._serve_connection(conn)
                finally:
                    server._release(conn)

        class TCP(socketserver.ThreadingTCPServer):
            allow_reuse_address = True
            daemon_threads = True
            address_family = socket.AF_INET6 if ":" in host else socket.AF_INET

        try:
            return TCP((host, int(port)), Handler)
        except OSError as exc:
            raise _bind_error(exc, host, port) from None

    # connections: admission with eviction, bounded frame time -----------------------------------
    def _admit(self, sock: socket.socket, peer: Any) -> "_Conn | None":
        """Register a new connection; at the cap evict the idlest *unauthenticated* connection
        first (then the idlest authenticated one that is not handling a request); answer ``busy``
        only when every connection is busy with a request."""
        conn = _Conn(sock, peer)
        evicted = None
        with self._conn_lock:
            if len(self._conns) >= self.max_connections:
                victims = [c for c in self._conns.values() if c.phase != "handling"]
                if not victims:
                    conn = None
                else:
                    v = min(victims, key=lambda c: (c.authed, c.last))
                    self._conns.pop(id(v), None)
                    v.evicted = True
                    evicted = v
                    try:
                        v.sock.shutdown(socket.SHUT_RDWR)
                    except OSError:
                        pass
            if conn is not None:
                self._conns[id(conn)] = conn
        if evicted is not None:
            with self.lock:
                self.counters["evicted"] += 1
            self._log_limited(logging.INFO, "bench: evicted %s connection from %s (connection cap %d reached)",
                              "an authenticated" if evicted.authed else "an unauthenticated", evicted.peer,
                              self.max_connections)
        if conn is None:  # answer first (counting takes the state lock, which a request may hold)
            self._reply(sock, "error", {"code": "busy", "message": f"server busy ({self.max_connections} "
                                        "connections handling requests); try again"}, None)
            self._reject("busy", f"{self.max_connections} connections, all handling requests; try again", peer)
            return None
        return conn

    def _release(self, conn: "_Conn") -> None:
        with self._conn_lock:
            self._conns.pop(id(conn), None)

    def _recv_frame(self, conn: "_Conn") -> bytes | None:
        """One frame's payload. Waiting for a frame is bounded by the idle timeout (an
        unauthenticated connection gets ``frame_timeout_s``), and once its first byte arrived
        the whole frame must arrive within ``frame_timeout_s`` however slowly bytes trickle in.
        None: the connection is gone. Raises ProtocolError for a bad or late frame."""
        sock = conn.sock
        conn.phase = "idle"
        sock.settimeout(self.idle_timeout_s if conn.authed else self.frame_timeout_s)
        try:
            first = sock.recv(4)
        except socket.timeout:
            with self.lock:
                self.counters["idle_closed"] += 1
            return None
        except (OSError, ConnectionError):
            return None
        if not first:
            return None
        conn.phase = "receiving"
        conn.last = time.monotonic()
        deadline = conn.last + self.frame_timeout_s
        buf = bytearray(first)
        self._recv_until(sock, buf, 4, deadline)
        n = pr.frame_length(bytes(buf[:4]), self.max_frame)
        body = bytearray(buf[4:])
        self._recv_until(sock, body, n, deadline)
        conn.last = time.monotonic()
        return bytes(body)

    def _recv_until(self, sock: socket.socket, buf: bytearray, n: int, deadline: float) -> None:
        while len(buf) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                with self.lock:
                    self.counters["frame_timeouts"] += 1
                raise pr.ProtocolError("timeout", f"frame not complete within {self.frame_timeout_s:g} s "
                                       f"({len(buf)} of {n} bytes); connection closed")
            sock.settimeout(left)
            try:
                chunk = sock.recv(min(n - len(buf), 1 << 20))
            except socket.timeout:
                continue
            if not chunk:
                raise ConnectionError("connection closed")
            buf += chunk

    def _log_limited(self, level: int, fmt: str, *a: Any) -> None:
        """Log at most 20 lines per second (a flood of bad frames must not flood the log)."""
        now = time.monotonic()
        with self.lock:
            t0, n = self._log_budget
            if now - t0 >= 1.0:
                if n > 20:
                    log.warning("bench: %d more rejection lines suppressed in the last second", n - 20)
                self._log_budget = [now, 0]
                n = 0
            self._log_budget[1] = n + 1
        if n < 20:
            log.log(level, fmt, *a)

    def _reject(self, code: str, msg: str, peer: Any) -> None:
        with self.lock:
            self.counters["rejected"][code] = self.counters["rejected"].get(code, 0) + 1
        self._log_limited(logging.WARNING, "bench: rejected message from %s: %s: %s", peer, code, msg)

    def _reply(self, sock: socket.socket, mtype: str, body: dict[str, Any], nonce: str | None) -> None:
        if nonce is not None:
            body = {**body, "re": nonce}
        msg = pr.make_message(mtype, body, self.secret)
        try:
            sock.settimeout(self.frame_timeout_s)
            sock.sendall(pr.encode_frame(msg, 1 << 30))
        except OSError as exc:
            log.info("bench: reply not sent (%s)", exc)

    def _serve_connection(self, conn: "_Conn") -> None:
        sock, peer = conn.sock, conn.peer
        while not self._stop.is_set() and not conn.evicted:
            nonce = None
            try:
                try:
                    data = self._recv_frame(conn)
                except (ConnectionError, OSError):
                    return
                if data is None:
                    return
                conn.phase = "handling"
                msg = pr.decode_json(data)
                pr.validate_request(msg)
                if self.guard is not None:
                    nonce = self.guard.check(msg)
                    if msg["type"] in ("run", "reset", "abort") and self.nonces is not None:
                        self._persist_nonce(nonce, float(msg["auth"]["ts"]))
                else:
                    nonce = (msg.get("auth") or {}).get("nonce")
                conn.authed = True
                body = self._handle(msg["type"], msg["body"], msg.get("auth") if self.guard is not None else None)
                self._reply(sock, "reply", body, nonce)
            except pr.ProtocolError as exc:
                self._reject(exc.code, exc.message, peer)
                self._reply(sock, "error", {"code": exc.code, "message": exc.message}, nonce)
                if exc.code in ("oversized", "timeout"):
                    return  # framing cannot be trusted any more
            except Exception as exc:  # never let a request take the server down
                log.exception("bench: internal error handling a request")
                self._reply(sock, "error", {"code": "internal", "message": str(exc)[:300]}, nonce)
            finally:
                conn.phase = "idle"
                conn.last = time.monotonic()

    def _persist_nonce(self, nonce: str, ts: float) -> None:
        """Make a state-changing request's nonce durable before it acts (replays after a restart)."""
        try:
            self.nonces.add(nonce, ts)
        except OSError as exc:
            if self.journal_error is None:
                self._journal_failed(exc, self.nonces.path)
            raise pr.ProtocolError("fault", f"the nonce store cannot be written ({exc.strerror or exc}); "
                                   "request not acted on") from None

    def _trial_state(self, tid: str) -> dict[str, Any] | None:
        if tid in self.results:
            return {"ok": True, "state": "done", "result": self.results[tid]}
        if tid in self._stage:
            return {"ok": True, "state": "finishing"}
        if self.current is not None and self.current.trial_id == tid:
            return {"ok": True, "state": "running"}
        if self.pending is not None and self.pending["trial_id"] == tid:
            return {"ok": True, "state": "queued"}
        return None

    def _handle(self, mtype: str, body: dict[str, Any], auth: Mapping[str, Any] | None = None) -> dict[str, Any]:
        if mtype == "reset" and self.journal_error is not None:
            # the operator says the disk is fixed: write what waits first (outside the lock: the
            # journal thread takes the lock to publish what becomes durable)
            err = self.journal.retry() if isinstance(self.journal, Journal) else None
            if err is not None:
                raise pr.ProtocolError("fault", f"{self.journal_error}: still failing ({err.strerror or err}); "
                                       "free space or fix the disk, then reset again")
            log.warning("bench: the journal is writable again (%s resolved)", self.journal_error)
            with self.lock:
                self.journal_error = None
        with self.lock:
            self.last_request_wall = time.monotonic()
            self.counters["requests"] += 1
            if mtype == "run":
                return self._handle_run(body)
            if mtype == "result":
                st = self._trial_state(body["trial_id"])
                if st is None:
                    raise pr.ProtocolError("unknown_trial", f"no trial {body['trial_id']!r} (never submitted, or lost "
                                           "in a server restart: submit it again)")
                if st["state"] == "done" and st["result"]["status"] == "aborted:client_stall":
                    return {"ok": True, "state": "retry", "result": st["result"]}
                if st["state"] != "done":
                    self._refuse_if_faulted(body["trial_id"], st["state"])
                return st
            if mtype in ("status", "heartbeat"):
                return self._status_body(full=mtype == "status")
            if mtype == "reset":
                self._cmds.put(("reset", {"nonce": auth.get("nonce"), "ts": auth.get("ts")} if auth else {}))
                return {"ok": True, "state": self.state, "message": "fault reset requested"}
            if mtype == "abort":
                self._cmds.put(("abort", "client_abort"))
                return {"ok": True, "state": self.state}
        raise pr.ProtocolError("schema", f"unhandled type {mtype}")  # pragma: no cover

    def _handle_run(self, body: dict[str, Any]) -> dict[str, Any]:
        tid = body["trial_id"]
        digest = pr.request_digest(body)
        known = self.digests.get(tid)
        if known is not None and known != digest:
            raise pr.ProtocolError("conflict", f"trial id {tid!r} was used for a different request")
        st = self._trial_state(tid)
        if st is not None and not (st["state"] == "done" and st["result"]["status"] == "aborted:client_stall"):
            return st
        if self.state == "fault" or self.journal_error is not None:
            raise pr.ProtocolError("fault", f"fault latched ({self.fault_reason or self.journal_error}); "
                                   "send a reset request after checking the bench")
        if self.pending is not None:
            raise pr.ProtocolError("busy", "a trial is already queued")
        self.results.pop(tid, None)  # a client-stall abort: run it again
        reason = self.limits.check_request(body)
        self.digests[tid] = digest
        self.journal.append({"event": "accepted", "trial_id": tid, "digest": digest, "request": body, "wall": time.time()})
        if reason is not None:
            res = {"trial_id": tid, "status": f"aborted:{reason}", "detail": self.limits.explain_request(body, reason),
                   "trajectory": {}, "y0": None,
                   "started_wall": time.time(), "request": body, "variation": {}}
            self._stage[tid] = res
            self.journal.append({"event": "result", "trial_id": tid, "digest": digest, "result": res})
            return {"ok": True, "state": "finishing"}
        self.pending = dict(body)
        return {"ok": True, "state": "queued"}

    def _refuse_if_faulted(self, tid: str, state: str) -> None:
        """A trial that is not done cannot progress while a fault is latched: say so (a client
        polling it would otherwise wait forever)."""
        reason = self.fault_reason if self.state == "fault" else self.journal_error
        if reason is None:
            return
        what = ("its result could not be written to the journal" if state == "finishing" and self.journal_error
                else f"it is {state} and cannot go on")
        raise pr.ProtocolError("fault", f"fault latched ({reason}); trial {tid}: {what}; look at the bench, "
                               "then 'pamtune bench reset'")

    def _status_body(self, full: bool = False) -> dict[str, Any]:
        b: dict[str, Any] = {"ok": True, "state": self.state, "fault": self.fault_reason or self.journal_error,
                             "trial": self.current.trial_id if self.current else None,
                             "queued": self.pending["trial_id"] if self.pending else None}
        if full:
            b.update(counters=json.loads(json.dumps(self.counters)), limits=self.limits.to_dict(),
                     rate_hz=1.0 / self.Ts, realtime_factor=self.clock.factor, driver=self.driver.name,
                     stored_results=len(self.results), journal_error=self.journal_error,
                     connections=len(self._conns))
        return b

    # ---- control loop ----------------------------------------------------------------------------
    def _latch(self, reason: str) -> None:
        self.state = "fault"
        self.fault_reason = reason
        self.driver.set_duties(0.0, 1.0)
        self.counters["faults"] = self.counters.get("faults", 0) + 1
        self.journal.append({"event": "fault", "reason": reason, "wall": time.time()})
        log.error("bench: FAULT latched: %s (valves vented; send 'reset' to clear)", reason)

    def _finish(self, status: str, detail: str | None = None) -> None:
        ex = self.current
        assert ex is not None
        res = {"trial_id": ex.trial_id, "status": status, "detail": detail,
               "trajectory": {k: [_fnum(v) for v in vals] for k, vals in ex.rec.items()},
               "y0": _fnum(ex.y0), "started_wall": ex.started_wall, "request": ex.body, "variation": ex.variation}
        with self.lock:
            self._stage[ex.trial_id] = res
            self.current = None
            self.counters["experiments"] += 1
            if status != "ok":
                self.counters["aborts"] += 1
        self.journal.append({"event": "result", "trial_id": ex.trial_id, "digest": ex.digest, "result": res})

    def _start_reset(self, now: float, hold_at: float | None = None) -> None:
        self.state = "resetting"
        self._reset_t0 = now
        self._reset_window.clear()
        self._hold = None
        if hold_at is not None and self.limits.on_abort == "hold":
            g = self.limits.good_gains
            self._hold = (self._make_pid(g), hold_at)
        else:
            self.driver.set_duties(0.0, 1.0)

    def _out(self, u: float) -> tuple[float, float]:
        """Command the valves for PID output ``u``, clamped to the duty limit whatever the PID says."""
        dmax = self.limits.duty_max
        df = min(max(u, 0.0), dmax) if math.isfinite(u) else 0.0
        de = min(max(-u, 0.0), dmax) if math.isfinite(u) else 1.0
        self.driver.set_duties(df, de)
        return df, de

    def _make_pid(self, g: Mapping[str, float]) -> PID:
        p = self.params
        return PID(g["kp"], g["ki"], g["kd"], u_lim=self.limits.duty_max, anti_windup=p["controller.anti_windup"],
                   derivative=p["controller.derivative"], correction=p["controller.correction"],
                   derivative_filter_s=p["controller.derivative_filter_s"],
                   setpoint_weight=p["controller.setpoint_weight"])

    def _make_policy(self, msg: Mapping[str, Any]) -> Any:
        """A learned policy's controller (numpy only) with the set's derivative filter; its command
        goes through :meth:`_out` (the duty limit) and every safety check, as the PID's."""
        from ..control.policy import Policy

        p = self.params
        return Policy.from_message(dict(msg)).controller(derivative_filter_s=p["controller.derivative_filter_s"],
                                                         derivative=p["controller.derivative"])

    def _abort(self, now: float, reason: str, status: str | None = None, detail: str | None = None) -> None:
        ex = self.current
        log.warning("bench: trial %s aborted: %s%s", ex.trial_id if ex else None, reason,
                    f" ({detail})" if detail else "")
        y0 = ex.y0 if ex else math.nan
        self.driver.set_duties(0.0, 1.0)
        if ex is not None:
            self._finish(status or f"aborted:{reason}", detail)
        if reason in self.limits.latch_on:
            self._latch(reason)
        else:
            holdable = reason not in ("sensor_stall", "sensor_invalid", "driver") and math.isfinite(y0)
            self._start_reset(now, y0 if holdable else None)

    def _trip_detail(self, trip: str, r: Reading, idle_s: float) -> str:
        lim = self.limits
        if trip == "range":
            return f"measured {r.value:.6g} outside [{lim.y_min:.6g}, {lim.y_max:.6g}] (bench.y_min, bench.y_max)"
        if trip == "sensor_stall":
            return f"newest sensor sample {r.age_s:.3g} s old > bench.sensor_timeout_s = {lim.sensor_timeout_s:g} s"
        if trip == "sensor_invalid":
            return f"{lim.invalid_ticks} invalid sensor samples in a row"
        if trip == "client_stall":
            return f"no client request for {idle_s:.3g} s > bench.client_timeout_s = {lim.client_timeout_s:g} s"
        return trip

    def _process_commands(self, now: float) -> None:
        while True:
            try:
                cmd, arg = self._cmds.get_nowait()
            except queue.Empty:
                return
            if cmd == "reset" and self.state == "fault":
                log.warning("bench: fault %s cleared by request; resetting", self.fault_reason)
                self.journal.append({"event": "fault_cleared", "reason": self.fault_reason, "wall": time.time(), **(arg or {})})
                self.fault_reason = None
                self._start_reset(now)
            elif cmd == "abort" and self.state == "running":
                self._abort(now, arg)
            elif cmd == "journal_error" and self.state != "fault":
                if self.current is not None:
                    self._finish("fault")  # stays "finishing": never answered while not durable
                self._latch(arg)

    def _tick(self, now: float, dt: float, r: Reading) -> tuple[float, float, float, float, str]:
        """One tick of the state machine; returns (setpoint, u, duty_fill, duty_exh, safety)."""
        self._process_commands(now)
        sp, u, df, de, safety = math.nan, 0.0, 0.0, 1.0, ""
        with self.lock:
            idle_s = time.monotonic() - self.last_request_wall
        fresh = r.ok and math.isfinite(r.value) and r.age_s <= self.limits.sensor_timeout_s
        # "idle" is reached only by a completed reset (the server starts resetting): the load is
        # known to be at rest; no start without a live sensor either
        if self.state == "idle" and self.pending is not None and fresh:
            with self.lock:
                body, self.pending = self.pending, None
                g = body["gains"]
                law = self._make_policy(body["policy"]) if "policy" in body else self._make_pid(g)
                self.current = Experiment(body["trial_id"], body, pr.request_digest(body), now, law)
                self.last_request_wall = time.monotonic()
                idle_s = 0.0
            self.current.variation = self.driver.begin_experiment()
            self.current.y0 = r.value
            self.safety.reset()
            self.state = "running"
        if self.state == "running":
            ex = self.current
            stall_s = idle_s if self.limits.on_client_stall == "abort" else 0.0
            trip = self.safety.check(r.value, r.age_s, r.ok, stall_s, True)
            if trip is not None:
                safety = trip
                self._abort(now, trip, detail=self._trip_detail(trip, r, stall_s))
            else:
                t_rel = now - ex.t_start
                sp = ex.setpoint(t_rel)
                if "policy" in ex.body:   # a learned policy also reads the measured pressure (nan: vents)
                    u = ex.pid.update(sp, r.value, dt, r.pressure_pa)
                else:
                    u = ex.pid.update(sp, r.value, dt)
                df, de = self._out(u)
                rec = ex.rec
                for k, v in (("t", t_rel), ("setpoint", sp), ("y", r.value), ("u", u), ("duty_fill", df),
                             ("duty_exh", de), ("pressure_pa", r.pressure_pa), ("dt", dt), ("y_true", r.y_true)):
                    rec[k].append(v)
                if t_rel >= ex.body["duration_s"] - 1e-9:
                    self._finish("ok")
                    self._start_reset(now)
                    de = 1.0
                    df = 0.0
        elif self.state == "resetting":
            if self._reset_t0 is None:  # the reset the server starts with
                self._reset_t0 = now
            trip = self.safety.check(r.value, r.age_s, r.ok, 0.0, False)
            if trip is not None:
                safety = trip
                self._latch(trip)
            else:
                if self._hold is not None:
                    pid, target = self._hold
                    sp = target
                    u = pid.update(target, r.value, dt)
                    df, de = self._out(u)
                w = self._reset_window
                w.append((now, r.value))
                while w and w[0][0] < now - self.limits.rest_window_s:
                    w.popleft()
                el = now - self._reset_t0
                span = max(v for _, v in w) - min(v for _, v in w)
                full = w[-1][0] - w[0][0] >= self.limits.rest_window_s - 1.5 * self.Ts
                if el >= self.limits.reset_min_s and full and span <= self.limits.rest_band:
                    self._hold = None
                    self.driver.set_duties(0.0, 1.0)
                    self.state = "idle"
                elif el >= self.limits.reset_max_s:
                    safety = "not_at_rest"
                    self._latch("not_at_rest")
        if self.state in ("idle", "fault"):
            self.driver.set_duties(0.0, 1.0)
            df, de, u = 0.0, 1.0, 0.0
        return sp, u, df, de, safety

    def _loop(self) -> None:
        clock, Ts = self.clock, self.Ts
        t0 = clock.now()
        self.driver.start(t0)
        self.driver.set_duties(0.0, 1.0)
        last = t0
        k = 0
        last_flush = time.monotonic()
        skipped = 0
        while not self._stop.is_set():
            deadline = t0 + k * Ts
            clock.sleep_until(deadline)
            now = clock.now()
            dt = now - last
            last = now
            state_before = self.state
            tid = self.current.trial_id if self.current else ""
            try:
                self.driver.advance(now)
                r = self.driver.read(now)
                sp, u, df, de, safety = self._tick(now, dt, r)
            except Exception as exc:
                log.exception("bench: driver/control failure")
                r = Reading(math.nan, math.inf, False)
                sp, u, df, de, safety = math.nan, 0.0, 0.0, 1.0, "driver"
                try:
                    if self.current is not None:
                        self._finish("fault")
                    self.driver.set_duties(0.0, 1.0)
                finally:
                    self._latch(f"driver: {exc}")
            late = now - deadline
            c = self.counters
            c["ticks"] += 1
            c["skipped"] += skipped  # counted with the tick that logs them (the next one)
            c["max_late_s"] = max(c["max_late_s"], late)
            if self._tick_csv is not None:
                self._tick_csv.writerow([k, f"{deadline:.6f}", f"{now:.6f}", f"{dt:.6f}", f"{late:.6f}", skipped,
                                         state_before, tid or (self.current.trial_id if self.current else ""),
                                         f"{sp:.6g}", f"{r.value:.6g}", f"{r.age_s:.6g}", f"{u:.6g}", f"{df:.6g}",
                                         f"{de:.6g}", f"{r.pressure_pa:.6g}", safety])
                if safety or time.monotonic() - last_flush > 0.5:  # a safety event is on disk at once
                    self._tick_fh.flush()
                    last_flush = time.monotonic()
            k += 1
            behind = int(math.floor((clock.now() - t0) / Ts)) + 1 - k
            skipped = 0
            if behind > 0:  # overrun: skip the missed deadlines, count them
                skipped = behind
                k += behind
        self.driver.set_duties(0.0, 1.0)

    # ---- lifecycle -----------------------------------------------------------------------------
    def start(self) -> None:
        """Start the control loop and the request server (non-blocking)."""
        t1 = threading.Thread(target=self._loop, name="bench-control", daemon=True)
        t1.start()
        self._threads = [t1]
        if self._srv is not None:
            t2 = threading.Thread(target=self._srv.serve_forever, kwargs={"poll_interval": 0.1}, name="bench-net",
                                  daemon=True)
            t2.start()
            self._threads.append(t2)

    def stop(self) -> None:
        """Stop everything, vent, flush the journal and the tick log."""
        self._stop.set()
        if self._srv is not None:
            self._srv.shutdown()
            self._srv.server_close()
        for t in self._threads:
            t.join(timeout=5)
        try:
            self.driver.close()
        finally:
            self.journal.close()
            if self.nonces is not None:
                self.nonces.close()
            if self._tick_fh:
                self._tick_fh.close()


class OfflineBench:
    """The bench server's state machine driven synchronously on a simulated clock: no sockets,
    no threads, no journal; for benchmarks that need thousands of experiments.

    Every tick runs :meth:`BenchServer._tick` (the same state machine, PID, safety checks,
    reset-until-at-rest logic) on the same :class:`~pamtune.bench.drivers.VirtualDriver` (plant,
    sensor, variation and PWM-jitter models) that ``pamtune bench serve --driver virtual`` uses;
    only the clock differs (ticks exactly ``1/rate_hz`` apart, as fast as the CPU allows).

    Parameters
    ----------
    params : ParameterSet
    seed : int, optional
        Seed of the sensor and disturbance models.
    rate_hz : float, optional
        Control rate (default as :class:`BenchServer`).
    """

    def __init__(self, params: Any, seed: int | None = None, rate_hz: float | None = None):
        from .drivers import VirtualDriver
        self.driver = VirtualDriver(params, seed=seed)
        self.server = BenchServer(params, self.driver, host=None, state_dir=None, rate_hz=rate_hz)
        # the client is in this process and never stalls; its wall-clock watchdog would only see
        # this process being descheduled
        self.server.limits.client_timeout_s = math.inf
        self.Ts = self.server.Ts
        self.k = 0
        self.driver.start(0.0)
        self.driver.set_duties(0.0, 1.0)
        self._last = 0.0
        while self.now < 0.5 or self.server.state == "resetting":  # the sensor stream starts (camera
            self.step()  # frames arrive) and the initial reset ends before any request

    @property
    def now(self) -> float:
        """Plant time [s]."""
        return self.k * self.Ts

    def step(self) -> None:
        """One control tick."""
        now = self.now
        self.driver.advance(now)
        r = self.driver.read(now)
        self.server._tick(now, now - self._last, r)
        self._last = now
        self.k += 1

    def run(self, trial_id: str, gains: Mapping[str, float], profile: Any, duration_s: float,
            max_s: float = 3600.0, policy: Any = None) -> tuple[dict[str, Any], float, float]:
        """Run one experiment and the reset after it.

        Returns
        -------
        result : dict
            The trial result, as a client of the server receives it.
        experiment_s, reset_s : float
            Plant seconds from the start of the experiment to its result, and from the result
            until the bench was at rest and idle again (or faulted).
        """
        srv = self.server
        body = {"trial_id": str(trial_id), "gains": {k: float(gains[k]) for k in ("kp", "ki", "kd")},
                "profile": [[float(t), float(v)] for t, v in profile], "duration_s": float(duration_s)}
        if policy is not None:   # a learned policy (pamtune.control.policy.Policy), sent as arrays
            body["policy"] = policy.to_message()
        pr.validate(body, pr.BODIES["run"], "body.")
        with srv.lock:
            srv.last_request_wall = time.monotonic()
            st = srv._handle_run(body)
        t0 = self.now
        while trial_id not in srv.results:
            if self.now - t0 > max_s:
                raise RuntimeError(f"offline bench: trial {trial_id} did not finish in {max_s} s of plant time")
            with srv.lock:
                srv.last_request_wall = time.monotonic()
            self.step()
        t1 = self.now
        while srv.state not in ("idle", "fault"):
            self.step()
        del st
        return srv.results[trial_id], t1 - t0, self.now - t1

    def reset_fault(self) -> None:
        """Clear a latched fault (as a ``reset`` request would) and let the bench reset."""
        self.server._cmds.put(("reset", {}))
        self.step()
        while self.server.state not in ("idle", "fault"):
            self.step()


def read_secret(path: str | os.PathLike) -> bytes:
    """Read a shared secret file (whitespace stripped; at least 16 bytes)."""
    try:
        data = Path(path).read_bytes().strip()
    except OSError as exc:
        raise ConfigError("--secret-file", str(path), f"a readable file ({exc.strerror})") from None
    if len(data) < 16:
        raise ConfigError("--secret-file", str(path), "a secret of at least 16 bytes")
    return data


__all__ = ["BenchServer", "OfflineBench", "Clock", "Journal", "NonceStore", "TICK_FIELDS", "read_secret",
           "check_address"]
