"""Bench drivers: valve outputs and position inputs behind a small interface.

A :class:`Driver` has two halves:

* a **valve output** (:class:`ValveOutput`): ``set_duties(fill, exhaust)`` with PWM duties in
  [0, 1] (fill valve for positive PID output, exhaust valve for negative) and ``vent()``;
* a **position input** (:class:`PositionInput`): ``read(now)`` -> :class:`Reading` (value, the age
  of the newest sample, whether it is valid, pressure where available).

plus ``advance(now)``, called once per tick before reading (a no-op for hardware; the virtual
plant steps its physics up to ``now`` there).

Implementations:

:class:`BBIOValves`
    BeagleBone Black hardware PWM through ``Adafruit_BBIO.PWM`` (imported only here, when the
    driver is created). **Untested in CI**: the package exists only on the board.
:class:`UdpAngleInput`
    The camera tracker's UDP angle stream (:mod:`pamtune.sensing.stream`).
:class:`AnalogInput`
    An analog sensor (capacitive displacement) through an :class:`ADC` (``read() -> [0, 1]``),
    scaled linearly; :class:`BBIOAdc` reads a BeagleBone ADC pin, :class:`StubADC` returns what a
    test sets.
:class:`VirtualDriver`
    The simulated plant (:class:`pamtune.bench.virtual.VirtualPlant`) with the sensor and
    disturbance models of :mod:`pamtune.sensing.models`.
"""
from __future__ import annotations

import abc
import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from ..errors import ConfigError


@dataclass(frozen=True)
class Reading:
    """One position measurement.

    Attributes
    ----------
    value : float
        Position (m) or angle (deg); NaN when invalid.
    age_s : float
        Age of the newest sample at the time of the read [s] (inf if none yet).
    ok : bool
        Valid sample (tracker status ok, ADC in range).
    pressure_pa : float
        Muscle gauge pressure where a sensor exists, else NaN.
    y_true : float
        Virtual driver only: the true output (NaN otherwise).
    """

    value: float
    age_s: float
    ok: bool
    pressure_pa: float = math.nan
    y_true: float = math.nan


class ValveOutput(abc.ABC):
    """PWM duties of the fill and exhaust valves."""

    @abc.abstractmethod
    def set_duties(self, fill: float, exhaust: float) -> None:
        """Command both valves (duties in [0, 1])."""

    def vent(self) -> None:
        """Close the fill valve and open the exhaust: the muscle's passive safe state."""
        self.set_duties(0.0, 1.0)

    def close(self) -> None:
        """Release the hardware (vents first)."""
        self.vent()


class PositionInput(abc.ABC):
    """A position (or angle) sensor."""

    @abc.abstractmethod
    def read(self, now: float) -> Reading:
        """The newest measurement at time ``now`` (the loop's clock, s)."""

    def close(self) -> None:
        """Release the sensor."""


class Driver:
    """A valve output plus a position input.

    Parameters
    ----------
    valves : ValveOutput
    position : PositionInput
    name : str
    """

    def __init__(self, valves: ValveOutput, position: PositionInput, name: str = "driver"):
        self.valves = valves
        self.position = position
        self.name = name

    def start(self, now: float) -> None:
        """Called once when the control loop starts (clock time ``now``)."""

    def advance(self, now: float) -> None:
        """Bring the plant to time ``now`` (hardware: nothing to do)."""

    def set_duties(self, fill: float, exhaust: float) -> None:
        """Command the valves."""
        self.valves.set_duties(fill, exhaust)

    def read(self, now: float) -> Reading:
        """Read the position."""
        return self.position.read(now)

    def begin_experiment(self) -> dict[str, float]:
        """Hook at the start of an experiment; returns what varied (virtual driver)."""
        return {}

    def close(self) -> None:
        """Vent and release everything."""
        try:
            self.valves.close()
        finally:
            self.position.close()


