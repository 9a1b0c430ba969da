"""Step-response recordings for dynamic identification: the CSV format, its parser and the
:class:`Experiment` / :class:`Recording` records (see :mod:`pamtune.ident.dynamic` for the format)."""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, DataError


_POS_UNITS = {"m": ("m", 1.0), "mm": ("m", 1e-3), "um": ("m", 1e-6), "cm": ("m", 1e-2),
              "deg": ("deg", 1.0), "rad": ("deg", 180.0 / math.pi)}
_P_UNITS = {"pa": 1.0, "kpa": 1e3, "mpa": 1e6, "bar": 1e5, "mbar": 1e2, "psi": 6894.757293168}
_T_UNITS = {"s": 1.0, "ms": 1e-3}
#: Gauge pressure of a perfect vacuum at standard atmosphere [Pa] (readings below it are impossible).
_VACUUM_GAUGE_PA = 101325.0
_META_FLOAT = ("kp", "ki", "kd", "position_noise_std", "pressure_noise_std", "step_time_s")


@dataclass
class Experiment:
    """One recorded step response, in the load's measurement unit (m or deg) and SI.

    Attributes
    ----------
    name : str
        The ``experiment`` label.
    t : ndarray
        Sample times [s] from the experiment's start.
    setpoint, position : ndarray
        Set-point and measured output (m or deg).
    pressure : ndarray or None
        Measured muscle gauge pressure [Pa].
    u : ndarray or None
        Recorded controller output (not used by the fit; see the module notes).
    gains : dict
        ``kp``, ``ki``, ``kd`` used when it was recorded.
    """

    name: str
    t: np.ndarray
    setpoint: np.ndarray
    position: np.ndarray
    pressure: np.ndarray | None = None
    u: np.ndarray | None = None
    gains: dict[str, float] = field(default_factory=dict)

    @property
    def initial_y(self) -> float:
        """Output the system rests at before the step (first set-point value)."""
        return float(self.setpoint[0])

    @property
    def final_setpoint(self) -> float:
        return float(self.setpoint[-1])

    step_time: float | None = None

    @property
    def step_time_s(self) -> float:
        """Time of the set-point step: the ``step_time_s`` metadata when given, else the middle of
        the sample interval in which the set-point column changes (0 when it never changes)."""
        if self.step_time is not None:
            return float(self.step_time)
        ch = np.nonzero(self.setpoint != self.setpoint[0])[0]
        if not ch.size:
            return 0.0
        k = int(ch[0])
        return float(0.5 * (self.t[k - 1] + self.t[k])) if k > 0 else 0.0

    @property
    def step_size(self) -> float:
        return abs(self.final_setpoint - self.initial_y)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    @property
    def scenario(self):
        """This experiment as the shared :class:`pamtune.sim.scenario.Scenario`: a step (set-point,
        step time, duration, at rest at the initial output) when the set-point column is one step,
        else its recorded set-point as a held table."""
        from ..sim.scenario import Scenario

        levels = np.unique(self.setpoint)
        if levels.size <= 2 and np.all(np.diff((self.setpoint != self.setpoint[0]).astype(int)) >= 0):
            return Scenario.step(setpoint=self.final_setpoint, step_time_s=self.step_time_s,
                                 duration_s=self.duration_s, initial_y=self.initial_y)
        return Scenario.from_table(np.stack([self.t, self.setpoint], axis=1), duration_s=self.duration_s,
                                   hold=True, initial_y=self.initial_y)

    def replay_scenario(self):
        """Open loop: the recorded controller output replayed (:meth:`Scenario.replay_command`)."""
        from ..sim.scenario import Scenario

        if self.u is None:
            raise ConfigError(f"experiment {self.name}", "no u column", "a recorded controller output to replay")
        return Scenario.replay_command(np.stack([self.t, self.u], axis=1), duration_s=self.duration_s,
                                       initial_y=self.initial_y)


