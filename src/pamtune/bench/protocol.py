"""Bench wire protocol: length-prefixed, schema-validated, optionally HMAC-signed JSON frames.

Framing
-------
Every message is one *frame*: a 4-byte big-endian unsigned length ``n`` followed by ``n`` bytes of
UTF-8 JSON (one object). Frames longer than :data:`MAX_FRAME_BYTES` (or the server's
``max_frame_bytes``) are rejected before they are read, and the connection is closed (framing
cannot be trusted after that).

Envelope (version :data:`PROTOCOL_VERSION`)
-------------------------------------------
``{"v": 1, "type": str, "body": {...}, "auth": {...}}``

``auth`` (required when the server has a secret) is ``{"nonce": 32 hex chars, "ts": unix time
[s], "mac": 64 hex chars}``; ``mac = HMAC-SHA256(secret, canonical(envelope without auth.mac))``
where ``canonical`` is ``json.dumps(obj, sort_keys=True, separators=(",", ":"))``. The receiver
rejects a message whose timestamp is more than ``window_s`` away from its clock or whose nonce it
has already seen inside that window (replay protection); replies carry ``body.re`` = the
request's nonce and are signed the same way, so a client can tell a reply to *its* request from a
forged or replayed one.

Requests (client -> server), ``type`` and ``body``:

``run``
    ``{trial_id, gains: {kp, ki, kd}, profile: [[t, value], ...], duration_s}``: queue one
    experiment. The set-point is piecewise constant: ``value`` from time ``t`` on (the first
    point must be at ``t = 0``).
``result``
    ``{trial_id}``: poll a trial (doubles as the heartbeat).
``heartbeat``, ``status``
    ``{}``.
``reset``
    ``{}``: clear a latched fault (explicit operator action).
``abort``
    ``{}``: abort the running experiment (vent).

Replies (server -> client): ``type`` is ``"reply"`` with ``body = {ok: bool, state, ...}``, or
``"error"`` with ``body = {code, message}``; ``code`` in :data:`ERROR_CODES`.

A *trial result* (``body.result`` of a finished trial) is
``{trial_id, status, trajectory: {t, setpoint, y, u, duty_fill, duty_exh, pressure_pa, dt},
y0, started_wall, request}`` with ``status`` ``"ok"``, ``"aborted:<reason>"`` or ``"fault"``.
"""
from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
import re
import struct
import time
from collections import OrderedDict
from typing import Any, Callable, Mapping

PROTOCOL_VERSION = 1
#: Default maximum frame size (bytes of JSON after the 4-byte length).
MAX_FRAME_BYTES = 4 * 1024 * 1024
#: Maximum number of set-point profile points in a request.
MAX_PROFILE_POINTS = 1000
#: Accepted trial ids.
TRIAL_ID_RE = re.compile(r"^[A-Za-z0-9_.:\-]{1,128}$")
REQUEST_TYPES = ("run", "result", "heartbeat", "status", "reset", "abort")
ERROR_CODES = ("malformed", "schema", "version", "unauthorised", "replay", "oversized", "busy",
               "fault", "conflict", "limit", "unknown_trial", "internal", "timeout")
_HEADER = struct.Struct(">I")


class ProtocolError(Exception):
    """A message that cannot be accepted.

    Parameters
    ----------
    code : str
        One of :data:`ERROR_CODES`.
    message : str
        Human-readable reason (logged by the server, returned to the client).
    """

    #: Longest message kept (a hostile frame must not be echoed back or logged in full).
    MAX_MESSAGE = 300

    def __init__(self, code: str, message: str):
        self.code = code
        message = str(message)
        if len(message) > self.MAX_MESSAGE:
            message = message[:self.MAX_MESSAGE - 20] + f"... ({len(message)} chars)"
        self.message = message
        super().__init__(f"{code}: {message}")


# ---- framing ------------------------------------------------------------------------------------

