"""Reusable sensor and disturbance models for simulations and the virtual bench.

Sensors (each has a streaming interface for real-time loops and, where natural, a vectorised
one for whole trajectories):

:class:`CameraModel`
    The webcam tracker: frames at ``fps`` (30 Hz), each delivered ``latency_frames`` (1-3) frame
    periods after capture plus a processing time, Gaussian angle noise, dropped frames.
:class:`CapacitiveSensor`
    Capacitive displacement sensor: first-order bandwidth, noise, resolution.
:class:`FBGSensor`
    Fibre Bragg grating strain sensor, ``dλ/λ = (1 - p_e) ε + (α + ξ) ΔT``
    (p_e ≈ 0.22: ≈ 1.2 pm/µε at 1550 nm; ≈ 10 pm/°C), interrogator resolution ≈ 1 pm.
:class:`EncoderModel`
    Optical quadrature encoder: ``lines × 4`` counts per revolution (500 × 4 → 0.18°/count).

Disturbances:

:class:`PlantVariation`
    Run-to-run variation of the plant: supply-pressure drift (a slow random walk), friction
    (joint/muscle damping) and the reset state (initial position offset).
:class:`PwmJitter`
    Timing jitter of the valve command: the new duty takes effect a random delay after the tick.

:func:`from_config` builds the set the virtual bench uses from a ``[bench.virtual]`` table.
Figures are from the thesis (camera 30 fps, 5.3.2.1) and /work/shared/REFERENCE.md.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError


def _rng(seed: int | np.random.Generator | None) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def _nonneg(name: str, v: float) -> float:
    v = float(v)
    if not (math.isfinite(v) and v >= 0):
        raise ConfigError(name, v, "a finite number >= 0")
    return v


class CameraModel:
    """A webcam position tracker: frame rate, latency in frames, noise, dropped frames.

    Parameters
    ----------
    fps : float
        Frame rate [Hz] (the thesis's Logitech c270: 30).
    latency_frames : int or (int, int)
        Frames of buffering lag between capture and delivery; a pair draws it uniformly per
        frame in ``[lo, hi]`` (V4L2 buffering: 1-3 frames).
    processing_s : float
        Image processing + network time added to the latency (thesis: ≈ 13 ms).
    noise_std : float
        Gaussian noise of the measured value (deg for the arm).
    drop_prob : float
        Probability that a frame is lost (never delivered).
    seed : int or Generator, optional

    Notes
    -----
    Streaming use: call :meth:`capture` at each frame time with the true value (the virtual
    bench does this between controller ticks), and :meth:`read` at any time: it returns the
    newest delivered sample and the time it arrived (the age a watchdog sees is
    ``now - arrival``).
    """

    def __init__(self, fps: float = 30.0, latency_frames: int | tuple[int, int] = (1, 3), processing_s: float = 0.013,
                 noise_std: float = 0.2, drop_prob: float = 0.0, seed: int | np.random.Generator | None = None):
        if not (fps > 0 and math.isfinite(fps)):
            raise ConfigError("camera.fps", fps, "a positive frame rate [Hz]")
        lat = (latency_frames, latency_frames) if np.isscalar(latency_frames) else tuple(latency_frames)
        if len(lat) != 2 or min(lat) < 0 or lat[0] > lat[1] or any(int(v) != v for v in lat):
            raise ConfigError("camera.latency_frames", latency_frames, "an integer >= 0 or a pair lo <= hi")
        if not (0 <= drop_prob < 1):
            raise ConfigError("camera.drop_prob", drop_prob, "a probability in [0, 1)")
        self.fps = float(fps)
        self.period_s = 1.0 / self.fps
        self.latency_frames = (int(lat[0]), int(lat[1]))
        self.processing_s = _nonneg("camera.processing_s", processing_s)
        self.noise_std = _nonneg("camera.noise_std", noise_std)
        self.drop_prob = float(drop_prob)
        self.rng = _rng(seed)
        self._pending: deque[tuple[float, float, float]] = deque()  # (arrival, capture time, value)
        self._latest: tuple[float, float, float] | None = None
        self.next_frame_t = 0.0
        self.captured = 0
        self.dropped = 0

    def reset(self, t0: float = 0.0) -> None:
        """Forget pending frames; the next frame is captured at ``t0``."""
        self._pending.clear()
        self._latest = None
        self.next_frame_t = float(t0)

    def latency_s(self) -> float:
        """Draw one frame's capture-to-delivery delay [s]."""
        lo, hi = self.latency_frames
        k = lo if lo == hi else int(self.rng.integers(lo, hi + 1))
        return k * self.period_s + self.processing_s

    def capture(self, t: float, value: float) -> None:
        """A frame captured at ``t`` of a true ``value`` (may be dropped)."""
        self.captured += 1
        self.next_frame_t = t + self.period_s
        if self.drop_prob > 0 and self.rng.random() < self.drop_prob:
            self.dropped += 1
            return
        noisy = value + (self.rng.normal(0.0, self.noise_std) if self.noise_std > 0 else 0.0)
        arrival = t + self.latency_s()
        # frames arrive in order (a later frame never overtakes an earlier one in a V4L2 queue)
        if self._pending and arrival < self._pending[-1][0]:
            arrival = self._pending[-1][0]
        self._pending.append((arrival, t, noisy))

    def read(self, now: float) -> tuple[float, float, float] | None:
        """Newest sample delivered by ``now``: ``(value, capture_t, arrival_t)`` or None."""
        while self._pending and self._pending[0][0] <= now:
            self._latest = self._pending.popleft()
        if self._latest is None:
            return None
        arrival, tc, v = self._latest
        return v, tc, arrival

    def apply(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Measured signal at times ``t`` of a densely sampled true trajectory ``y(t)``.

        Frames are captured at ``t[0] + k / fps`` (nearest sample of ``y``); the output at ``t`` is
        the newest delivered frame (the first true value before any frame arrived).
        """
        t = np.asarray(t, dtype=float)
        y = np.asarray(y, dtype=float)
        self.reset(float(t[0]))
        out = np.empty_like(y)
        tf = float(t[0])
        j = 0
        for i, ti in enumerate(t):
            while tf <= ti + 1e-12:
                while j + 1 < t.size and t[j + 1] <= tf + 1e-12:
                    j += 1
                self.capture(tf, float(y[j]))
                tf += self.period_s
            r = self.read(float(ti))
            out[i] = y[0] if r is None else r[0]
        return out


class CapacitiveSensor:
    """Capacitive displacement sensor: first-order bandwidth, white noise, resolution.

    Parameters
    ----------
    bandwidth_hz : float
        -3 dB bandwidth of the first-order response (0 or inf = ideal).
    noise_std : float
        Gaussian output noise [m].
    resolution : float
        Output quantisation step [m] (0 = none).
    seed : int or Generator, optional
    """

    def __init__(self, bandwidth_hz: float = 1000.0, noise_std: float = 2e-6, resolution: float = 1e-6,
                 seed: int | np.random.Generator | None = None):
        self.bandwidth_hz = _nonneg("capacitive.bandwidth_hz", bandwidth_hz)
        self.noise_std = _nonneg("capacitive.noise_std", noise_std)
        self.resolution = _nonneg("capacitive.resolution", resolution)
        self.rng = _rng(seed)
        self._state: float | None = None

    def reset(self) -> None:
        """Forget the filter state."""
        self._state = None

    def step(self, value: float, dt: float) -> float:
        """Advance the filter by ``dt`` towards the true ``value`` and return a reading."""
        if self._state is None or self.bandwidth_hz <= 0 or math.isinf(self.bandwidth_hz):
            self._state = float(value)
        else:
            a = 1.0 - math.exp(-2.0 * math.pi * self.bandwidth_hz * dt)
            self._state += a * (value - self._state)
        v = self._state + (self.rng.normal(0.0, self.noise_std) if self.noise_std > 0 else 0.0)
        return self.resolution * math.floor(v / self.resolution + 0.5) if self.resolution > 0 else v

    def apply(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Readings along a trajectory sampled at ``t``."""
        self.reset()
        t = np.asarray(t, dtype=float)
        dts = np.diff(t, prepend=t[0])
        return np.array([self.step(float(v), float(d)) for v, d in zip(y, dts)])


class FBGSensor:
    """Fibre Bragg grating strain sensor with its interrogator.

    ``dλ/λ0 = (1 - p_e) ε + (α + ξ) ΔT``.

    Parameters
    ----------
    wavelength_nm : float
        Bragg wavelength λ0 (1550 nm).
    p_e : float
        Effective photo-elastic coefficient (≈ 0.22).
    thermal_per_k : float
        ``α + ξ`` [1/K]; default 6.45e-6 gives ≈ 10 pm/°C at 1550 nm (REFERENCE: 10-14 pm/°C).
    resolution_pm : float
        Interrogator resolution (≈ 1 pm): readings are quantised to it.
    noise_pm : float
        Gaussian interrogator noise [pm].
    seed : int or Generator, optional
    """

    def __init__(self, wavelength_nm: float = 1550.0, p_e: float = 0.22, thermal_per_k: float = 6.45e-6,
                 resolution_pm: float = 1.0, noise_pm: float = 0.0, seed: int | np.random.Generator | None = None):
        if not (wavelength_nm > 0):
            raise ConfigError("fbg.wavelength_nm", wavelength_nm, "a positive wavelength [nm]")
        if not (0 <= p_e < 1):
            raise ConfigError("fbg.p_e", p_e, "a number in [0, 1)")
        self.wavelength_nm = float(wavelength_nm)
        self.p_e = float(p_e)
        self.thermal_per_k = _nonneg("fbg.thermal_per_k", thermal_per_k)
        self.resolution_pm = _nonneg("fbg.resolution_pm", resolution_pm)
        self.noise_pm = _nonneg("fbg.noise_pm", noise_pm)
        self.rng = _rng(seed)

    @property
    def strain_sensitivity_pm_per_microstrain(self) -> float:
        """``(1 - p_e) λ0`` per µε, in pm (≈ 1.21 at 1550 nm)."""
        return (1.0 - self.p_e) * self.wavelength_nm * 1e3 * 1e-6

    @property
    def temperature_sensitivity_pm_per_k(self) -> float:
        """``(α + ξ) λ0`` in pm/K."""
        return self.thermal_per_k * self.wavelength_nm * 1e3

    def shift_pm(self, strain: Any, delta_t_k: Any = 0.0) -> np.ndarray:
        """Ideal Bragg shift [pm] for ``strain`` (dimensionless, not µε) and temperature change [K]."""
        return self.wavelength_nm * 1e3 * ((1.0 - self.p_e) * np.asarray(strain, float)
                                           + self.thermal_per_k * np.asarray(delta_t_k, float))

    def measure_pm(self, strain: Any, delta_t_k: Any = 0.0) -> np.ndarray:
        """Interrogator reading [pm]: the shift plus noise, quantised to the resolution."""
        s = self.shift_pm(strain, delta_t_k)
        if self.noise_pm > 0:
            s = s + self.rng.normal(0.0, self.noise_pm, np.shape(s))
        return self.resolution_pm * np.floor(s / self.resolution_pm + 0.5) if self.resolution_pm > 0 else s

    def strain_from_shift(self, shift_pm: Any, delta_t_k: Any = 0.0) -> np.ndarray:
        """Invert a reading into strain, compensating a known temperature change."""
        s = np.asarray(shift_pm, float) / (self.wavelength_nm * 1e3) - self.thermal_per_k * np.asarray(delta_t_k, float)
        return s / (1.0 - self.p_e)


class EncoderModel:
    """Optical quadrature encoder.

    Parameters
    ----------
    lines : int
        Lines per revolution (500).
    quadrature : int
        Edges counted per line (4 for x4 decoding).
    """

    def __init__(self, lines: int = 500, quadrature: int = 4):
        if int(lines) != lines or lines < 1:
            raise ConfigError("encoder.lines", lines, "an integer >= 1")
        if quadrature not in (1, 2, 4):
            raise ConfigError("encoder.quadrature", quadrature, "1, 2 or 4")
        self.lines = int(lines)
        self.quadrature = int(quadrature)

    @property
    def counts_per_rev(self) -> int:
        """Counts per revolution (2000 for 500 × 4)."""
        return self.lines * self.quadrature

    @property
    def resolution_deg(self) -> float:
        """Degrees per count (0.18 for 500 × 4)."""
        return 360.0 / self.counts_per_rev

    def counts(self, angle_deg: Any) -> np.ndarray:
        """Counter value for an angle (floor: the counter changes when an edge is passed)."""
        return np.floor(np.asarray(angle_deg, float) / self.resolution_deg).astype(np.int64)

    def measure_deg(self, angle_deg: Any) -> np.ndarray:
        """The angle the counter reports."""
        return self.counts(angle_deg) * self.resolution_deg


@dataclass
class PlantVariation:
    """Run-to-run variation of the plant.

    Parameters
    ----------
    supply_drift_std : float
        Relative random-walk step of the supply pressure per experiment (0.005 = 0.5 %).
    supply_drift_max : float
        Bound of the relative supply drift (± 5 %).
    friction_std : float
        Relative standard deviation of the damping (friction) per experiment.
    reset_std : float
        Standard deviation of the start position offset after a reset (load units).
    seed : int, optional
    """

    supply_drift_std: float = 0.005
    supply_drift_max: float = 0.05
    friction_std: float = 0.1
    reset_std: float = 0.2
    seed: int | None = None
    _drift: float = field(default=0.0, repr=False)
    _rng: np.random.Generator | None = field(default=None, repr=False)

    def sample(self) -> dict[str, float]:
        """Draw the next experiment's variation: ``supply_factor``, ``friction_factor``, ``start_offset``."""
        if self._rng is None:
            self._rng = _rng(self.seed)
        r = self._rng
        self._drift = float(np.clip(self._drift + r.normal(0.0, self.supply_drift_std) if self.supply_drift_std else self._drift,
                                    -self.supply_drift_max, self.supply_drift_max))
        fr = float(max(0.0, 1.0 + r.normal(0.0, self.friction_std))) if self.friction_std else 1.0
        off = float(r.normal(0.0, self.reset_std)) if self.reset_std else 0.0
        return {"supply_factor": 1.0 + self._drift, "friction_factor": fr, "start_offset": off}


@dataclass
class PwmJitter:
    """Valve command timing jitter: the new duty applies ``U(0, max_s)`` after the tick.

    Parameters
    ----------
    max_s : float
        Largest extra delay [s] (a Python loop on a loaded board: a few ms).
    seed : int, optional
    """

    max_s: float = 0.002
    seed: int | None = None
    _rng: np.random.Generator | None = field(default=None, repr=False)

    def delay_s(self) -> float:
        """Draw one command delay [s]."""
        if self.max_s <= 0:
            return 0.0
        if self._rng is None:
            self._rng = _rng(self.seed)
        return float(self._rng.uniform(0.0, self.max_s))


@dataclass
class VirtualBenchModels:
    """The sensor and disturbance models of a virtual bench (see :func:`from_config`)."""

    sensor: str
    camera: CameraModel | None
    capacitive: CapacitiveSensor | None
    encoder: EncoderModel | None
    variation: PlantVariation | None
    jitter: PwmJitter | None


_VIRTUAL_KEYS = {"sensor", "seed", "camera", "capacitive", "encoder", "variation", "pwm_jitter_s"}


def from_config(table: Mapping[str, Any] | None, load_type: str = "arm", seed: int | None = None) -> VirtualBenchModels:
    """Models from a ``[bench.virtual]`` table.

    Keys: ``sensor`` (``"camera"``, default for the arm; ``"capacitive"``, default for the mass;
    ``"encoder"``; ``"ideal"``), ``seed``, sub-tables ``camera`` (fps, latency_frames,
    processing_s, noise_std, drop_prob), ``capacitive`` (bandwidth_hz, noise_std, resolution),
    ``encoder`` (lines, quadrature), ``variation`` (supply_drift_std, supply_drift_max,
    friction_std, reset_std; ``false`` disables) and ``pwm_jitter_s`` (0 disables).
    """
    t = dict(table or {})
    extra = set(t) - _VIRTUAL_KEYS
    if extra:
        raise ConfigError("bench.virtual." + sorted(extra)[0], t[sorted(extra)[0]], "one of " + ", ".join(sorted(_VIRTUAL_KEYS)))
    seed = t.get("seed", seed)
    ss = np.random.SeedSequence(seed)
    kids = [np.random.default_rng(s) for s in ss.spawn(4)]
    sensor = t.get("sensor", "camera" if load_type == "arm" else "capacitive")
    if sensor not in ("camera", "capacitive", "encoder", "ideal"):
        raise ConfigError("bench.virtual.sensor", sensor, "camera, capacitive, encoder or ideal")

    def sub(name: str) -> dict[str, Any]:
        v = t.get(name, {})
        if not isinstance(v, dict):
            raise ConfigError(f"bench.virtual.{name}", v, "a table")
        return dict(v)
    try:
        cam = CameraModel(seed=kids[0], **sub("camera")) if sensor == "camera" else None
        cap = CapacitiveSensor(seed=kids[1], **sub("capacitive")) if sensor == "capacitive" else None
        enc = EncoderModel(**sub("encoder")) if sensor == "encoder" else None
        var_t = t.get("variation", {})
        var_kw = {"reset_std": 0.2 if load_type == "arm" else 2e-4, **(var_t or {})}
        var = None if var_t is False else PlantVariation(seed=int(kids[2].integers(2**62)), **var_kw)
    except TypeError as exc:
        raise ConfigError("bench.virtual", str(exc), "the documented keys (see pamtune.sensing.models.from_config)") from None
    js = float(t.get("pwm_jitter_s", 0.002))
    jit = PwmJitter(js, seed=int(kids[3].integers(2**62))) if js > 0 else None
    return VirtualBenchModels(sensor, cam, cap, enc, var, jit)


__all__ = ["CameraModel", "CapacitiveSensor", "FBGSensor", "EncoderModel", "PlantVariation", "PwmJitter",
           "VirtualBenchModels", "from_config"]
