"""Exceptions raised by pamtune.

Every user-facing error names the field (or argument), the offending value and what is allowed,
so that a bad config, data file or command-line argument can be fixed from the message alone.
"""
from __future__ import annotations

from typing import Any


class PamtuneError(Exception):
    """Base class of all errors pamtune raises on purpose."""


class ConfigError(PamtuneError, ValueError):
    """A configuration value (TOML field, keyword argument, CLI option) is invalid.

    Parameters
    ----------
    field : str
        Dotted name of the field, e.g. ``"valve.C_m3_per_s_pa"`` or ``"--bounds"``.
    value : Any
        The offending value.
    allowed : str
        Human-readable description of what is allowed, e.g. ``"a number in [0, 1]"``.
    source : str, optional
        Where the value came from (a file path), prefixed to the message.
    """

    def __init__(self, field: str, value: Any, allowed: str, source: str | None = None):
        self.field = field
        self.value = value
        self.allowed = allowed
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}field '{field}': got {value!r}; allowed: {allowed}")


class DataError(PamtuneError, ValueError):
    """A data file (CSV recording, force map) is malformed: missing columns, NaN, bad units."""


class SimulationError(PamtuneError, RuntimeError):
    """The simulator could not run the requested job (never raised for a diverging instance,
    which is flagged per instance instead)."""