def canonical(obj: Any) -> bytes:
    """Canonical JSON bytes (sorted keys, no spaces, strict: NaN/inf are refused)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def encode_frame(msg: Mapping[str, Any], max_bytes: int = MAX_FRAME_BYTES) -> bytes:
    """One frame: 4-byte length + canonical JSON.

    Raises
    ------
    ProtocolError
        ``oversized`` when the JSON exceeds ``max_bytes``.
    """
    data = canonical(msg)
    if len(data) > max_bytes:
        raise ProtocolError("oversized", f"frame of {len(data)} bytes > limit {max_bytes}")
    return _HEADER.pack(len(data)) + data


def frame_length(header: bytes, max_bytes: int = MAX_FRAME_BYTES) -> int:
    """Decode a 4-byte header, enforcing the size limit."""
    (n,) = _HEADER.unpack(header)
    if n > max_bytes:
        raise ProtocolError("oversized", f"frame of {n} bytes announced > limit {max_bytes}")
    if n == 0:
        raise ProtocolError("malformed", "empty frame")
    return n


def decode_json(data: bytes) -> dict[str, Any]:
    """Parse a frame's payload into a JSON object (strict: NaN/inf literals are malformed)."""
    def bad_constant(c: str) -> Any:
        raise ValueError(f"non-standard JSON constant {c}")
    try:
        obj = json.loads(data.decode("utf-8"), parse_constant=bad_constant)
    except (UnicodeDecodeError, ValueError) as exc:
        raise ProtocolError("malformed", f"not JSON: {exc}") from None
    except RecursionError:  # a deeply nested frame: json's recursion limit, not a server failure
        raise ProtocolError("malformed", "JSON nested too deeply") from None
    if not isinstance(obj, dict):
        raise ProtocolError("malformed", f"a JSON object expected, got {type(obj).__name__}")
    return obj


def recv_exact(sock: Any, n: int) -> bytes:
    """Read exactly ``n`` bytes from a blocking socket (``ConnectionError`` on EOF)."""
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("connection closed")
        buf += chunk
    return bytes(buf)


def recv_frame(sock: Any, max_bytes: int = MAX_FRAME_BYTES) -> dict[str, Any]:
    """Read one frame from a blocking socket and parse it."""
    n = frame_length(recv_exact(sock, 4), max_bytes)
    return decode_json(recv_exact(sock, n))


# ---- schema -------------------------------------------------------------------------------------

def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class Field:
    """One schema field: a type check plus an optional range/predicate.

    Parameters
    ----------
    kind : {"str", "num", "int", "bool", "dict", "list", "any"}
    required : bool
    lo, hi : float, optional
        Inclusive range for numbers, length range for strings and lists.
    check : callable, optional
        ``check(value) -> str | None``: an error message, or None if fine.
    """

    def __init__(self, kind: str, required: bool = True, lo: float | None = None, hi: float | None = None,
                 check: Callable[[Any], str | None] | None = None):
        self.kind, self.required, self.lo, self.hi, self.check = kind, required, lo, hi, check

    def validate(self, name: str, v: Any) -> None:
        """Raise ``ProtocolError("schema", ...)`` unless ``v`` fits."""
        ok = {"str": lambda x: isinstance(x, str), "num": _num,
              "int": lambda x: isinstance(x, int) and not isinstance(x, bool),
              "bool": lambda x: isinstance(x, bool), "dict": lambda x: isinstance(x, dict),
              "list": lambda x: isinstance(x, list), "any": lambda x: True}[self.kind](v)
        if not ok:
            raise ProtocolError("schema", f"field '{name}': expected {self.kind}, got {type(v).__name__} {v!r:.60}")
        size = len(v) if self.kind in ("str", "list") else v if self.kind in ("num", "int") else None
        if size is not None:
            if self.lo is not None and size < self.lo:
                raise ProtocolError("schema", f"field '{name}': {v!r:.60} below {self.lo:g}")
            if self.hi is not None and size > self.hi:
                raise ProtocolError("schema", f"field '{name}': {v!r:.60} above {self.hi:g}")
        if self.check is not None:
            msg = self.check(v)
            if msg:
                raise ProtocolError("schema", f"field '{name}': {msg}")


def validate(obj: Any, schema: Mapping[str, Field], where: str = "", allow_extra: bool = False) -> None:
    """Validate a dict against a schema (required fields, types, ranges; unknown fields refused)."""
    if not isinstance(obj, dict):
        raise ProtocolError("schema", f"{where or 'message'}: expected an object")
    for name, f in schema.items():
        if name not in obj:
            if f.required:
                raise ProtocolError("schema", f"missing field '{where}{name}'")
            continue
        f.validate(where + name, obj[name])
    if not allow_extra:
        extra = [k for k in obj if k not in schema]
        if extra:
            shown = ", ".join(repr(str(k)[:40]) for k in extra[:5])
            more = f" and {len(extra) - 5} more" if len(extra) > 5 else ""
            raise ProtocolError("schema", f"unknown field(s) {shown}{more} in {where or 'message'}")


def _check_trial_id(v: str) -> str | None:
    return None if TRIAL_ID_RE.match(v) else "trial ids are 1-128 characters of A-Z a-z 0-9 _ . : -"


