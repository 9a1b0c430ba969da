"""Reading real recordings as they are: column -> signal mapping, units, offsets, cycles.

A rig description (:mod:`pamtune.rigs.rig`) carries a ``[recording]`` table that says how to read
the rig's files; :func:`read_recording` applies it and returns a :class:`Recording` whose signals
are in SI units with pamtune's conventions:

=================  =========  ==================================================================
signal             SI unit    meaning
=================  =========  ==================================================================
``time``           s          sample time (or ``sample_period_s`` for quasi-static samples)
``command``        V          regulator command
``pressure``       Pa         gauge pressure in the muscle
``position``       m          contraction from rest, positive = shorter
``valve_fill``     -          fill (inlet) valve duty in [0, 1]
``valve_exhaust``  -          exhaust valve duty in [0, 1]
=================  =========  ==================================================================

Each mapped column is converted as ``SI = unit_factor * sign * clip(scale * raw + offset,
clip_min, clip_max)`` (``unit`` names the unit of the value *after* scale and offset; pressures
can be ``gauge`` or ``absolute``). That covers, for example, a Schmalz VP8 sensor read in volts,
``p[bar] = max(0, 0.9 p[V] - 1.0)``, as ``scale = 0.9, offset = -1.0, clip_min = 0, unit = "bar"``;
a time column in milliseconds whatever its header says (``unit = "ms"``); an Arduino PWM value
0-255 as a duty (``scale = 0.00392156862745098`` or ``unit = "pwm255"``).

Fields are split on ``separator`` (default ``,``) and stripped, so ``"1 ,  1 ,  6920"`` reads.
A recording made of repeated cycles (``cycles.rows`` rows each, or ``rows = "auto"``: a new cycle
starts wherever the ``cycles.split_on`` signal, default the command, comes back to its minimum, so
staircases of any step size split right) can drop cycles that are exact row-for-row copies of an
earlier one (``cycles.drop_duplicates = true``): they carry no new
information, and fitting on them would count the same measurement twice. What was dropped is said
in :attr:`Recording.notes`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError, DataError

#: Signals a column may be mapped to, and their SI unit.
SIGNALS = {
    "time": "s", "command": "V", "pressure": "Pa", "position": "m",
    "valve_fill": "-", "valve_exhaust": "-",
}

#: Units per signal: factor to SI.
UNITS: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0},
    "command": {"V": 1.0, "mV": 1e-3},
    "pressure": {"Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "bar": 1e5, "mbar": 1e2, "psi": 6894.757293168},
    "position": {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6},
    "valve_fill": {"-": 1.0, "%": 1e-2, "pwm255": 1.0 / 255.0},
    "valve_exhaust": {"-": 1.0, "%": 1e-2, "pwm255": 1.0 / 255.0},
}

P_ATM = 101325.0

_COLUMN_KEYS = {"column", "unit", "scale", "offset", "clip_min", "clip_max", "sign", "reference"}


@dataclass
class ColumnMap:
    """How one column becomes one signal (see the module docstring)."""

    signal: str
    column: str
    unit: str
    scale: float = 1.0
    offset: float = 0.0
    clip_min: float = -math.inf
    clip_max: float = math.inf
    sign: float = 1.0
    reference: str = ""

    def convert(self, raw: np.ndarray) -> np.ndarray:
        """Raw column values -> SI signal values."""
        x = np.clip(self.scale * raw + self.offset, self.clip_min, self.clip_max)
        x = self.sign * x * UNITS[self.signal][self.unit]
        if self.signal == "pressure" and self.reference == "absolute":
            x = x - P_ATM
        return x


@dataclass
class RecordingSpec:
    """The ``[recording]`` table of a rig description, validated."""

    columns: dict[str, ColumnMap]
    separator: str = ","
    header_rows: int = 1
    sample_period_s: float | None = None
    kind: str = "transient"
    cycle_rows: int | str | None = None
    drop_duplicates: bool = False
    source: str | None = None
    cycle_split: str = "command"
    sample_period_from_name: dict[str, str] | None = None
    period_given: bool = False

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str | None = None) -> "RecordingSpec":
        """Validate a ``[recording]`` table; raise ConfigError naming the field."""
        known = {"separator", "header_rows", "sample_period_s", "kind", "columns", "cycles", "sample_period_from_name"}
        for k in d:
            if k not in known:
                raise ConfigError(f"recording.{k}", d[k], f"one of {', '.join(sorted(known))}", source)
        cols = d.get("columns")
        if not isinstance(cols, Mapping) or not cols:
            raise ConfigError("recording.columns", cols, "a table signal = {column = NAME, unit = UNIT, ...}", source)
        maps: dict[str, ColumnMap] = {}
        for sig, c in cols.items():
            f = f"recording.columns.{sig}"
            if sig not in SIGNALS:
                raise ConfigError(f, sig, f"a signal among {', '.join(SIGNALS)}", source)
            if isinstance(c, str):
                c = {"column": c}
            if not isinstance(c, Mapping) or "column" not in c:
                raise ConfigError(f, c, "a table with at least column = NAME", source)
            for k in c:
                if k not in _COLUMN_KEYS:
                    raise ConfigError(f"{f}.{k}", c[k], f"one of {', '.join(sorted(_COLUMN_KEYS))}", source)
            unit = c.get("unit", SIGNALS[sig])
            if unit not in UNITS[sig]:
                raise ConfigError(f"{f}.unit", unit, f"one of {', '.join(UNITS[sig])}", source)
            num = {}
            for k, dflt in (("scale", 1.0), ("offset", 0.0), ("clip_min", -math.inf), ("clip_max", math.inf),
                            ("sign", 1.0)):
                v = c.get(k, dflt)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                    raise ConfigError(f"{f}.{k}", v, "a number", source)
                num[k] = float(v)
            if num["sign"] not in (1.0, -1.0):
                raise ConfigError(f"{f}.sign", c.get("sign"), "1 or -1", source)
            ref = c.get("reference", "")
            allowed_ref = {"pressure": ("", "gauge", "absolute"),
                           "position": ("", "contraction", "length-change")}.get(sig, ("",))
            if ref not in allowed_ref:
                raise ConfigError(f"{f}.reference", ref, f"one of {', '.join(repr(a) for a in allowed_ref)}", source)
            m = ColumnMap(sig, str(c["column"]), unit, reference=ref, **num)
            if sig == "position" and ref == "length-change":
                m.sign = -m.sign   # a length increase is a negative contraction
            maps[sig] = m
        sep = d.get("separator", ",")
        if not isinstance(sep, str) or not sep.strip() and sep not in ("\t", " "):
            raise ConfigError("recording.separator", sep, "a separator string, e.g. ',' or ';'", source)
        hr = d.get("header_rows", 1)
        if isinstance(hr, bool) or not isinstance(hr, int) or hr < 0:
            raise ConfigError("recording.header_rows", hr, "an integer >= 0", source)
        sp = d.get("sample_period_s")
        if sp is not None and (isinstance(sp, bool) or not isinstance(sp, (int, float)) or not sp > 0):
            raise ConfigError("recording.sample_period_s", sp, "a number > 0 [s]", source)

        pfn = d.get("sample_period_from_name")
        if pfn is not None:
            import re

            if (not isinstance(pfn, Mapping) or not isinstance(pfn.get("pattern"), str)
                    or pfn.get("unit", "s") not in UNITS["time"]):
                raise ConfigError("recording.sample_period_from_name", pfn,
                                  "{pattern = 'REGEX with one group', unit = 's' | 'ms' | ...}", source)
            try:
                if re.compile(pfn["pattern"]).groups != 1:
                    raise re.error("needs exactly one group")
            except re.error as exc:
                raise ConfigError("recording.sample_period_from_name.pattern", pfn["pattern"],
                                  f"a regular expression with one group ({exc})", source) from None
            pfn = {"pattern": pfn["pattern"], "unit": pfn.get("unit", "s")}
        if "time" not in maps and sp is None and pfn is None:
            raise ConfigError("recording.sample_period_s", None,
                              "a sample period [s] (or sample_period_from_name) when no column is mapped to 'time'", source)
        kind = d.get("kind", "transient" if "time" in maps else "staircase")
        if kind not in ("transient", "staircase"):
            raise ConfigError("recording.kind", kind, "'transient' or 'staircase'", source)
        cyc = d.get("cycles", {})
        if not isinstance(cyc, Mapping):
            raise ConfigError("recording.cycles", cyc, "a table {rows = N, drop_duplicates = true}", source)
        rows = cyc.get("rows")
        if rows is not None and rows != "auto" and (isinstance(rows, bool) or not isinstance(rows, int) or rows < 2):
            raise ConfigError("recording.cycles.rows", rows, "an integer >= 2 (rows per cycle) or 'auto'", source)
        split = cyc.get("split_on", "command")
        if rows == "auto" and split not in maps:
            raise ConfigError("recording.cycles.split_on", split, f"a mapped signal ({', '.join(maps)})", source)
        for k in cyc:
            if k not in ("rows", "drop_duplicates", "split_on"):
                raise ConfigError(f"recording.cycles.{k}", cyc[k], "rows, drop_duplicates, split_on", source)
        dd = cyc.get("drop_duplicates", False)
        if not isinstance(dd, bool):
            raise ConfigError("recording.cycles.drop_duplicates", dd, "true or false", source)
        return cls(maps, sep, hr, None if sp is None else float(sp), kind, rows, dd, source, split, pfn)

    def to_dict(self) -> dict[str, Any]:
        """The table back (for a fitted rig file)."""
        cols = {}
        for sig, m in self.columns.items():
            c: dict[str, Any] = {"column": m.column, "unit": m.unit}
            for k, dflt in (("scale", 1.0), ("offset", 0.0), ("clip_min", -math.inf), ("clip_max", math.inf)):
                v = getattr(m, k)
                if v != dflt:
                    c[k] = v
            sign = -m.sign if m.reference == "length-change" else m.sign
            if sign != 1.0:
                c["sign"] = sign
            if m.reference:
                c["reference"] = m.reference
            cols[sig] = c
        out: dict[str, Any] = {"separator": self.separator, "header_rows": self.header_rows, "kind": self.kind}
        if self.sample_period_s is not None:
            out["sample_period_s"] = self.sample_period_s
        if self.sample_period_from_name:
            out["sample_period_from_name"] = dict(self.sample_period_from_name)
        if self.cycle_rows:
            out["cycles"] = {"rows": self.cycle_rows, "drop_duplicates": self.drop_duplicates,
                             "split_on": self.cycle_split}
        out["columns"] = cols
        return out


@dataclass
class Recording:
    """A recording read through a :class:`RecordingSpec`.

    Attributes
    ----------
    path : str
        The file.
    signals : dict of str to ndarray
        SI signals (see the module docstring), one value per kept row; ``time`` always present.
    row : ndarray
        1-based line number in the file of each kept row (for messages).
    cycle : ndarray
        1-based cycle number of each kept row in the file's numbering (0 without cycles).
    kind : str
        ``staircase`` (quasi-static samples) or ``transient``.
    sample_period_s : float or None
        Settle time of a quasi-static sample.
    notes : list of str
        What the reader did that a user should know (dropped duplicate cycles...).
    dropped_cycles : dict of int to int
        Dropped cycle -> the earlier cycle it copies.
    """

    path: str
    signals: dict[str, np.ndarray]
    row: np.ndarray
    cycle: np.ndarray
    kind: str
    sample_period_s: float | None
    notes: list[str] = field(default_factory=list)
    dropped_cycles: dict[int, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.row)

    @property
    def cycles(self) -> list[int]:
        """Kept cycle numbers (file numbering)."""
        return sorted({int(c) for c in self.cycle if c > 0})

    def phases(self) -> np.ndarray:
        """Phase label of each row of a valve-driven transient: ``fill`` where the fill valve is
        open, ``vent`` where the exhaust is open, else the label of the phase before (``idle``
        before the first)."""
        n = len(self)
        out = np.empty(n, dtype=object)
        vf = self.signals.get("valve_fill", np.zeros(n))
        ve = self.signals.get("valve_exhaust", np.zeros(n))
        last = "idle"
        for k in range(n):
            if vf[k] > 0 and vf[k] >= ve[k]:
                last = "fill"
            elif ve[k] > 0:
                last = "vent"
            out[k] = last
        first = next((p for p in out if p != "idle"), "idle")
        out[out == "idle"] = first   # rest before the first valve action belongs to it
        return out

    def select(self, part: str | None) -> np.ndarray:
        """Boolean mask of the rows named by ``part``.

        ``None``/``all``: every row; ``cycle:1`` / ``cycle:2,4``: cycles in the file's numbering;
        ``phase:fill`` / ``phase:vent``: phases of a valve-driven transient; ``rows:A:B``: rows
        ``A..B`` of the kept rows (0-based, B excluded).
        """
        n = len(self)
        if part in (None, "", "all"):
            return np.ones(n, bool)
        kind, _, what = str(part).partition(":")
        if kind == "cycle":
            try:
                want = [int(x) for x in what.split(",") if x.strip()]
            except ValueError:
                raise ConfigError("--part", part, "cycle:N[,M...] with cycle numbers") from None
            if not want:
                raise ConfigError("--part", part, "cycle:N[,M...] with cycle numbers")
            for c in want:
                if c in self.dropped_cycles:
                    raise ConfigError("--part", part, f"kept cycles {self.cycles} (cycle {c} is a copy of "
                                      f"cycle {self.dropped_cycles[c]} and was dropped)")
                if c not in self.cycles:
                    raise ConfigError("--part", part, f"kept cycles {self.cycles}")
            return np.isin(self.cycle, want)
        if kind == "phase":
            ph = self.phases()
            names = sorted(set(ph))
            want = [w.strip() for w in what.split(",") if w.strip()]
            if not want or any(w not in names for w in want):
                raise ConfigError("--part", part, f"phase:NAME with NAME among {', '.join(names)}")
            return np.isin(ph, want)
        if kind == "rows":
            a, _, b = what.partition(":")
            try:
                a, b = int(a), int(b) if b else n
            except ValueError:
                raise ConfigError("--part", part, "rows:A:B (0-based, B excluded)") from None
            if not 0 <= a < b <= n:
                raise ConfigError("--part", part, f"rows:A:B with 0 <= A < B <= {n}")
            m = np.zeros(n, bool)
            m[a:b] = True
            return m
        raise ConfigError("--part", part, "all, cycle:N[,M], phase:NAME or rows:A:B")


def with_sample_period(spec: RecordingSpec, period: float | None) -> RecordingSpec:
    """``spec`` with another quasi-static sample period [s] (``None``: unchanged)."""
    if period is None:
        return spec
    if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
        raise ConfigError("--sample-period", period, "a number > 0 [s]")
    if "time" in spec.columns:
        raise ConfigError("--sample-period", period, "only for recordings without a time column (this rig maps one)")
    import dataclasses

    return dataclasses.replace(spec, sample_period_s=float(period), period_given=True)  # wins over the file name


def _split(line: str, sep: str) -> list[str]:
    if sep.strip() == "":
        return line.split()
    return [f.strip() for f in line.split(sep.strip())]


def read_recording(path: str | Path, spec: RecordingSpec) -> Recording:
    """Read ``path`` as ``spec`` says.

    Raises
    ------
    DataError
        File missing or empty, a mapped column absent (the message lists the file's columns),
        a row with the wrong number of fields, a non-numeric or non-finite value (file, line,
        column, value), time going backwards, a row count that is not a whole number of cycles.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig", errors="replace")
    except OSError as exc:
        raise DataError(f"{p}: cannot read the recording ({exc.strerror or exc})") from None
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip()]
    if len(lines) <= spec.header_rows:
        raise DataError(f"{p}: no data rows (expected {spec.header_rows} header row(s) and data)")
    if spec.header_rows:
        header = _split(lines[spec.header_rows - 1][1], spec.separator)
    else:
        header = [str(i) for i in range(len(_split(lines[0][1], spec.separator)))]
    data = lines[spec.header_rows:]
    idx: dict[str, int] = {}
    for sig, m in spec.columns.items():
        if m.column not in header:
            raise DataError(f"{p}: column {m.column!r} (mapped to signal '{sig}' by recording.columns.{sig}) "
                            f"is not in the file; its columns are {header}")
        idx[sig] = header.index(m.column)
    raw = {sig: np.empty(len(data)) for sig in spec.columns}
    rows = np.empty(len(data), dtype=int)
    texts: list[str] = []
    for j, (lineno, ln) in enumerate(data):
        fields = _split(ln, spec.separator)
        if len(fields) != len(header):
            raise DataError(f"{p}: line {lineno}: {len(fields)} fields, expected {len(header)} "
                            f"(the header's columns, separated by {spec.separator!r})")
        for sig, i in idx.items():
            try:
                v = float(fields[i])
            except ValueError:
                raise DataError(f"{p}: line {lineno}, column {header[i]!r}: {fields[i]!r} is not a number") from None
            if not math.isfinite(v):
                raise DataError(f"{p}: line {lineno}, column {header[i]!r}: {fields[i]!r}; expected a finite number")
            raw[sig][j] = v
        rows[j] = lineno
        texts.append(",".join(fields))
    sig = {s: spec.columns[s].convert(raw[s]) for s in spec.columns}
    n = len(rows)
    notes: list[str] = []
    cycle = np.zeros(n, dtype=int)
    keep = np.ones(n, bool)
    dropped: dict[int, int] = {}
    if spec.cycle_rows:
        if spec.cycle_rows == "auto":
            x = sig[spec.cycle_split]
            lo = float(np.min(x))
            tol = 1e-9 * max(float(np.ptp(x)), 1.0)
            at_min = x <= lo + tol
            starts = [0] + [k for k in range(1, n) if at_min[k] and not at_min[k - 1]]
        else:
            if n % spec.cycle_rows:
                raise DataError(f"{p}: {n} data rows is not a whole number of cycles of {spec.cycle_rows} rows "
                                f"(recording.cycles.rows)")
            starts = list(range(0, n, spec.cycle_rows))
        bounds = list(zip(starts, starts[1:] + [n]))
        for c, (a, b) in enumerate(bounds):
            cycle[a:b] = c + 1
        if spec.drop_duplicates:
            for c, (a, b) in enumerate(bounds):
                for e, (ea, eb) in enumerate(bounds[:c]):
                    if e + 1 in dropped or eb - ea != b - a:
                        continue
                    if texts[a:b] == texts[ea:eb]:
                        dropped[c + 1] = e + 1
                        keep[a:b] = False
                        notes.append(f"cycle {c + 1} (lines {rows[a]}-{rows[b - 1]}) is a row-for-row copy of cycle "
                                     f"{e + 1}: dropped")
                        break
    if "time" in sig:
        t = sig["time"]
        bad = np.nonzero(np.diff(t) <= 0)[0]
        if len(bad) and not spec.cycle_rows:
            k = int(bad[0]) + 1
            raise DataError(f"{p}: line {rows[k]}, column {spec.columns['time'].column!r}: time "
                            f"{float(raw['time'][k])!r} does not increase (previous {float(raw['time'][k - 1])!r})")
        sig["time"] = t - t[0]
    else:
        period, how = spec.sample_period_s, "recording.sample_period_s"
        if spec.sample_period_from_name and not spec.period_given:
            import re

            m = re.search(spec.sample_period_from_name["pattern"], p.name)
            if m:
                try:
                    period = float(m.group(1)) * UNITS["time"][spec.sample_period_from_name["unit"]]
                    how = "the file name"
                except ValueError:
                    pass
        if not period or not period > 0:
            raise DataError(f"{p}: no sample period: the file name does not match "
                            f"recording.sample_period_from_name and recording.sample_period_s is not set")
        sig["time"] = np.arange(n, dtype=float) * float(period)
        spec_period = float(period)
        notes.append(f"no time column: one quasi-static sample every {period:g} s (from {how})")
    for s in list(sig):
        sig[s] = sig[s][keep]
    period_out = spec_period if "time" not in spec.columns else spec.sample_period_s
    return Recording(str(p), sig, rows[keep], cycle[keep], spec.kind, period_out, notes, dropped)
