"""Bench client: Lazy-Pirate requests with trial ids, and the study's :class:`BenchEvaluator`.

:class:`BenchClient` sends each request on a TCP connection and waits ``timeout_s`` for the
reply; on a timeout, a broken connection or an unreadable reply it closes the socket,
reconnects and sends the request again (a fresh nonce each time: a re-sent signed message
would be a replay), up to ``retries`` times with a growing back-off ("Lazy Pirate", ZeroMQ
guide ch. 4). Experiments are idempotent through their trial id: the server replays a stored
result instead of running a trial twice, also after a restart of either side.

:class:`BenchEvaluator` implements :class:`pamtune.study.Evaluator`: each row of ``X`` is one
experiment (a step of the parameter set's scenario), costed on the client with the same
objective code as in simulation (:func:`pamtune.bench.metrics.trajectory_metrics`).
Status codes: 0 ok, 5 aborted by the bench's safety (``aborted:<reason>``), 6 fault.
"""
from __future__ import annotations

import logging
import socket
import time
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError, PamtuneError
from . import protocol as pr
from .metrics import STATUS_FAULT, metrics_batch, status_code

log = logging.getLogger("pamtune.bench.client")


class BenchError(PamtuneError):
    """A bench request failed for good."""


class BenchUnavailable(BenchError):
    """No reply after all retries (server down or network broken)."""


class BenchRefused(BenchError):
    """The server refused the request (``code``: fault, conflict, unauthorised, schema, ...)."""

    def __init__(self, code: str, message: str):
        self.code = code
        super().__init__(f"bench refused the request: {code}: {message}")