@dataclass
class Recording:
    """Step responses from one file.

    Attributes
    ----------
    experiments : list of Experiment
    unit : str
        ``"m"`` (mass-spring) or ``"deg"`` (arm).
    meta : dict
        ``# key = value`` metadata of the file.
    source : str
        File name (or ``"<text>"``).
    """

    experiments: list[Experiment]
    unit: str
    meta: dict[str, Any]
    source: str = "<text>"

    @property
    def has_pressure(self) -> bool:
        return all(e.pressure is not None for e in self.experiments)

    @property
    def n_samples(self) -> int:
        return sum(e.t.size for e in self.experiments)


def _column(name: str, src: str) -> tuple[str, float, str | None]:
    """(kind, factor, unit) of a header; kind in time/setpoint/position/pressure/u/experiment."""
    h = name.strip().lower()
    if h == "experiment":
        return "experiment", 1.0, None
    if h == "u":
        return "u", 1.0, None
    for kind, units in (("time", _T_UNITS), ("pressure_gauge", _P_UNITS)):
        if h == kind or h.startswith(kind + "_"):
            unit = h[len(kind) + 1:] if h != kind else ("s" if kind == "time" else "pa")
            if unit not in units:
                raise DataError(f"{src}: column '{name}': unknown {kind.split('_')[0]} unit '{unit}'; "
                                f"known: {', '.join(units)}")
            return ("pressure" if kind == "pressure_gauge" else kind), units[unit], unit
    for kind in ("setpoint", "position"):
        if h == kind:
            return kind, 1.0, None
        if h.startswith(kind + "_"):
            unit = h[len(kind) + 1:]
            if unit not in _POS_UNITS:
                raise DataError(f"{src}: column '{name}': unknown {kind} unit '{unit}'; "
                                f"known: {', '.join(_POS_UNITS)} (or no suffix: the load's unit, m or deg)")
            return kind, _POS_UNITS[unit][1], unit
    if h.startswith("pressure"):
        raise DataError(f"{src}: column '{name}': expected 'pressure_gauge_<unit>' with unit among "
                        f"{', '.join(_P_UNITS)}")
    return "other", 1.0, None


