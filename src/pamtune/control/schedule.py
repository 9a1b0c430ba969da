"""Gain scheduling: a table of PID gains per step between operating points, looked up online by
the step's start, target and direction (thesis 6.8.1.2: "a table with PID parameters for specific
contraction ranges that can be switched online").

A table row is ``(y_from, y_to, kp, ki, kd)`` (outputs in the measurement units: metres for the
mass-spring system, degrees for the arm). ``y_to > y_from`` is an *up* step (contraction of the
muscle: the mass is lifted), ``y_to < y_from`` a *down* step (extension). Tables are written by
``pamtune schedule`` (:mod:`pamtune.sweep.schedule`) as CSV and TOML::

    from pamtune.control.schedule import ScheduledGains
    sg = ScheduledGains.from_table("table_dir/schedule.toml", mode="interpolate")
    kp, ki, kd = sg.gains(0.01, 0.025)

Modes
-----
``nearest``
    The row of the same direction whose ``(y_from, y_to)`` is nearest (Euclidean) to the query.
``interpolate``
    Piecewise-linear (barycentric) interpolation of each gain over a Delaunay triangulation of
    the same-direction rows in the ``(y_from, y_to)`` plane; outside their convex hull (e.g. steps
    smaller than the table's smallest) it falls back to ``nearest``. With rows that do not span a
    triangle (e.g. only adjacent-pair steps, which lie on one line when the points are evenly
    spaced) it interpolates between the two nearest rows, inverse-distance weighted.

A query without a same-direction row (or with ``y_from == y_to``) uses all rows.
"""
from __future__ import annotations

import csv
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..errors import ConfigError, DataError
from .pid import PID

__all__ = ["ScheduledGains", "ScheduledPID", "MODES", "direction"]

MODES = ("nearest", "interpolate")


def direction(y_from: float, y_to: float) -> str:
    """``"up"`` (contraction, output increases), ``"down"`` (extension) or ``"hold"``."""
    return "up" if y_to > y_from else ("down" if y_to < y_from else "hold")