def _check_gains(v: dict) -> str | None:
    try:
        validate(v, {k: Field("num", lo=0.0, hi=1e12) for k in ("kp", "ki", "kd")}, "gains.")
    except ProtocolError as exc:
        return exc.message
    return None


#: Largest policy a run request may carry (weights).
MAX_POLICY_WEIGHTS = 20000


def _check_policy(v: dict) -> str | None:
    """A learned policy as arrays (:meth:`pamtune.control.policy.Policy.to_message`): its spec and
    its flat weights, checked by :meth:`~pamtune.control.policy.Policy.from_message` (numpy only)."""
    from ..control.policy import Policy
    from ..errors import ConfigError

    w = v.get("weights")
    if isinstance(w, list) and len(w) > MAX_POLICY_WEIGHTS:
        return f"at most {MAX_POLICY_WEIGHTS} weights"
    try:
        Policy.from_message(v)
    except (ConfigError, KeyError, TypeError, ValueError) as exc:
        return str(exc)[:200]
    return None


def _check_profile(v: list) -> str | None:
    prev = -1.0
    for j, pt in enumerate(v):
        if not (isinstance(pt, list) and len(pt) == 2 and _num(pt[0]) and _num(pt[1])):
            return f"point {j}: expected [t, value] with finite numbers, got {pt!r:.60}"
        if pt[0] < 0 or pt[0] < prev:
            return f"point {j}: times must be >= 0 and non-decreasing"
        if j == 0 and pt[0] != 0:
            return "the first point must be at t = 0"
        prev = pt[0]
    return None


ENVELOPE = {"v": Field("int"), "type": Field("str", lo=1, hi=32), "body": Field("dict"),
            "auth": Field("dict", required=False)}
AUTH = {"nonce": Field("str", lo=32, hi=32, check=lambda s: None if re.fullmatch(r"[0-9a-f]{32}", s) else "32 hex digits"),
        "ts": Field("num"), "mac": Field("str", lo=64, hi=64)}
BODIES: dict[str, dict[str, Field]] = {
    "run": {"trial_id": Field("str", check=_check_trial_id), "gains": Field("dict", check=_check_gains),
            "profile": Field("list", lo=1, hi=MAX_PROFILE_POINTS, check=_check_profile),
            "duration_s": Field("num", lo=1e-3, hi=3600.0),
            # a learned control law instead of the PID (the gains stay: the known-good reset, limits)
            "policy": Field("dict", required=False, check=_check_policy)},
    "result": {"trial_id": Field("str", check=_check_trial_id)},
    "heartbeat": {}, "status": {}, "reset": {}, "abort": {},
}


def validate_request(msg: dict[str, Any]) -> None:
    """Validate a request envelope and its body (raises :class:`ProtocolError`)."""
    validate(msg, ENVELOPE)
    if msg["v"] != PROTOCOL_VERSION:
        raise ProtocolError("version", f"protocol version {msg['v']} not supported (server speaks {PROTOCOL_VERSION})")
    if msg["type"] not in BODIES:
        raise ProtocolError("schema", f"unknown message type {msg['type']!r}; one of {', '.join(BODIES)}")
    if "auth" in msg:
        validate(msg["auth"], AUTH, "auth.")
    validate(msg["body"], BODIES[msg["type"]], "body.")


def validate_reply(msg: dict[str, Any]) -> None:
    """Validate a reply envelope (the body is free-form but must be an object)."""
    validate(msg, ENVELOPE)
    if msg["v"] != PROTOCOL_VERSION:
        raise ProtocolError("version", f"reply of protocol version {msg['v']}")
    if msg["type"] not in ("reply", "error"):
        raise ProtocolError("schema", f"reply type {msg['type']!r}")
    if "auth" in msg:
        validate(msg["auth"], AUTH, "auth.")


# ---- authentication -----------------------------------------------------------------------------

def mac_of(secret: bytes, msg: Mapping[str, Any]) -> str:
    """HMAC-SHA256 of the canonical message with ``auth.mac`` left out."""
    m = dict(msg)
    auth = dict(m.get("auth") or {})
    auth.pop("mac", None)
    m["auth"] = auth
    return hmac.new(secret, canonical(m), hashlib.sha256).hexdigest()


def make_message(mtype: str, body: Mapping[str, Any], secret: bytes | None = None,
                 now: float | None = None) -> dict[str, Any]:
    """Build an envelope; signed (fresh nonce, timestamp, MAC) when ``secret`` is given."""
    msg: dict[str, Any] = {"v": PROTOCOL_VERSION, "type": mtype, "body": dict(body)}
    if secret:
        msg["auth"] = {"nonce": os.urandom(16).hex(), "ts": float(time.time() if now is None else now)}
        msg["auth"]["mac"] = mac_of(secret, msg)
    return msg