# ---- BeagleBone ---------------------------------------------------------------------------------

BBIO_HINT = ("the Adafruit_BBIO package, which exists only on a BeagleBone "
             "(on the board: pip install Adafruit_BBIO); elsewhere use --driver virtual")


def _import_bbio(module: str) -> Any:
    import importlib
    try:
        return importlib.import_module(f"Adafruit_BBIO.{module}")
    except ImportError as exc:
        raise ConfigError("--driver", "beaglebone", BBIO_HINT + f" (import failed: {exc})") from None


class BBIOValves(ValveOutput):
    """Two valves on BeagleBone hardware PWM pins (``Adafruit_BBIO.PWM``).

    Hardware PWM keeps the valve timing independent of Python's loop (REFERENCE: "Bench and
    board"). Not testable off the board.

    Parameters
    ----------
    fill_pin, exhaust_pin : str
        PWM pins (defaults ``P9_14``, ``P9_16``: EHRPWM1A/B).
    frequency_hz : float
        PWM frequency (the parameter set's ``pwm.frequency_hz``).
    """

    def __init__(self, fill_pin: str = "P9_14", exhaust_pin: str = "P9_16", frequency_hz: float = 100.0):
        self.PWM = _import_bbio("PWM")
        self.pins = (fill_pin, exhaust_pin)
        self.frequency_hz = float(frequency_hz)
        for pin in self.pins:
            self.PWM.start(pin, 0.0, self.frequency_hz)
        self.vent()

    def set_duties(self, fill: float, exhaust: float) -> None:
        for pin, d in zip(self.pins, (fill, exhaust)):
            self.PWM.set_duty_cycle(pin, 100.0 * min(max(float(d), 0.0), 1.0))

    def close(self) -> None:
        try:
            self.vent()
        finally:
            for pin in self.pins:
                self.PWM.stop(pin)
            self.PWM.cleanup()