@dataclass
class ScheduledGains:
    """A gain-scheduling table with online lookup.

    Parameters
    ----------
    y_from, y_to : array (m,)
        Start and target output of each row.
    gains : array (m, 3)
        ``kp, ki, kd`` of each row.
    mode : {"nearest", "interpolate"}
        Lookup rule (see the module docstring).
    meta : dict
        Free-form information (objective, optimiser, units).
    """

    y_from: np.ndarray
    y_to: np.ndarray
    gains_table: np.ndarray
    mode: str = "nearest"
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.y_from = np.asarray(self.y_from, float).ravel()
        self.y_to = np.asarray(self.y_to, float).ravel()
        self.gains_table = np.asarray(self.gains_table, float).reshape(-1, 3)
        m = self.y_from.size
        if m == 0 or self.y_to.size != m or self.gains_table.shape[0] != m:
            raise DataError(f"gain table: {m} y_from, {self.y_to.size} y_to and {self.gains_table.shape[0]} gain rows; "
                            "need the same number >= 1")
        if not (np.all(np.isfinite(self.y_from)) and np.all(np.isfinite(self.y_to))
                and np.all(np.isfinite(self.gains_table))):
            raise DataError("gain table: non-finite entries")
        if self.mode not in MODES:
            raise ConfigError("mode", self.mode, "one of " + ", ".join(MODES))
        self._interp: dict[str, Any] = {}

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_rows(cls, rows: Iterable[Mapping[str, Any]], mode: str = "nearest",
                  meta: Mapping[str, Any] | None = None) -> "ScheduledGains":
        """Build from mappings with keys ``y_from, y_to, kp, ki, kd``."""
        rows = list(rows)
        try:
            yf = [float(r["y_from"]) for r in rows]
            yt = [float(r["y_to"]) for r in rows]
            g = [[float(r["kp"]), float(r["ki"]), float(r["kd"])] for r in rows]
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"gain table rows need numeric y_from, y_to, kp, ki, kd ({exc})") from None
        return cls(np.array(yf), np.array(yt), np.array(g).reshape(-1, 3), mode, dict(meta or {}))

    @classmethod
    def from_table(cls, path: str | Path, mode: str = "nearest") -> "ScheduledGains":
        """Read a table written by ``pamtune schedule``: ``.toml``, ``.csv``, or its directory."""
        p = Path(path)
        if p.is_dir():
            for name in ("schedule.toml", "schedule.csv"):
                if (p / name).is_file():
                    p = p / name
                    break
            else:
                raise DataError(f"{path}: no schedule.toml or schedule.csv in this directory")
        if not p.is_file():
            raise ConfigError("table", str(path), "an existing schedule .toml/.csv file or its directory")
        if p.suffix == ".toml":
            try:
                doc = tomllib.loads(p.read_text())
            except tomllib.TOMLDecodeError as exc:
                raise DataError(f"{p}: invalid TOML ({exc})") from None
            rows = doc.get("entry", [])
            if not rows:
                raise DataError(f"{p}: no [[entry]] tables")
            return cls.from_rows(rows, mode, doc.get("meta", {}))
        with p.open(newline="") as f:
            rows = [r for r in csv.DictReader(f)]
        if not rows:
            raise DataError(f"{p}: no rows")
        return cls.from_rows(rows, mode, {"source": str(p)})

    # ------------------------------------------------------------------ lookup
    def _rows(self, d: str) -> np.ndarray:
        if d == "hold":
            return np.arange(self.y_from.size)
        dirs = np.where(self.y_to > self.y_from, "up", np.where(self.y_to < self.y_from, "down", "hold"))
        idx = np.nonzero(dirs == d)[0]
        return idx if idx.size else np.arange(self.y_from.size)

    def _nearest(self, rows: np.ndarray, q: np.ndarray) -> np.ndarray:
        pts = np.column_stack([self.y_from[rows], self.y_to[rows]])
        d2 = ((pts - q) ** 2).sum(axis=1)
        return self.gains_table[rows[int(np.argmin(d2))]]

    def _interpolate(self, d: str, rows: np.ndarray, q: np.ndarray) -> np.ndarray:
        if d not in self._interp:
            from scipy.interpolate import LinearNDInterpolator
            pts = np.column_stack([self.y_from[rows], self.y_to[rows]])
            try:
                self._interp[d] = LinearNDInterpolator(pts, self.gains_table[rows], fill_value=np.nan)
            except Exception:  # fewer than 3 rows or all on a line: no triangulation
                self._interp[d] = None
        f = self._interp[d]
        if f is not None:
            g = np.asarray(f(q[None, :]))[0]
            if np.all(np.isfinite(g)):
                return g
            return self._nearest(rows, q)
        pts = np.column_stack([self.y_from[rows], self.y_to[rows]])
        dist = np.sqrt(((pts - q) ** 2).sum(axis=1))
        if rows.size == 1 or dist.min() == 0:
            return self.gains_table[rows[int(np.argmin(dist))]]
        j = np.argsort(dist)[:2]
        w = 1.0 / dist[j]
        return (self.gains_table[rows[j]] * w[:, None]).sum(axis=0) / w.sum()

    def gains(self, y_from: float, y_to: float, mode: str | None = None) -> tuple[float, float, float]:
        """Gains ``(kp, ki, kd)`` for a step from ``y_from`` to ``y_to``.

        Parameters
        ----------
        y_from, y_to : float
            Output at the start of the step and the new set-point (measurement units).
        mode : str, optional
            Override the table's lookup mode.
        """
        m = mode or self.mode
        if m not in MODES:
            raise ConfigError("mode", m, "one of " + ", ".join(MODES))
        if not (math.isfinite(y_from) and math.isfinite(y_to)):
            raise ConfigError("y", (y_from, y_to), "finite outputs")
        d = direction(y_from, y_to)
        rows = self._rows(d)
        q = np.array([float(y_from), float(y_to)])
        g = self._nearest(rows, q) if m == "nearest" or d == "hold" else self._interpolate(d, rows, q)
        return float(g[0]), float(g[1]), float(g[2])

    def gains_many(self, y_from: Sequence[float], y_to: Sequence[float], mode: str | None = None) -> np.ndarray:
        """``(n, 3)`` gains for many steps (for per-instance ``kp/ki/kd`` arrays of a batch)."""
        yf = np.broadcast_to(np.asarray(y_from, float), np.shape(y_to) if np.ndim(y_to) else np.shape(y_from))
        yt = np.broadcast_to(np.asarray(y_to, float), yf.shape)
        return np.array([self.gains(float(a), float(b), mode) for a, b in zip(yf.ravel(), yt.ravel())]).reshape(-1, 3)

    def rows(self) -> list[dict[str, float]]:
        """The table as a list of ``{y_from, y_to, direction, kp, ki, kd}``."""
        return [{"y_from": float(a), "y_to": float(b), "direction": direction(a, b), "kp": float(g[0]),
                 "ki": float(g[1]), "kd": float(g[2])} for a, b, g in zip(self.y_from, self.y_to, self.gains_table)]

    def __len__(self) -> int:
        return int(self.y_from.size)


class ScheduledPID:
    """A PID whose gains are switched from a :class:`ScheduledGains` table at each set-point change.

    The gains are looked up with the measured output at the moment the set-point changes as
    ``y_from``. The integrator state is kept across a switch.

    Parameters
    ----------
    table : ScheduledGains
        The schedule.
    **pid_kw
        Options of :class:`pamtune.control.pid.PID` (``u_lim``, ``anti_windup``, ...).
    """

    def __init__(self, table: ScheduledGains, **pid_kw: Any) -> None:
        self.table = table
        self.pid = PID(0.0, 0.0, 0.0, **pid_kw)
        self.setpoint: float | None = None
        self.switches: list[tuple[float, float, tuple[float, float, float]]] = []

    def reset(self) -> None:
        """Reset the PID state and forget the set-point."""
        self.pid.reset()
        self.setpoint = None

    def update(self, setpoint: float, y: float, dt: float) -> float:
        """One control update; switches gains when ``setpoint`` differs from the previous one."""
        if self.setpoint is None or setpoint != self.setpoint:
            g = self.table.gains(float(y), float(setpoint))
            self.pid.kp, self.pid.ki, self.pid.kd = g
            self.switches.append((float(y), float(setpoint), g))
            self.setpoint = float(setpoint)
        return self.pid.update(setpoint, y, dt)

    @property
    def gains(self) -> tuple[float, float, float]:
        return self.pid.kp, self.pid.ki, self.pid.kd