class ReplayGuard:
    """Check MACs, timestamps and nonces of signed messages.

    Parameters
    ----------
    secret : bytes
        Shared secret.
    window_s : float
        Accepted clock difference; nonces are remembered this long (twice, to be safe).
    max_nonces : int
        Bound on remembered nonces (oldest forgotten first; those are outside the window anyway
        at sane message rates).
    """

    def __init__(self, secret: bytes, window_s: float = 30.0, max_nonces: int = 100_000):
        self.secret = secret
        self.window_s = float(window_s)
        self.max_nonces = int(max_nonces)
        self._seen: OrderedDict[str, float] = OrderedDict()

    def remember(self, nonce: str, ts: float) -> None:
        """Treat ``nonce`` (used at time ``ts``) as seen: nonces of state-changing requests are
        journalled and remembered across a server restart."""
        self._seen[str(nonce)] = float(ts)
        self._seen.move_to_end(str(nonce), last=False)

    def check(self, msg: Mapping[str, Any], now: float | None = None) -> str:
        """Verify ``msg``; returns its nonce.

        Raises
        ------
        ProtocolError
            ``unauthorised`` (no auth, bad MAC, stale timestamp) or ``replay`` (nonce seen).
        """
        now = time.time() if now is None else now
        auth = msg.get("auth")
        if not isinstance(auth, dict) or "mac" not in auth:
            raise ProtocolError("unauthorised", "message not signed (this server requires the shared secret)")
        if not hmac.compare_digest(mac_of(self.secret, msg), str(auth["mac"])):
            raise ProtocolError("unauthorised", "bad MAC (wrong secret or altered message)")
        ts = float(auth["ts"])
        if abs(now - ts) > self.window_s:
            raise ProtocolError("unauthorised", f"timestamp {now - ts:+.1f} s off (window {self.window_s:g} s)")
        nonce = str(auth["nonce"])
        while self._seen and (next(iter(self._seen.values())) < now - 2 * self.window_s or len(self._seen) >= self.max_nonces):
            self._seen.popitem(last=False)
        if nonce in self._seen:
            raise ProtocolError("replay", "nonce already used (replayed message)")
        self._seen[nonce] = now
        return nonce


def verify_reply(msg: Mapping[str, Any], secret: bytes | None, request_nonce: str | None,
                 window_s: float = 30.0) -> None:
    """Client side: a signed reply must carry a valid MAC and answer ``request_nonce``."""
    if not secret:
        return
    auth = msg.get("auth")
    if not isinstance(auth, dict) or "mac" not in auth:
        raise ProtocolError("unauthorised", "unsigned reply from a server that should share our secret")
    if not hmac.compare_digest(mac_of(secret, msg), str(auth["mac"])):
        raise ProtocolError("unauthorised", "reply with a bad MAC")
    if abs(time.time() - float(auth.get("ts", 0))) > window_s:
        raise ProtocolError("unauthorised", "stale reply timestamp")
    if request_nonce is not None and msg.get("body", {}).get("re") != request_nonce:
        raise ProtocolError("replay", "reply does not answer our request (replayed or crossed reply)")


def parse_url(url: str, field: str = "url") -> tuple[str, int]:
    """``"tcp://HOST:PORT"`` -> ``(host, port)``."""
    from ..errors import ConfigError
    allowed = "tcp://HOST:PORT, e.g. tcp://127.0.0.1:5555"
    s = str(url)
    if s.startswith("tcp://"):
        s = s[6:]
    elif "://" in s:
        raise ConfigError(field, url, allowed)
    host, sep, port = s.rpartition(":")
    if not sep or not host or not port.isdigit() or not (0 < int(port) < 65536):
        raise ConfigError(field, url, allowed)
    return host.strip("[]"), int(port)


def request_digest(body: Mapping[str, Any]) -> str:
    """SHA-256 of a run request's content (gains, profile, duration, and the policy when there is
    one): detects a reused trial id."""
    key = {k: body[k] for k in ("gains", "profile", "duration_s", "policy") if k in body}
    return hashlib.sha256(canonical(key)).hexdigest()


__all__ = ["PROTOCOL_VERSION", "MAX_FRAME_BYTES", "ProtocolError", "encode_frame", "recv_frame",
           "decode_json", "frame_length", "validate_request", "validate_reply", "make_message",
           "ReplayGuard", "verify_reply", "mac_of", "canonical", "parse_url", "request_digest", "Field",
           "validate"]