class BenchClient:
    """A Lazy-Pirate client of the bench server.

    Parameters
    ----------
    url : str
        ``tcp://HOST:PORT``.
    secret : bytes or str, optional
        Shared secret (signs requests, verifies replies).
    timeout_s : float
        Reply timeout per attempt [s].
    retries : int
        Re-sends after a timeout or a broken connection before :class:`BenchUnavailable`.
    poll_s : float
        Interval of result polls while a trial runs (each poll is also the heartbeat the
        server's client watchdog waits for).
    max_backoff_s : float
        Cap of the exponential back-off between attempts.
    """

    def __init__(self, url: str, secret: bytes | str | None = None, timeout_s: float = 2.0, retries: int = 20,
                 poll_s: float = 0.05, max_backoff_s: float = 1.0, max_frame_bytes: int = pr.MAX_FRAME_BYTES):
        self.host, self.port = pr.parse_url(url, "url")
        self.url = url
        self.secret = secret.encode() if isinstance(secret, str) else secret
        if timeout_s <= 0:
            raise ConfigError("timeout_s", timeout_s, "a positive timeout [s]")
        if retries < 0:
            raise ConfigError("retries", retries, "an integer >= 0")
        self.timeout_s, self.retries, self.poll_s = float(timeout_s), int(retries), float(poll_s)
        self.max_backoff_s = float(max_backoff_s)
        self.max_frame = int(max_frame_bytes)
        self.sock: socket.socket | None = None
        self.stats = {"requests": 0, "retries": 0, "reconnects": 0}
        self._contacted = False  # a valid reply was received once: refusals then mean a restart

    def close(self) -> None:
        """Close the connection (a later request reconnects)."""
        if self.sock is not None:
            try:
                self.sock.close()
            finally:
                self.sock = None

    def __enter__(self) -> "BenchClient":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _connect(self) -> socket.socket:
        if self.sock is None:
            try:
                self.sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
            except socket.gaierror as exc:
                raise BenchUnavailable(f"bench {self.url}: cannot resolve host {self.host!r} ({exc.strerror or exc})") from None
            except (ConnectionRefusedError, OSError) as exc:
                if self._contacted or isinstance(exc, (socket.timeout, TimeoutError)):
                    raise
                # nothing has ever answered here: a refusal is not a transient fault, fail fast
                why = "connection refused" if isinstance(exc, ConnectionRefusedError) else (exc.strerror or str(exc))
                raise BenchUnavailable(f"no bench server at {self.url} ({why}): start it with 'pamtune bench "
                                       "serve ...' or check the host and port") from None
            self.sock.settimeout(self.timeout_s)
            self.stats["reconnects"] += 1
        return self.sock

    def _budget_s(self) -> float:
        return sum(min(self.max_backoff_s, 0.05 * 2 ** k) + self.timeout_s for k in range(self.retries))

    def request(self, mtype: str, body: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Send one request and return the reply body (Lazy Pirate).

        Raises
        ------
        BenchRefused
            The server answered with an error (other than ``busy``, which is waited out).
        BenchUnavailable
            No valid reply after ``retries`` re-sends.
        """
        body = dict(body or {})
        attempt = 0
        last_err: Exception | None = None
        while attempt <= self.retries:
            msg = pr.make_message(mtype, body, self.secret)
            nonce = (msg.get("auth") or {}).get("nonce")
            self.stats["requests"] += 1
            try:
                sock = self._connect()
                sock.sendall(pr.encode_frame(msg, self.max_frame))
                reply = pr.recv_frame(sock, 1 << 30)
                pr.validate_reply(reply)
                code0 = reply["body"].get("code") if reply["type"] == "error" else None
                if code0 in ("unauthorised", "replay", "schema", "version"):
                    # refused outright: an unverifiable error reply can only make us stop, never accept
                    raise BenchRefused(reply["body"]["code"], str(reply["body"].get("message", "")))
                if code0 in ("busy", "timeout") and reply["body"].get("re") is None:
                    # answered before our request was read (connection cap, slow frame): try again
                    raise pr.ProtocolError(code0, str(reply["body"].get("message", ""))[:200])
                pr.verify_reply(reply, self.secret, nonce)
            except pr.ProtocolError as exc:
                last_err = exc
            except (OSError, ConnectionError) as exc:  # includes socket.timeout
                last_err = exc
            else:
                rb = reply["body"]
                if reply["type"] == "error":
                    code = rb.get("code", "internal")
                    if code == "busy":
                        time.sleep(self.poll_s)
                        continue  # not a network failure: wait for the queue
                    raise BenchRefused(code, rb.get("message", ""))
                self._contacted = True
                return rb
            self.close()
            attempt += 1
            self.stats["retries"] += 1
            if attempt <= self.retries:
                wait = min(self.max_backoff_s, 0.05 * 2 ** (attempt - 1))
                what = _describe(last_err)
                if attempt == 1:  # say once what is happening (a restart of the server, a lossy link)
                    log.warning("bench %s: %s; retrying (up to %d times, at most about %.0f s)", self.url, what,
                                self.retries, self._budget_s())
                else:
                    log.info("bench %s: %s; retry %d/%d in %.2f s", self.url, what, attempt, self.retries, wait)
                time.sleep(wait)
        raise BenchUnavailable(f"no reply from {self.url} after {self.retries + 1} attempts ({_describe(last_err)})")

    # ---- convenience -----------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """The server's full status."""
        return self.request("status")

    def reset_fault(self) -> dict[str, Any]:
        """Clear a latched fault (an explicit operator action)."""
        return self.request("reset")

    def abort(self) -> dict[str, Any]:
        """Abort the running experiment."""
        return self.request("abort")

    def submit(self, trial_id: str, gains: Mapping[str, float], profile: Sequence[Sequence[float]],
               duration_s: float, policy: Any = None) -> dict[str, Any]:
        """Queue a trial (or get its stored result); returns the reply body. ``policy``: a learned
        :class:`pamtune.control.policy.Policy` run instead of the PID (sent as arrays)."""
        body = {"trial_id": str(trial_id), "gains": {k: float(gains[k]) for k in ("kp", "ki", "kd")},
                "profile": [[float(t), float(v)] for t, v in profile], "duration_s": float(duration_s)}
        if policy is not None:
            body["policy"] = policy.to_message()
        return self.request("run", body)

    def run_trial(self, trial_id: str, gains: Mapping[str, float], profile: Sequence[Sequence[float]],
                  duration_s: float, timeout_s: float | None = None, policy: Any = None) -> dict[str, Any]:
        """Run one trial to its result (submits, polls, re-submits if the server lost it); with
        ``policy`` the server runs that learned policy instead of the PID.

        Returns
        -------
        dict
            The trial result (``status``, ``trajectory``, ...).
        """
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        r = self.submit(trial_id, gains, profile, duration_s, policy)
        while True:
            if r.get("state") == "done":
                return r["result"]
            if r.get("state") == "retry":
                r = self.submit(trial_id, gains, profile, duration_s, policy)
                continue
            if deadline is not None and time.monotonic() > deadline:
                raise BenchUnavailable(f"trial {trial_id} not finished within {timeout_s} s")
            time.sleep(self.poll_s)
            try:
                r = self.request("result", {"trial_id": trial_id})
            except BenchRefused as exc:
                if exc.code != "unknown_trial":
                    raise
                log.warning("bench: trial %s unknown to the server (restarted?); submitting again", trial_id)
                r = self.submit(trial_id, gains, profile, duration_s, policy)


def _describe(exc: Exception | None) -> str:
    """One line for a failed attempt."""
    if isinstance(exc, (socket.timeout, TimeoutError)):
        return "no reply in time (timeout)"
    if isinstance(exc, ConnectionRefusedError):
        return "connection refused (server restarting?)"
    if isinstance(exc, (ConnectionResetError, BrokenPipeError)):
        return "connection reset"
    if isinstance(exc, pr.ProtocolError):
        return f"bad or unverifiable reply ({exc.code}: {exc.message})"
    return str(exc)


class BenchEvaluator:
    """Evaluate gain vectors on a bench server (the :class:`pamtune.study.Evaluator` protocol).

    Parameters
    ----------
    url : str
        ``tcp://HOST:PORT`` of ``pamtune bench serve``.
    params : ParameterSet or str
        The system: its scenario gives the set-point step and duration; gains not in ``names``
        come from its ``[controller]`` table.
    objective : str or callable
        Objective name (``pamtune.objectives``) or callable on the metric dict.
    names : sequence of str
        Columns of ``X`` (a subset of kp, ki, kd).
    secret : bytes or str, optional
    profile : list of (t, value) or pamtune.sim.scenario.Scenario, optional
        Set-point profile, piecewise constant (default: the set's own ``[scenario]`` profile, else
        its step). A ``Scenario`` gives it (:meth:`~pamtune.sim.scenario.Scenario.bench_profile`)
        and its duration.
    duration_s : float, optional
        Experiment duration (default ``scenario.duration_s``).
    policy : (MLPSpec, array), optional
        Tune a learned policy instead of gains: ``(spec, w0)``; a row of ``X`` is then a weight
        offset (names ``w000``, ...), the server runs ``Policy(spec, w0 + row)`` (sent as arrays)
        within the same safety limits. ``names`` is ignored.
    **client_kw
        :class:`BenchClient` options (``timeout_s``, ``retries``, ``poll_s``).
    """

    noisy = True
    #: One experiment at a time (the bench is one plant).
    preferred_batch = 1

    def __init__(self, url: str, params: Any, objective: Any = "iae", names: Sequence[str] = ("kp", "ki", "kd"),
                 secret: bytes | str | None = None, profile: Any = None,
                 duration_s: float | None = None, policy: Any = None, **client_kw: Any):
        from .. import objectives
        from ..sim import as_params
        from ..sim.scenario import Scenario, of_params
        self.params = as_params(params)
        self.policy = None
        if policy is not None:   # (spec, w0): the rows are weight offsets
            spec, w0 = policy
            self.policy = (spec, np.asarray(w0, dtype=float).reshape(spec.n_weights))
            names = [f"w{j:03d}" for j in range(spec.n_weights)]
            self.free_parameters = True   # not simulator fields (Study's bounds check)
        self.names = list(names)
        bad = [] if policy is not None else [n for n in self.names if n not in ("kp", "ki", "kd")]
        if bad or not self.names:
            raise ConfigError("names", names, "a non-empty subset of kp, ki, kd")
        self.objective = objectives.get(objective)
        self.objective_name = getattr(self.objective, "name", str(objective))
        p = self.params
        sp = p["scenario.setpoint"]
        if profile is None or isinstance(profile, Scenario):   # the shared scenario object's profile
            scn = profile if profile is not None else (of_params(p) or Scenario.step())   # the set's own
            y0 = p["load.initial_angle_deg"] if p["load.type"] == "arm" else p["load.initial_position_m"]
            ts = p["scenario.step_time_s"] if scn.step_time_s is None else scn.step_time_s
            spf = sp if scn.setpoint is None else scn.setpoint
            if duration_s is None:
                duration_s = scn.duration_s
            profile = scn.bench_profile(y0, spf, ts, float(duration_s if duration_s is not None
                                                           else p["scenario.duration_s"]))
        self.profile = [(float(t), float(v)) for t, v in profile]
        self.duration_s = float(duration_s if duration_s is not None else p["scenario.duration_s"])
        self.client = BenchClient(url, secret=secret, **client_kw)
        self.last_results: list[dict[str, Any]] = []

    def evaluate(self, X: np.ndarray, trial_ids: list[str]) -> Any:
        """Run one experiment per row of ``X``; never raises for a failed experiment.

        Returns
        -------
        EvalResult
            ``costs`` (inf for aborted trials), ``status`` (0 ok, 5 aborted, 6 fault), metrics.
        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[1] != len(self.names):
            raise ConfigError("X", X.shape, f"(n, {len(self.names)}) columns {self.names}")
        if len(trial_ids) != X.shape[0]:
            raise ConfigError("trial_ids", len(trial_ids), f"{X.shape[0]} ids, one per row")
        results = []
        for row, tid in zip(X, trial_ids):
            gains = {k: float(self.params[f"controller.{k}"]) for k in ("kp", "ki", "kd")}
            pol = None
            if self.policy is not None:
                from ..control.policy import Policy
                pol = Policy(self.policy[0], self.policy[1] + row)
            else:
                gains.update({n: float(v) for n, v in zip(self.names, row)})
            try:
                res = self._run(tid, gains, pol)
            except BenchRefused as exc:
                if exc.code == "fault":
                    raise  # a latched fault needs a person; the study stops and resumes later
                log.error("bench refused trial %s: %s", tid, exc)
                res = {"trial_id": tid, "status": f"aborted:{exc.code}", "detail": str(exc), "trajectory": {},
                       "request": {"duration_s": self.duration_s}}
            results.append(res)
        self.last_results = results
        m = metrics_batch(results)
        costs = np.asarray(self.objective(m), dtype=float).reshape(-1)
        status = np.array([status_code(r.get("status", "fault")) for r in results], dtype=int)
        costs = np.where(status == 0, costs, np.inf)
        metrics = {k: v for k, v in m.items() if k != "status"}
        why = [str(r.get("status")) + (f" ({r['detail']})" if r.get("detail") and r.get("status") != "ok" else "")
               for r in results]
        for w, c in zip(why, costs):
            if not np.isfinite(c):
                log.warning("bench trial failed: %s", w)
        from ..study.evaluator import EvalResult

        return EvalResult(costs, status, metrics, {"bench_status": why})

    def _run(self, trial_id: str, gains: Mapping[str, float], policy: Any = None) -> dict[str, Any]:
        return self.client.run_trial(trial_id, gains, self.profile, self.duration_s, policy=policy)

    def describe(self) -> dict[str, Any]:
        """What a resumed study compares (not the URL: a bench may come back on another port)."""
        d = {"kind": "bench", "objective": self.objective_name, "names": self.names,
             "profile": [list(p) for p in self.profile], "duration_s": self.duration_s}
        if self.policy is not None:
            d["policy"] = {"spec": self.policy[0].to_json(), "w0": [float(v) for v in self.policy[1]]}
        return d

    def close(self) -> None:
        """Close the connection."""
        self.client.close()


class OfflineBenchEvaluator(BenchEvaluator):
    """:class:`BenchEvaluator` on an in-process :class:`~pamtune.bench.server.OfflineBench`.

    The same experiments, costing and status codes as on ``pamtune bench serve --driver
    virtual``, without sockets and faster than real time; :attr:`bench_time` accumulates the
    plant seconds of each experiment and of the reset after it (``experiment_s``, ``reset_s``
    lists), so a caller can add the optimiser's compute time the reset does not hide.

    Parameters
    ----------
    params, objective, names, profile, duration_s
        As :class:`BenchEvaluator`.
    seed : int, optional
        Seed of the virtual bench's sensor and disturbance models.
    rate_hz : float, optional
        Control rate of the virtual bench.
    """

    def __init__(self, params: Any, objective: Any = "iae", names: Sequence[str] = ("kp", "ki", "kd"),
                 profile: Sequence[Sequence[float]] | None = None, duration_s: float | None = None,
                 seed: int | None = None, rate_hz: float | None = None, policy: Any = None):
        from .server import OfflineBench
        super().__init__("tcp://127.0.0.1:1", params, objective, names, profile=profile, duration_s=duration_s,
                         policy=policy)
        self.bench = OfflineBench(self.params, seed=seed, rate_hz=rate_hz)
        self.experiment_s: list[float] = []
        self.reset_s: list[float] = []

    def _run(self, trial_id: str, gains: Mapping[str, float], policy: Any = None) -> dict[str, Any]:
        if self.bench.server.state == "fault":
            raise BenchRefused("fault", f"fault latched ({self.bench.server.fault_reason})")
        res, te, tr = self.bench.run(trial_id, gains, self.profile, self.duration_s, policy=policy)
        self.experiment_s.append(te)
        self.reset_s.append(tr)
        return res

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "kind": "offline-bench"}


__all__ = ["BenchClient", "BenchEvaluator", "OfflineBenchEvaluator", "BenchError", "BenchUnavailable", "BenchRefused", "STATUS_FAULT"]
