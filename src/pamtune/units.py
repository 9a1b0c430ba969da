"""Parsing of quantities with units for the CLI and configs (``"6bar"``, ``"200N"``, ``"25%"``).

Everything inside pamtune is SI: pascal, metre, newton, second, kilogram, radian.
"""
from __future__ import annotations

import re

from .errors import ConfigError

_FACTORS: dict[str, dict[str, float]] = {
    "pressure": {"pa": 1.0, "kpa": 1e3, "mpa": 1e6, "bar": 1e5, "mbar": 1e2, "psi": 6894.757293168},
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "force": {"n": 1.0, "kn": 1e3},
    "time": {"s": 1.0, "ms": 1e-3},
    "angle": {"rad": 1.0, "deg": 0.017453292519943295},
    "fraction": {"%": 1e-2, "": 1.0},
}

_NUM = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-zA-Z%]*)\s*$")


def parse_quantity(text: str | float | int, kind: str, field: str = "value") -> float:
    """Parse ``text`` as a quantity of ``kind`` and return it in SI units.

    Parameters
    ----------
    text : str or float
        E.g. ``"6bar"``, ``"0.3 m"``, ``"25%"``; a bare number is taken as already SI.
    kind : {"pressure", "length", "force", "time", "angle", "fraction"}
        The physical dimension expected.
    field : str
        Name used in the error message.

    Returns
    -------
    float
        The value in SI units (a fraction for ``"fraction"``).
    """
    if isinstance(text, (int, float)):
        return float(text)
    m = _NUM.match(str(text))
    units = _FACTORS[kind]
    if not m:
        raise ConfigError(field, text, f"a number with an optional {kind} unit ({', '.join(u or 'none' for u in units)})")
    value, unit = float(m.group(1)), m.group(2).lower()
    if unit not in units:
        raise ConfigError(field, text, f"a {kind} unit among {', '.join(u or 'none' for u in units)}")
    return value * units[unit]
