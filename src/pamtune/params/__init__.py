"""Named, unit-labelled parameter sets (PyBaMM-style) and TOML configs.

>>> import pamtune
>>> p = pamtune.load_params("thesis-table1")          # a named set
>>> p["muscle.rest_length_m"]
0.127
>>> p2 = p.replace({"supply.gauge_pressure_pa": 5e5})  # a modified copy

A *config file* is a TOML parameter set that may name a ``base`` set and override any field;
tables for other commands (``[tune]``, ``[sweep]``, ``[bench]``, ...) are kept in
:attr:`ParameterSet.extra`. Every value is validated against :mod:`pamtune.params.spec`; a bad
value raises :class:`~pamtune.errors.ConfigError` naming the field, the value and the allowed range.
"""
from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from ..errors import ConfigError
from ..io import toml_key, toml_value
from .scenario_table import split_scenario
from .spec import FIELD_BY_KEY, FIELDS, SECTIONS, Field

#: Top-level tables a config may carry for other commands; kept verbatim in ``extra``.
EXTRA_SECTIONS = frozenset({"meta", "tune", "sweep", "schedule", "bench", "cluster", "robust",
                            "fit", "design", "track", "objective",
                            "labels", "tuning"})  # labels, units, default bounds: pamtune.params.labels


def _check(field: Field, value: Any, source: str | None) -> Any:
    if field.choices is not None:
        if not isinstance(value, str) or value not in field.choices:
            raise ConfigError(field.key, value, "one of " + ", ".join(repr(c) for c in field.choices), source)
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(field.key, value, f"a number [{field.unit}]", source)
    v = int(value) if field.integer else float(value)
    if not math.isfinite(v):
        raise ConfigError(field.key, value, "a finite number", source)
    if (field.lo is not None and v < field.lo) or (field.hi is not None and v > field.hi):
        raise ConfigError(field.key, value, f"a number in [{field.lo:g}, {field.hi:g}] {field.unit}", source)
    return v