def parse_recording(text: str, source: str = "<text>", unit: str | None = None) -> Recording:
    """Parse the CSV text of a recording (see the module docstring for the format).

    Parameters
    ----------
    text : str
        The CSV, with optional leading ``# key = value`` metadata lines.
    source : str
        Name used in error messages.
    unit : {"m", "deg"}, optional
        Unit of unsuffixed ``setpoint``/``position`` columns (default: the metadata ``unit`` or
        metres).

    Returns
    -------
    Recording

    Raises
    ------
    DataError
        Missing columns, empty or non-numeric values, NaN, negative or non-increasing time,
        unknown units, gauge pressures below vacuum.
    """
    meta: dict[str, Any] = {}
    body: list[str] = []
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("#"):
            kv = s[1:].split("=", 1)
            if len(kv) == 2:
                k, v = kv[0].strip().lower(), kv[1].strip()
                if k in _META_FLOAT:
                    try:
                        meta[k] = float(v)
                    except ValueError:
                        raise DataError(f"{source}: metadata '{k}': {v!r} is not a number") from None
                else:
                    meta[k] = v
            continue
        if s:
            body.append(line)
    if not body:
        raise DataError(f"{source}: no header row (expected columns time_s, setpoint, position)")
    rows = list(csv.reader(body))
    header = [h.strip() for h in rows[0]]
    cols: dict[str, tuple[int, float, str | None]] = {}
    for j, h in enumerate(header):
        kind, fac, u = _column(h, source)
        if kind == "other":
            continue
        if kind in cols:
            raise DataError(f"{source}: two {kind} columns ('{header[cols[kind][0]]}' and '{h}')")
        cols[kind] = (j, fac, u)
    missing = [k for k in ("time", "setpoint", "position") if k not in cols]
    if missing:
        names = {"time": "time_s", "setpoint": "setpoint", "position": "position"}
        raise DataError(f"{source}: missing column(s) {', '.join(names[m] for m in missing)} "
                        f"(found: {', '.join(header)})")
    # the load's unit
    default_unit = unit or str(meta.get("unit", "m")).lower()
    if default_unit not in ("m", "deg"):
        raise DataError(f"{source}: unknown unit {default_unit!r} (metadata 'unit'); known: m, deg")
    units = {_POS_UNITS[cols[k][2]][0] for k in ("setpoint", "position") if cols[k][2] is not None}
    if len(units) > 1:
        raise DataError(f"{source}: set-point and position columns in different dimensions ({', '.join(sorted(units))})")
    rec_unit = units.pop() if units else default_unit
    if unit is not None and rec_unit != unit:
        raise DataError(f"{source}: position in {rec_unit} but the load's output is in {unit}")
    data: dict[str, list[float]] = {k: [] for k in cols if k != "experiment"}
    labels: list[str] = []
    for lineno, r in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in r):
            continue
        if len(r) < len(header):
            raise DataError(f"{source}: data row {lineno}: {len(r)} values for {len(header)} columns")
        for kind, (j, fac, _u) in cols.items():
            cell = r[j].strip()
            if kind == "experiment":
                labels.append(cell)
                continue
            if cell == "":
                raise DataError(f"{source}: data row {lineno}, column '{header[j]}': missing value")
            try:
                v = float(cell)
            except ValueError:
                raise DataError(f"{source}: data row {lineno}, column '{header[j]}': {cell!r} is not a number") from None
            if not math.isfinite(v):
                raise DataError(f"{source}: data row {lineno}, column '{header[j]}': value {cell!r} is not finite")
            if kind == "pressure" and v * fac < -_VACUUM_GAUGE_PA:
                raise DataError(f"{source}: data row {lineno}, column '{header[j]}': gauge pressure {v * fac:g} Pa "
                                f"is below vacuum (allowed: >= -{_VACUUM_GAUGE_PA:g} Pa; small negative readings "
                                f"from sensor noise are fine)")
            data[kind].append(v * fac)
    if not data["time"]:
        raise DataError(f"{source}: no data rows after the header")
    arr = {k: np.asarray(v) for k, v in data.items()}
    if "experiment" not in cols:
        labels = ["0"] * arr["time"].size
    order = list(dict.fromkeys(labels))
    lab = np.asarray(labels)
    gains = {k: float(meta[k]) for k in ("kp", "ki", "kd") if k in meta}
    exps: list[Experiment] = []
    for name in order:
        idx = np.nonzero(lab == name)[0]
        if np.any(np.diff(idx) != 1):
            raise DataError(f"{source}: experiment {name!r}: its rows are not contiguous")
        t = arr["time"][idx]
        if t[0] < 0:
            raise DataError(f"{source}: experiment {name!r}: negative time {t[0]:g} s "
                            f"(time starts at 0 at each experiment)")
        bad = np.nonzero(np.diff(t) <= 0)[0]
        if bad.size:
            k = int(bad[0])
            raise DataError(f"{source}: experiment {name!r}: time is not strictly increasing "
                            f"({t[k]:g} s then {t[k + 1]:g} s at data row {int(idx[k + 1]) + 2})")
        if t.size < 3:
            raise DataError(f"{source}: experiment {name!r}: {t.size} samples (at least 3 needed)")
        exps.append(Experiment(name, t, arr["setpoint"][idx], arr["position"][idx],
                               arr["pressure"][idx] if "pressure" in arr else None,
                               arr["u"][idx] if "u" in arr else None, dict(gains), meta.get("step_time_s")))
    return Recording(exps, rec_unit, meta, source)


def load_recording(path: str | Path, unit: str | None = None) -> Recording:
    """Read a recording CSV file (see :func:`parse_recording`).

    Raises
    ------
    DataError
        The file is missing, empty or malformed.
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{path}: no such file")
    return parse_recording(p.read_text(), source=str(path), unit=unit)
