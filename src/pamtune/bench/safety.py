"""Safety limits enforced by the bench server, whatever the client asks.

Limits come from the config's ``[bench]`` table (``params.extra["bench"]``); every key is
optional. Defaults (``y0`` = the parameter set's initial output, ``sp`` = its set-point,
``step = |sp - y0|``; gains = its ``[controller]`` gains, the *known-good* set):

=====================  =====================================================  ==========================
key                    meaning                                                default
=====================  =====================================================  ==========================
``kp_max`` etc.        largest accepted gain (requests above: not run,        100 x the known-good gain
                       status ``aborted:gain_limit``)                          (100 x the largest one if 0)
``duty_max``           saturation of the PID output (PWM duty)                the config's output limit
``y_min``, ``y_max``   position range; leaving it aborts and vents            ``min(y0, sp) - step/2``,
                                                                              ``max(y0, sp) + step/2``
``max_duration_s``     longest experiment accepted                            10
``sensor_timeout_s``   age of the newest sample that trips the stall          0.2 (6 frames at 30 Hz)
                       watchdog (vent, latched fault)
``client_timeout_s``   wall seconds without any request during an             3
                       experiment: with ``on_client_stall = "abort"``
                       abort and vent (not latched)
``on_client_stall``    ``"finish"``: a silent client does not stop the        ``"finish"``
                       experiment (it ends at its duration within every
                       limit; its result is answered when the client
                       returns, not run again); ``"abort"``: abort, vent,
                       run again when asked
``reset_min_s``        minimum vent time after an experiment                  2 (the thesis's reset)
``reset_max_s``        at-rest check gives up: latched fault                  10
``rest_band``          at rest: measured range over ``rest_window_s`` below   step/50
``rest_window_s``                                                             0.5
``on_abort``           ``"vent"`` or ``"hold"`` (see below)                   ``"vent"``
``latch_on``           trip reasons that latch the fault                      sensor_stall, sensor_invalid,
                                                                              driver, not_at_rest
``good_kp`` etc.       the known-good gains                                   the ``[controller]`` gains
=====================  =====================================================  ==========================

Abort policy. On any abort the experiment's gains are dropped at once. With ``on_abort =
"vent"`` (default) the fill valve closes and the exhaust opens: a vented McKibben muscle
lengthens and the load goes back to its passive rest on its spring, which is the safe state of
both thesis benches (arm on its return spring, mass on its beam). With ``on_abort = "hold"``
the server switches to the known-good gains and holds the experiment's start position during
the reset (for loads that must not drop), then vents as after every experiment. A sensor
stall always vents (nothing to hold with). Range trips (the trial's own gains overshooting)
abort the trial without latching, so that a study can continue after the reset; the bench's own
faults (sensor stall or invalid samples, driver or plant failure, not at rest after a reset)
latch until an explicit ``reset`` command.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..errors import ConfigError

LATCHABLE = ("sensor_stall", "sensor_invalid", "driver", "not_at_rest", "range", "client_stall")
_KEYS = {"kp_max", "ki_max", "kd_max", "duty_max", "y_min", "y_max", "max_duration_s", "sensor_timeout_s",
         "client_timeout_s", "reset_min_s", "reset_max_s", "rest_band", "rest_window_s", "on_abort", "latch_on",
         "good_kp", "good_ki", "good_kd", "virtual", "beaglebone", "state_dir", "rate_hz", "max_frame_bytes",
         "max_connections", "frame_timeout_s", "idle_timeout_s", "on_client_stall",
         "invalid_ticks"}


@dataclass
class BenchLimits:
    """The safety limits of a bench (see the module docstring for the defaults)."""

    kp_max: float
    ki_max: float
    kd_max: float
    duty_max: float
    y_min: float
    y_max: float
    max_duration_s: float = 10.0
    sensor_timeout_s: float = 0.2
    client_timeout_s: float = 3.0
    reset_min_s: float = 2.0
    reset_max_s: float = 10.0
    rest_band: float = 0.1
    rest_window_s: float = 0.5
    on_abort: str = "vent"
    latch_on: tuple[str, ...] = ("sensor_stall", "sensor_invalid", "driver", "not_at_rest")
    good_gains: dict[str, float] = field(default_factory=dict)
    invalid_ticks: int = 3
    on_client_stall: str = "finish"

    @classmethod
    def from_params(cls, params: Any) -> "BenchLimits":
        """Limits from ``params.extra["bench"]`` with the documented defaults."""
        b = dict(params.extra.get("bench") or {})
        unknown = set(b) - _KEYS
        if unknown:
            k = sorted(unknown)[0]
            raise ConfigError(f"bench.{k}", b[k], "one of " + ", ".join(sorted(_KEYS)))
        good = {g: float(b.get(f"good_{g}", params[f"controller.{g}"])) for g in ("kp", "ki", "kd")}
        top = max(good.values()) or 1.0
        if params["load.type"] == "arm":
            y0 = params["load.initial_angle_deg"]
        else:
            y0 = params["load.initial_position_m"]
        sp = params["scenario.setpoint"]
        step = abs(sp - y0) or 1.0

        def num(key: str, default: float, lo: float = 0.0, positive: bool = False) -> float:
            v = b.get(key, default)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < lo or (positive and v <= 0):
                raise ConfigError(f"bench.{key}", v, f"a finite number {'>' if positive else '>='} {lo:g}")
            return float(v)

        lim = cls(
            kp_max=num("kp_max", 100 * (good["kp"] or top)), ki_max=num("ki_max", 100 * (good["ki"] or top)),
            kd_max=num("kd_max", 100 * (good["kd"] or top)),
            duty_max=num("duty_max", params["controller.output_limit"]),
            y_min=num("y_min", min(y0, sp) - step / 2, lo=-math.inf), y_max=num("y_max", max(y0, sp) + step / 2, lo=-math.inf),
            max_duration_s=num("max_duration_s", 10.0, positive=True),
            sensor_timeout_s=num("sensor_timeout_s", 0.2, positive=True),
            client_timeout_s=num("client_timeout_s", 3.0, positive=True),
            reset_min_s=num("reset_min_s", 2.0), reset_max_s=num("reset_max_s", 10.0, positive=True),
            rest_band=num("rest_band", step / 50, positive=True), rest_window_s=num("rest_window_s", 0.5, positive=True),
            on_abort=b.get("on_abort", "vent"), latch_on=tuple(b.get("latch_on", cls.latch_on)), good_gains=good,
            invalid_ticks=int(num("invalid_ticks", 3, lo=1)),
            on_client_stall=b.get("on_client_stall", "finish"),
        )
        if lim.on_client_stall not in ("finish", "abort"):
            raise ConfigError("bench.on_client_stall", lim.on_client_stall, "'finish' or 'abort'")
        if lim.duty_max > 1.0:
            raise ConfigError("bench.duty_max", lim.duty_max, "a duty in [0, 1]")
        if lim.on_abort not in ("vent", "hold"):
            raise ConfigError("bench.on_abort", lim.on_abort, "'vent' or 'hold'")
        bad = [r for r in lim.latch_on if r not in LATCHABLE]
        if bad:
            raise ConfigError("bench.latch_on", bad[0], "reasons among " + ", ".join(LATCHABLE))
        if not lim.y_min < lim.y_max:
            raise ConfigError("bench.y_min", lim.y_min, f"below bench.y_max = {lim.y_max:g}")
        if lim.reset_max_s < lim.reset_min_s:
            raise ConfigError("bench.reset_max_s", lim.reset_max_s, f">= bench.reset_min_s = {lim.reset_min_s:g}")
        return lim

    def check_request(self, body: Mapping[str, Any]) -> str | None:
        """Reason to refuse a run request (``gain_limit``, ``duration``, ``setpoint_range``), or None."""
        g = body["gains"]
        for k in ("kp", "ki", "kd"):
            if g[k] > getattr(self, f"{k}_max"):
                return "gain_limit"
        if body["duration_s"] > self.max_duration_s:
            return "duration"
        for _, v in body["profile"]:
            if not (self.y_min <= v <= self.y_max):
                return "setpoint_range"
        return None

    def explain_request(self, body: Mapping[str, Any], reason: str) -> str:
        """One line: why :meth:`check_request` refused ``body`` with ``reason``."""
        if reason == "gain_limit":
            over = [f"{k} = {body['gains'][k]:g} > bench.{k}_max = {getattr(self, f'{k}_max'):g}"
                    for k in ("kp", "ki", "kd") if body["gains"][k] > getattr(self, f"{k}_max")]
            return "; ".join(over)
        if reason == "duration":
            return f"duration {body['duration_s']:g} s > bench.max_duration_s = {self.max_duration_s:g} s"
        if reason == "setpoint_range":
            return f"set-point outside [{self.y_min:g}, {self.y_max:g}] (bench.y_min, bench.y_max)"
        return reason

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (for ``status`` replies and logs)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


class SafetyMonitor:
    """Per-tick checks during an experiment (and the sensor checks at all times).

    Parameters
    ----------
    limits : BenchLimits
    """

    def __init__(self, limits: BenchLimits):
        self.limits = limits
        self._invalid = 0

    def reset(self) -> None:
        """Forget counters (start of an experiment)."""
        self._invalid = 0

    def check(self, value: float, age_s: float, ok: bool, client_idle_s: float, running: bool) -> str | None:
        """Trip reason for this tick, or None.

        Parameters
        ----------
        value, age_s, ok : float, float, bool
            The reading.
        client_idle_s : float
            Wall seconds since the last request of any client.
        running : bool
            An experiment is running (client and range checks apply only then).
        """
        lim = self.limits
        if age_s > lim.sensor_timeout_s:
            return "sensor_stall"
        if not ok or not math.isfinite(value):
            self._invalid += 1
            if self._invalid >= lim.invalid_ticks:
                return "sensor_invalid"
            return None
        self._invalid = 0
        if running:
            if not (lim.y_min <= value <= lim.y_max):
                return "range"
            if client_idle_s > lim.client_timeout_s:
                return "client_stall"
        return None


__all__ = ["BenchLimits", "SafetyMonitor", "LATCHABLE"]