class ParameterSet(Mapping[str, Any]):
    """A validated, immutable parameter set: a mapping ``"section.name" -> value``.

    Parameters
    ----------
    values : mapping, optional
        Overrides of the defaults, keyed ``"section.name"``.
    name : str
        A label (the named set or the config file it came from).
    extra : dict, optional
        Other tables of the config file (``tune``, ``sweep``, ...).
    source : str, optional
        File the values came from, quoted in error messages.
    """

    def __init__(self, values: Mapping[str, Any] | None = None, *, name: str = "custom",
                 extra: dict[str, Any] | None = None, source: str | None = None):
        data = {f.key: f.default for f in FIELDS}
        for key, value in (values or {}).items():
            if key not in FIELD_BY_KEY:
                section = key.split(".")[0]
                allowed = [f.name for f in FIELDS if f.section == section]
                hint = (f"a field of [{section}]: " + ", ".join(allowed)) if allowed else \
                    "a field 'section.name' with section in " + ", ".join(SECTIONS)
                raise ConfigError(key, value, hint, source)
            data[key] = _check(FIELD_BY_KEY[key], value, source)
        self._data = data
        self.name = name
        self.extra = dict(extra or {})
        self.source = source
        self._cross_check()

    def _cross_check(self) -> None:
        L = self._data["muscle.thread_length_m"]
        for k in ("muscle.rest_length_m", "muscle.initial_length_m"):
            if not self._data[k] < L:
                raise ConfigError(k, self._data[k], f"a length below muscle.thread_length_m = {L} m (the braid thread)", self.source)
        lz = L / math.sqrt(3.0)
        if not self._data["muscle.initial_length_m"] > lz:
            raise ConfigError("muscle.initial_length_m", self._data["muscle.initial_length_m"],
                              f"a length above the zero-force length L/sqrt(3) = {lz:.5f} m", self.source)

    # Mapping interface
    def __getitem__(self, key: str) -> Any:
        try:
            return self._data[key]
        except KeyError:
            raise ConfigError(key, None, "a parameter 'section.name'; see `pamtune params show`") from None

    def __iter__(self):
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def replace(self, values: Mapping[str, Any] | None = None, **kw: Any) -> "ParameterSet":
        """Return a copy with some fields changed (keys ``"section.name"``; in keyword form use
        ``section__name``)."""
        new = {k: v for k, v in self._data.items()}
        for k, v in {**(values or {}), **{k.replace("__", "."): v for k, v in kw.items()}}.items():
            new[k] = v
        changed = {k: v for k, v in new.items()}
        return ParameterSet(changed, name=self.name, extra=self.extra, source=self.source)

    @property
    def unit_scale(self) -> float:
        """Measurement units per internal coordinate unit: 1 for the mass-spring (metres), 180/pi
        for the arm (the controller, set-point, sensor and objectives work in degrees)."""
        return 1.0 if self._data["load.type"] == "mass_spring" else 180.0 / math.pi

    @property
    def measurement_unit(self) -> str:
        return "m" if self._data["load.type"] == "mass_spring" else "deg"

    def section(self, name: str) -> dict[str, Any]:
        """The fields of one section, keyed by field name."""
        return {f.name: self._data[f.key] for f in FIELDS if f.section == name}

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Nested ``{section: {name: value}}`` (TOML layout)."""
        return {s: self.section(s) for s in SECTIONS}

    def to_toml(self) -> str:
        """The full parameter set as TOML text (every field, with units as comments)."""
        out = [f"# pamtune parameter set '{self.name}'"]
        for s in SECTIONS:
            out.append(f"\n[{s}]")
            for f in FIELDS:
                if f.section == s:
                    out.append(f"{f.name} = {toml_value(self._data[f.key])}" + (f"  # {f.unit}" if f.unit else ""))
            if s == "scenario":   # the set's own profile (pamtune.params.scenario_table)
                out += [f"{toml_key(k)} = {toml_value(v)}" for k, v in (self.extra.get("scenario") or {}).items()]
        return "\n".join(out) + "\n"

    def table(self) -> list[dict[str, Any]]:
        """Rows ``{key, value, unit, doc, reason}`` for display."""
        return [{"key": f.key, "value": self._data[f.key], "unit": f.unit, "doc": f.doc, "reason": f.reason}
                for f in FIELDS]

    def __repr__(self) -> str:
        return f"ParameterSet({self.name!r}, load={self._data['load.type']!r})"


def available_sets() -> list[str]:
    """Names of the parameter sets shipped with pamtune."""
    d = resources.files("pamtune.data") / "params"
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def _flatten(doc: dict[str, Any], source: str) -> tuple[dict[str, Any], dict[str, Any], str | None]:
    values: dict[str, Any] = {}
    extra: dict[str, Any] = {}
    base = doc.get("base")
    for key, val in doc.items():
        if key == "base":
            if not isinstance(val, str):
                raise ConfigError("base", val, "the name of a parameter set: " + ", ".join(available_sets()), source)
            continue
        if key in SECTIONS:
            if not isinstance(val, dict):
                raise ConfigError(key, val, f"a table [{key}]", source)
            if key == "scenario":   # profile keys (a Scenario), not schema fields
                val, prof = split_scenario(val, source)
                if prof:
                    extra["scenario"] = prof
            for name, v in val.items():
                values[f"{key}.{name}"] = v
        elif key in EXTRA_SECTIONS:
            extra[key] = val
        else:
            raise ConfigError(key, val, "a table among " + ", ".join(list(SECTIONS) + sorted(EXTRA_SECTIONS)) + ", or 'base'", source)
    return values, extra, base


def load_params(name_or_path: str | Path = "thesis-table1", overrides: Mapping[str, Any] | None = None) -> ParameterSet:
    """Load a named parameter set or a TOML config file.

    Parameters
    ----------
    name_or_path : str or Path
        A shipped set name (see :func:`available_sets`) or a path to a ``.toml`` file. A file may
        set ``base = "NAME"`` to start from a named set.
    overrides : mapping, optional
        Further ``"section.name" -> value`` changes.

    Returns
    -------
    ParameterSet
    """
    text_path = str(name_or_path)
    path = Path(text_path)
    if text_path in available_sets():
        res = resources.files("pamtune.data") / "params" / f"{text_path}.toml"
        doc, source, label = tomllib.loads(res.read_text()), f"<{text_path}>", text_path
    elif path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ConfigError("config", text_path, "an existing TOML file or a parameter set: " + ", ".join(available_sets()))
        try:
            doc = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError("config", text_path, f"valid TOML ({exc})") from None
        source, label = str(path), path.stem
    else:
        raise ConfigError("config", text_path, "an existing TOML file or a parameter set: " + ", ".join(available_sets()))
    values, extra, base = _flatten(doc, source)
    if base is not None:
        if base not in available_sets():
            raise ConfigError("base", base, "a parameter set: " + ", ".join(available_sets()), source)
        base_set = load_params(base)
        values = {**{k: v for k, v in base_set.items()}, **values}
        extra = {**base_set.extra, **extra}
    values.update(overrides or {})
    return ParameterSet(values, name=label, extra=extra, source=source)


__all__ = ["ParameterSet", "load_params", "available_sets", "FIELDS"]
