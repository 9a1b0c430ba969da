"""One writer for TOML and JSON, with one convention for non-finite numbers.

Every file or stream pamtune writes goes through these functions, so a NaN or an infinity looks
the same everywhere and reads back as the number it was:

========  ==================  ===========================================================
value     TOML                JSON (strict: RFC 8259 has no NaN/Infinity)
========  ==================  ===========================================================
NaN       ``nan``             ``null``
+inf      ``inf``             ``"inf"``
-inf      ``-inf``            ``"-inf"``
========  ==================  ===========================================================

TOML 1.0 has ``nan``/``inf`` literals (``tomllib`` reads them as floats). JSON has none: NaN
is ``null`` (what ``JSON.stringify``, pandas and the CLI's ``--json`` give) and an infinity is a
string; :func:`read_json` / :func:`loads_json` turn them back (``null`` into NaN only where asked,
since ``null`` is also "no value"). numpy scalars and arrays are written as numbers and lists;
objects with ``to_dict()`` through it.

This room sits at the bottom of the layering (it imports only :mod:`pamtune.errors`): every room
may use it.
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = ["jsonable", "dumps_json", "write_json", "loads_json", "read_json", "decode_nonfinite",
           "toml_value", "toml_key", "dumps_toml", "write_toml"]

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


# --------------------------------------------------------------------------------------- JSON
def jsonable(obj: Any) -> Any:
    """``obj`` with numpy values, tuples and ``to_dict()`` objects turned into JSON types and the
    non-finite floats encoded (NaN -> ``None``, ±inf -> ``"inf"``/``"-inf"``).

    Parameters
    ----------
    obj : any
        Nested dicts, lists, tuples, numbers, strings, numpy scalars/arrays, or objects with
        ``to_dict()``; anything else becomes ``str(obj)``.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, np.integer)) and not isinstance(obj, np.bool_):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if math.isfinite(v):
            return v
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "to_dict"):
        return jsonable(obj.to_dict())
    return str(obj)


def dumps_json(obj: Any, *, indent: int | None = 2, sort_keys: bool = False) -> str:
    """Strict JSON text of ``obj`` (see :func:`jsonable`; never ``NaN``/``Infinity`` tokens)."""
    return json.dumps(jsonable(obj), indent=indent, sort_keys=sort_keys, allow_nan=False)


def write_json(obj: Any, path: str | Path, *, indent: int | None = 2) -> Path:
    """Write ``obj`` as strict JSON (:func:`dumps_json`) to ``path``; returns the path."""
    p = Path(path)
    p.write_text(dumps_json(obj, indent=indent) + "\n")
    return p


def decode_nonfinite(obj: Any, *, null_as_nan: bool = False) -> Any:
    """Undo the encoding: ``"inf"``/``"-inf"`` (and ``"nan"``) -> floats; ``None`` -> NaN when
    ``null_as_nan``. Other strings and values are returned as they are."""
    if isinstance(obj, str):
        low = obj.strip().lower()
        if low in ("inf", "+inf", "infinity"):
            return math.inf
        if low in ("-inf", "-infinity"):
            return -math.inf
        if low == "nan":
            return math.nan
        return obj
    if obj is None:
        return math.nan if null_as_nan else None
    if isinstance(obj, dict):
        return {k: decode_nonfinite(v, null_as_nan=null_as_nan) for k, v in obj.items()}
    if isinstance(obj, list):
        return [decode_nonfinite(v, null_as_nan=null_as_nan) for v in obj]
    return obj


def loads_json(text: str, *, null_as_nan: bool = False) -> Any:
    """Parse JSON written by :func:`dumps_json` (also bare ``NaN``/``Infinity`` tokens of older
    files) and decode the non-finite numbers (:func:`decode_nonfinite`)."""
    return decode_nonfinite(json.loads(text, parse_constant=float), null_as_nan=null_as_nan)


def read_json(path: str | Path, *, null_as_nan: bool = False) -> Any:
    """:func:`loads_json` of a file."""
    return loads_json(Path(path).read_text(), null_as_nan=null_as_nan)


# --------------------------------------------------------------------------------------- TOML
def toml_key(k: Any) -> str:
    """A TOML key: bare when it can be, else quoted."""
    k = str(k)
    return k if _BARE_KEY.fullmatch(k) else _toml_string(k)


def _toml_string(s: str) -> str:
    out = s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\r", "\\r").replace("\t", "\\t")
    return f'"{out}"'


def toml_value(v: Any) -> str:
    """One TOML value: booleans, integers, floats (``repr``, so they read back exactly;
    ``nan``/``inf``/``-inf``), strings, lists, inline tables; numpy values as Python ones.
    ``None`` (TOML has no null) is written as ``nan``.

    Raises
    ------
    TypeError
        For a value TOML cannot hold.
    """
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if v is None:
        return "nan"
    if isinstance(v, (float, np.floating)):
        x = float(v)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x)
    if isinstance(v, (str, Path)):
        return _toml_string(str(v))
    if isinstance(v, np.ndarray):
        return toml_value(v.tolist())
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as a TOML value")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, Mapping) for x in v)


def _emit_table(lines: list[str], name: str, tab: Mapping[str, Any], units: Mapping[str, str] | None) -> None:
    simple = [(k, v) for k, v in tab.items() if not isinstance(v, Mapping) and not _is_table_array(v)]
    for k, v in simple:
        unit = (units or {}).get(f"{name}.{k}" if name else str(k))
        lines.append(f"{toml_key(k)} = {toml_value(v)}" + (f"  # {unit}" if unit else ""))
    for k, v in tab.items():
        sub = f"{name}.{toml_key(k)}" if name else toml_key(k)
        if isinstance(v, Mapping):
            lines += ["", f"[{sub}]"]
            _emit_table(lines, sub, v, units)
        elif _is_table_array(v):
            for item in v:
                lines += ["", f"[[{sub}]]"]
                _emit_table(lines, sub, item, units)


def dumps_toml(doc: Mapping[str, Any], *, header: str = "", units: Mapping[str, str] | None = None) -> str:
    """TOML text of a nested mapping: top-level scalars first, then ``[table]``s (nested to any
    depth as ``[a.b]``), lists of mappings as ``[[array]]`` tables.

    Parameters
    ----------
    doc : mapping
        ``{"key": value, "table": {"key": value, "sub": {...}}}``; a table that is ``None`` is
        left out.
    header : str, optional
        Comment lines at the top.
    units : mapping, optional
        ``"table.key" -> unit`` written as a trailing comment.
    """
    lines = [f"# {h}".rstrip() for h in header.splitlines()] if header else []
    _emit_table(lines, "", {k: v for k, v in doc.items() if v is not None}, units)
    return "\n".join(lines).lstrip("\n") + "\n"


def write_toml(doc: Mapping[str, Any], path: str | Path, *, header: str = "",
               units: Mapping[str, str] | None = None) -> Path:
    """Write :func:`dumps_toml` of ``doc`` to ``path``; returns the path."""
    p = Path(path)
    p.write_text(dumps_toml(doc, header=header, units=units))
    return p
