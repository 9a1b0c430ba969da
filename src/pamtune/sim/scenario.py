"""One scenario object for simulation, bench and identification.

A :class:`Scenario` says what a run does to a plant: the set-point **profile**, the **initial
state**, the **duration**, and optionally a **replayed input** that drives the plant open-loop.

>>> import numpy as np, pamtune
>>> from pamtune.sim.scenario import Scenario
>>> s = Scenario.ramp(ramp_s=0.5)                     # from the start value to scenario.setpoint in 0.5 s
>>> b = pamtune.simulate_batch("thesis-table1", kp=np.linspace(1, 5, 8), scenario=s, objective="iae")

Profiles (``profile``; ``spf`` is the per-instance ``scenario.setpoint``, ``ts`` the per-instance
``scenario.step_time_s``, ``y0`` the instance's initial output; all but ``table`` are evaluated
per instance, branch-free, in the compiled harness):

``step`` (the default, today's)
    ``y0`` before ``ts``, ``spf`` from ``ts`` on. Compiled to exactly the code it always was.
``staircase``
    ``levels`` equal steps from ``y0`` to ``spf``, the first at ``ts``, one every ``dwell_s``.
``ramp``
    ``y0`` until ``ts``, then linearly to ``spf`` over ``ramp_s``, then ``spf``.
``sine``
    ``y0`` before ``ts``, then ``spf + amplitude * sin(2 pi frequency_hz (t - ts))``.
``table``
    a table of ``(t, setpoint)`` (measurement units, the same for every instance of the batch),
    interpolated linearly (``hold=True``: piecewise constant, the bench's convention); before the
    first time its first value, after the last its last value.

Replayed inputs (``replay``; a table ``(t, value)``, batch-wide, linear interpolation):

``"command"``
    the controller output ``u`` is the table's value at each controller sample (the PID's output
    is discarded): an open-loop run of a recorded valve or regulator command;
``"input"``
    the plant's functions receive the table's value at the middle of each step as the argument
    ``replay`` (e.g. the ``prescribed-pressure`` plant's measured gauge pressure).

Metrics: the integrals (IAE, ITAE, ISE) are of ``|sp(t) - y|`` over the whole run for every
profile. The step metrics (t10/t90/t98, overshoot, settling time, last crossing) are defined for a
step only; for every other profile they are NaN.

In a TOML file, ``[scenario]`` keeps its step fields (``setpoint``, ``step_time_s``,
``duration_s``) and may add ``profile`` and the profile's parameters (``levels``, ``dwell_s``,
``ramp_s``, ``amplitude``, ``frequency_hz``, ``table = [[t, v], ...]``, ``hold``), a replayed
input (``replay``, ``replay_table``) and CSV tables beside the file (``table_csv``,
``replay_csv``); :meth:`Scenario.from_toml` reads it. Without ``profile`` the scenario is today's
step. This holds for a scenario file (:meth:`Scenario.load`, ``pamtune simulate --scenario``) and
for a **parameter set's own** ``[scenario]`` table: the set loaders keep its profile keys in
``params.extra["scenario"]`` (:mod:`pamtune.params.scenario_table`) and ``simulate_batch`` runs
that scenario (:func:`of_params`) when no ``scenario=`` is given; an explicit ``scenario=``
replaces it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError
from ..params.scenario_table import PROFILES, REPLAYS, resolve_csv
#: Layout of the batch-wide profile array handed to the compiled harness.
PROF_NAMES = ("inv_dwell", "levels", "inv_levels", "inv_ramp", "amplitude", "omega", "hold")


def _table(tab: Any, what: str) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(tab, dtype=float)
    if a.ndim != 2 or 2 not in a.shape or a.size < 2:
        raise ConfigError(what, f"array of shape {a.shape}", "a table of (t, value) rows")
    if a.shape[1] != 2:
        a = a.T
    t, v = np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1])
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
        raise ConfigError(what, "non-finite entries", "finite times and values")
    if np.any(np.diff(t) < 0):
        raise ConfigError(what, "decreasing times", "times in non-decreasing order")
    return t, v


@dataclass(frozen=True)
class Scenario:
    """A set-point profile, initial state, duration and replayed input (see the module docstring).

    ``setpoint``, ``step_time_s`` and ``duration_s`` left ``None`` keep the parameter set's
    ``scenario.*`` values (which may be per-instance arrays in a batch). ``initial`` overrides
    per-instance fields of the initial state (e.g. ``{"initial.pressure_pa": 2e5}``);
    ``initial_y`` starts the ``pam-valves`` plant at rest at that output.
    """

    profile: str = "step"
    setpoint: float | None = None
    step_time_s: float | None = None
    duration_s: float | None = None
    levels: int = 4
    dwell_s: float = 0.5
    ramp_s: float = 1.0
    amplitude: float = 0.0
    frequency_hz: float = 1.0
    table: Any = None
    hold: bool = False
    initial: Mapping[str, Any] = field(default_factory=dict)
    initial_y: float | None = None
    replay: str = "none"
    replay_table: Any = None

    def __post_init__(self):
        if self.profile not in PROFILES:
            raise ConfigError("scenario.profile", self.profile, "one of " + ", ".join(PROFILES))
        if self.replay not in REPLAYS:
            raise ConfigError("scenario.replay", self.replay, "one of " + ", ".join(REPLAYS))
        if self.profile == "table":
            if self.table is None:
                raise ConfigError("scenario.table", None, "a table of (t, setpoint) for profile 'table'")
            _table(self.table, "scenario.table")
        if self.replay != "none":
            if self.replay_table is None:
                raise ConfigError("scenario.replay_table", None, f"a table of (t, value) for replay {self.replay!r}")
            _table(self.replay_table, "scenario.replay_table")
        if self.profile == "staircase" and not (int(self.levels) >= 1 and self.dwell_s > 0):
            raise ConfigError("scenario.levels/dwell_s", (self.levels, self.dwell_s), "levels >= 1 and dwell_s > 0")
        if self.profile == "ramp" and not self.ramp_s > 0:
            raise ConfigError("scenario.ramp_s", self.ramp_s, "a positive ramp time [s]")
        if self.profile == "sine" and not (math.isfinite(self.amplitude) and self.frequency_hz >= 0):
            raise ConfigError("scenario.amplitude/frequency_hz", (self.amplitude, self.frequency_hz),
                              "a finite amplitude and a non-negative frequency")

    # ---- constructors
    @classmethod
    def step(cls, setpoint=None, step_time_s=None, duration_s=None, **kw) -> "Scenario":
        return cls("step", setpoint, step_time_s, duration_s, **kw)

    @classmethod
    def staircase(cls, levels: int = 4, dwell_s: float = 0.5, setpoint=None, step_time_s=None, duration_s=None,
                  **kw) -> "Scenario":
        return cls("staircase", setpoint, step_time_s, duration_s, levels=int(levels), dwell_s=float(dwell_s), **kw)

    @classmethod
    def ramp(cls, ramp_s: float = 1.0, setpoint=None, step_time_s=None, duration_s=None, **kw) -> "Scenario":
        return cls("ramp", setpoint, step_time_s, duration_s, ramp_s=float(ramp_s), **kw)

    @classmethod
    def sine(cls, amplitude: float, frequency_hz: float, setpoint=None, step_time_s=None, duration_s=None,
             **kw) -> "Scenario":
        return cls("sine", setpoint, step_time_s, duration_s, amplitude=float(amplitude),
                   frequency_hz=float(frequency_hz), **kw)

    @classmethod
    def from_table(cls, table, duration_s=None, hold: bool = False, **kw) -> "Scenario":
        """Set-point from a table of ``(t, setpoint)`` rows (or a ``(2, m)`` array)."""
        t, v = _table(table, "scenario.table")
        return cls("table", duration_s=duration_s, table=np.stack([t, v], axis=1), hold=bool(hold), **kw)

    @classmethod
    def replay_command(cls, table, duration_s=None, **kw) -> "Scenario":
        """Open loop: the controller output replays a recorded command ``(t, u)``."""
        t, v = _table(table, "scenario.replay_table")
        return cls(kw.pop("profile", "step"), duration_s=duration_s, replay="command",
                   replay_table=np.stack([t, v], axis=1), **kw)

    @classmethod
    def replay_input(cls, table, duration_s=None, **kw) -> "Scenario":
        """Open loop: the plant's ``replay`` argument follows a recorded trace ``(t, value)`` (e.g. a
        gauge pressure [Pa] for the ``prescribed-pressure`` plant)."""
        t, v = _table(table, "scenario.replay_table")
        return cls(kw.pop("profile", "step"), duration_s=duration_s, replay="input",
                   replay_table=np.stack([t, v], axis=1), **kw)

    @classmethod
    def from_toml(cls, section: Mapping[str, Any] | None) -> "Scenario":
        """From a ``[scenario]`` table: its step fields plus optional ``profile`` and parameters."""
        s = dict(section or {})
        kw: dict[str, Any] = {}
        for k in ("setpoint", "step_time_s", "duration_s"):
            if k in s:
                kw[k] = s[k]
        prof = s.get("profile", "step")
        for k in ("levels", "dwell_s", "ramp_s", "amplitude", "frequency_hz", "hold"):
            if k in s:
                kw[k] = s[k]
        if "table" in s:
            kw["table"] = np.asarray(s["table"], dtype=float)
        if "replay" in s:
            kw["replay"] = s["replay"]
            kw["replay_table"] = np.asarray(s.get("replay_table"), dtype=float) if "replay_table" in s else None
        return cls(prof, **kw)

    @classmethod
    def load(cls, path: Any) -> "Scenario":
        """The ``[scenario]`` table of a TOML file. Tables may also come from CSV files next to it
        (``table_csv``, ``replay_csv``: two columns ``t, value``, a header line allowed)."""
        import tomllib
        from pathlib import Path

        path = Path(path)
        try:
            doc = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError("scenario", str(path), f"a readable TOML file with a [scenario] table ({exc})") from None
        return cls.from_toml(resolve_csv(doc.get("scenario", {}), path.parent))

    @classmethod
    def from_bench_profile(cls, profile: Sequence[Sequence[float]], duration_s: float | None = None) -> "Scenario":
        """The bench's piecewise-constant profile ``[(t, value), ...]`` as a held table."""
        return cls.from_table(profile, duration_s=duration_s, hold=True)

    # ---- what the simulators need
    @property
    def is_plain_step(self) -> bool:
        """Today's step, no replay: runs exactly the code it always ran."""
        return self.profile == "step" and self.replay == "none"

    @property
    def kind(self) -> tuple[str, str]:
        """The compile-time part: (profile, replay)."""
        return (self.profile, self.replay)

    def overrides(self) -> dict[str, Any]:
        """Per-instance field overrides: set-point, step time, initial state."""
        out = {}
        if self.setpoint is not None:
            out["scenario.setpoint"] = self.setpoint
        if self.step_time_s is not None:
            out["scenario.step_time_s"] = self.step_time_s
        out.update(dict(self.initial))
        return out

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(prof, tab_t, tab_v, rep_t, rep_v)``: the batch-wide arrays of the compiled harness."""
        prof = np.zeros(len(PROF_NAMES))
        prof[0] = 1.0 / self.dwell_s if self.dwell_s > 0 else 0.0
        prof[1] = float(int(self.levels))
        prof[2] = 1.0 / prof[1] if prof[1] > 0 else 0.0
        prof[3] = 1.0 / self.ramp_s if self.ramp_s > 0 else 0.0
        prof[4] = float(self.amplitude)
        prof[5] = 2.0 * math.pi * float(self.frequency_hz)
        prof[6] = 1.0 if self.hold else 0.0
        one = (np.zeros(1), np.zeros(1))
        tt, tv = _table(self.table, "scenario.table") if self.table is not None else one
        rt, rv = _table(self.replay_table, "scenario.replay_table") if self.replay_table is not None else one
        return prof, tt, tv, rt, rv

    def setpoint_at(self, t: Any, spf: Any, ts: Any, y0: Any) -> np.ndarray:
        """The profile in NumPy (the harness's formula), for references and plots."""
        t = np.asarray(t, dtype=float)
        if self.profile == "step":
            return np.where(t >= ts, spf, y0)
        if self.profile == "staircase":
            k = np.clip(np.floor((t - ts) / self.dwell_s) + 1.0, 0.0, self.levels)
            return y0 + (spf - y0) * k / self.levels
        if self.profile == "ramp":
            return y0 + (spf - y0) * np.clip((t - ts) / self.ramp_s, 0.0, 1.0)
        if self.profile == "sine":
            return np.where(t >= ts, spf + self.amplitude * np.sin(2 * np.pi * self.frequency_hz * (t - ts)), y0)
        tt, tv = _table(self.table, "scenario.table")
        if self.hold:
            idx = np.clip(np.searchsorted(tt, t, side="right") - 1, 0, len(tt) - 1)
            return tv[idx]
        return np.interp(t, tt, tv)

    def replay_at(self, t: Any) -> np.ndarray:
        rt, rv = _table(self.replay_table, "scenario.replay_table")
        return np.interp(np.asarray(t, dtype=float), rt, rv)

    def bench_profile(self, y0: float, spf: float, ts: float, duration_s: float,
                      sample_s: float = 0.01) -> list[tuple[float, float]]:
        """The bench's piecewise-constant ``[(t, value), ...]`` of this profile (steps and
        staircases exactly; ramps, sines and linear tables sampled every ``sample_s``)."""
        if self.profile == "step":
            return [(0.0, spf)] if ts <= 0 else [(0.0, y0), (ts, spf)]
        if self.profile == "staircase":
            pts = [(0.0, y0)] if ts > 0 else []
            pts += [(ts + k * self.dwell_s, y0 + (spf - y0) * (k + 1) / self.levels) for k in range(self.levels)]
            return [(float(t), float(v)) for t, v in pts]
        if self.profile == "table" and self.hold:
            tt, tv = _table(self.table, "scenario.table")
            return [(float(t), float(v)) for t, v in zip(tt, tv)]
        ts_ = np.arange(0.0, duration_s, sample_s)
        return [(float(t), float(v)) for t, v in zip(ts_, self.setpoint_at(ts_, spf, ts, y0))]

    def with_(self, **kw) -> "Scenario":
        return replace(self, **kw)


def as_scenario(s: Any, params: Any = None) -> Scenario | None:
    """``None``, a :class:`Scenario`, or a mapping (a ``[scenario]`` table); ``None`` with a
    loaded ``params`` gives the set's own scenario (:func:`of_params`)."""
    if s is None:
        return of_params(params) if params is not None else None
    if isinstance(s, Scenario):
        return s
    if isinstance(s, Mapping):
        return Scenario.from_toml(s)
    raise ConfigError("scenario", s, "a pamtune.sim.scenario.Scenario or a [scenario] mapping")


def of_params(params: Any) -> Scenario | None:
    """The scenario of a parameter set's own ``[scenario]`` table (its profile keys, kept in
    ``params.extra["scenario"]`` by the loaders), or ``None`` when it has none."""
    tab = (getattr(params, "extra", None) or {}).get("scenario")
    if not tab:
        return None
    try:
        return Scenario.from_toml(tab)
    except ConfigError as exc:
        raise ConfigError(exc.field, exc.value, exc.allowed, getattr(params, "source", None)) from None


__all__ = ["Scenario", "as_scenario", "of_params", "PROFILES", "REPLAYS", "PROF_NAMES"]