class UdpAngleInput(PositionInput):
    """The camera tracker's UDP angle stream (``status == "ok"`` samples are valid).

    Parameters
    ----------
    host, port : str, int
        Local address to bind.
    clock : callable
        The loop's clock; ages are measured on the receiver's monotonic clock and returned in
        seconds (with a real-time driver both are the same time base).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 5005):
        from ..sensing.stream import AngleStreamReceiver
        self.rx = AngleStreamReceiver(host, port)

    def read(self, now: float) -> Reading:
        s = self.rx.latest()
        if s is None:
            return Reading(math.nan, math.inf, False)
        return Reading(s.angle_deg if s.ok else math.nan, self.rx.age_s(), s.ok)

    def close(self) -> None:
        self.rx.close()


class ADC(abc.ABC):
    """An analog input returning a normalised reading in [0, 1]."""

    @abc.abstractmethod
    def read(self) -> float:
        """Normalised reading."""


class StubADC(ADC):
    """An ADC whose value a test (or a simulation) sets; ``None`` means "no conversion"."""

    def __init__(self, value: float | None = 0.0):
        self.value = value
        self.t_set = time.monotonic()

    def set(self, value: float | None) -> None:
        """Set the next reading."""
        self.value = value
        self.t_set = time.monotonic()

    def read(self) -> float:
        if self.value is None:
            raise IOError("stub ADC: no conversion")
        return float(self.value)


class BBIOAdc(ADC):
    """A BeagleBone ADC pin (``Adafruit_BBIO.ADC.read``, 0..1 for 0..1.8 V). Untested off the board."""

    def __init__(self, pin: str = "P9_40"):
        self.ADC = _import_bbio("ADC")
        self.ADC.setup()
        self.pin = pin

    def read(self) -> float:
        return float(self.ADC.read(self.pin))


class AnalogInput(PositionInput):
    """An analog position sensor: ``value = offset + scale * adc.read()``.

    A failed conversion or a reading outside ``[0, 1]`` is invalid; its age keeps growing from
    the last good one, so the stall watchdog sees a dead sensor.
    """

    def __init__(self, adc: ADC, scale: float = 1.0, offset: float = 0.0, clock: Callable[[], float] = time.monotonic):
        self.adc, self.scale, self.offset, self.clock = adc, float(scale), float(offset), clock
        self._last_good = -math.inf

    def read(self, now: float) -> Reading:
        try:
            r = self.adc.read()
        except (IOError, OSError, RuntimeError):
            r = math.nan
        if math.isfinite(r) and 0.0 <= r <= 1.0:
            self._last_good = now
            return Reading(self.offset + self.scale * r, 0.0, True)
        return Reading(math.nan, now - self._last_good, False)


# ---- virtual ------------------------------------------------------------------------------------

class _VirtualValves(ValveOutput):
    def __init__(self, drv: "VirtualDriver"):
        self.drv = drv

    def set_duties(self, fill: float, exhaust: float) -> None:
        self.drv._command(fill, exhaust)


class _VirtualPosition(PositionInput):
    def __init__(self, drv: "VirtualDriver"):
        self.drv = drv

    def read(self, now: float) -> Reading:
        return self.drv._read(now)


class VirtualDriver(Driver):
    """The simulated bench: the pamtune plant stepped at the simulator's ``dt`` between ticks.

    Parameters
    ----------
    params : ParameterSet
        The system; ``params.extra["bench"]["virtual"]`` selects the sensor and disturbance
        models (:func:`pamtune.sensing.models.from_config`).
    seed : int, optional
        Overrides ``[bench.virtual] seed``.

    Notes
    -----
    Time is the control loop's clock (plant seconds; with ``--realtime-factor F`` they pass F
    times faster than wall time). On :meth:`advance` the physics runs up to ``now`` with the
    duties commanded at the last tick (after the PWM jitter delay), capturing camera frames at
    their frame times in between. A stall of the sensor can be injected with :meth:`stall_sensor`
    (tests of the watchdog).
    """

    def __init__(self, params: Any, seed: int | None = None):
        from ..sensing.models import from_config
        from .virtual import VirtualPlant
        self.params = params
        self.plant = VirtualPlant(params)
        vt = dict((params.extra.get("bench") or {}).get("virtual") or {})
        self.models = from_config(vt, params["load.type"], seed=seed)
        self._pending: tuple[float, float, float] | None = None  # (apply_time, fill, exh)
        self._last = (0.0, 1.0)
        self._cap_t = -math.inf
        self._cap_val = math.nan
        self._stalled_from: float | None = None
        self._t_offset = 0.0
        self._cap_last_good = -math.inf
        self._cap_last_val = math.nan
        super().__init__(_VirtualValves(self), _VirtualPosition(self), "virtual")

    def start(self, now: float) -> None:
        self.plant.t = now
        if self.models.camera is not None:
            self.models.camera.reset(now)

    def stall_sensor(self, from_t: float | None) -> None:
        """Stop delivering samples from plant time ``from_t`` on (None: resume)."""
        self._stalled_from = from_t

    def begin_experiment(self) -> dict[str, float]:
        v = self.models.variation
        if v is None:
            return {}
        d = v.sample()
        if d["start_offset"]:
            # the reset state: the load comes to rest a little off its nominal rest position
            self.reset_plant(d["start_offset"])
        self.plant.vary(d["supply_factor"], d["friction_factor"])
        return d

    def _command(self, fill: float, exhaust: float) -> None:
        j = self.models.jitter
        delay = j.delay_s() if j is not None else 0.0
        if delay > 0:
            self._pending = (self.plant.t + delay, fill, exhaust)
        else:
            self._pending = None
            self.plant.set_duties(fill, exhaust)
        self._last = (fill, exhaust)

    def _step_to(self, t: float) -> None:
        if self._pending is not None and self._pending[0] <= t:
            self.plant.advance_to(self._pending[0])
            self.plant.set_duties(self._pending[1], self._pending[2])
            self._pending = None
        self.plant.advance_to(t)

    def advance(self, now: float) -> None:
        cam = self.models.camera
        if cam is not None:
            while cam.next_frame_t <= now:
                tf = cam.next_frame_t
                self._step_to(tf)
                if self._stalled_from is not None and tf >= self._stalled_from:
                    cam.next_frame_t = tf + cam.period_s
                else:
                    cam.capture(tf, self.plant.y)
        self._step_to(now)

    def _read(self, now: float) -> Reading:
        m = self.models
        y_true = self.plant.y
        p = self.plant.pressure_pa
        healthy = self.plant.healthy
        stalled = self._stalled_from is not None and now >= self._stalled_from
        if m.camera is not None:
            r = m.camera.read(now)
            if r is None:
                return Reading(math.nan, math.inf, False, p, y_true)
            v, _tc, arrival = r
            return Reading(v if healthy else math.nan, now - arrival, healthy, p, y_true)
        if stalled:  # no new sample: the last one, getting older (what a dead ADC/stream looks like)
            return Reading(self._cap_last_val, now - self._cap_last_good, math.isfinite(self._cap_last_val), p, y_true)
        if m.capacitive is not None:
            # the capacitive model works in metres; the arm's output is in degrees: same maths
            v = m.capacitive.step(y_true, max(now - self._cap_t, 0.0) if math.isfinite(self._cap_t) else 0.0)
        elif m.encoder is not None:
            v = float(m.encoder.measure_deg(y_true))
        else:
            v = y_true
        self._cap_t = now
        self._cap_last_good = now
        self._cap_last_val = v if healthy else math.nan
        return Reading(v if healthy else math.nan, 0.0, healthy, p, y_true)

    def reset_plant(self, start_offset: float = 0.0) -> None:
        """Virtual only: put the plant back at rest (used by tests and benchmarks)."""
        t = self.plant.t
        self.plant.reset_state(start_offset)
        self.plant.t = t


def make_driver(kind: str, params: Any, options: Mapping[str, Any] | None = None) -> Driver:
    """Build a driver by name from the ``[bench]`` table.

    Parameters
    ----------
    kind : {"virtual", "beaglebone"}
    params : ParameterSet
    options : mapping, optional
        ``[bench.beaglebone]``: ``fill_pin``, ``exhaust_pin``, ``sensor`` (``"udp"`` or
        ``"adc"``), ``udp_host``, ``udp_port``, ``adc_pin``, ``adc_scale``, ``adc_offset``.
    """
    if kind == "virtual":
        return VirtualDriver(params)
    if kind == "beaglebone":
        o = dict(options or (params.extra.get("bench") or {}).get("beaglebone") or {})
        valves = BBIOValves(o.get("fill_pin", "P9_14"), o.get("exhaust_pin", "P9_16"), params["pwm.frequency_hz"])
        sensor = o.get("sensor", "udp")
        if sensor == "udp":
            pos: PositionInput = UdpAngleInput(o.get("udp_host", "0.0.0.0"), int(o.get("udp_port", 5005)))
        elif sensor == "adc":
            pos = AnalogInput(BBIOAdc(o.get("adc_pin", "P9_40")), o.get("adc_scale", 1.0), o.get("adc_offset", 0.0))
        else:
            raise ConfigError("bench.beaglebone.sensor", sensor, "'udp' (camera stream) or 'adc' (analog sensor)")
        return Driver(valves, pos, "beaglebone")
    raise ConfigError("--driver", kind, "virtual or beaglebone")


__all__ = ["Reading", "ValveOutput", "PositionInput", "Driver", "BBIOValves", "UdpAngleInput", "ADC",
           "StubADC", "BBIOAdc", "AnalogInput", "VirtualDriver", "make_driver", "BBIO_HINT"]
