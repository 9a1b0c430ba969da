"""The profile keys of a parameter set's own ``[scenario]`` table.

A set's ``[scenario]`` table holds its step fields (``setpoint``, ``step_time_s``,
``duration_s``: per-instance fields of the schema) and may also hold the keys of a
:class:`pamtune.sim.scenario.Scenario` (``profile`` and its parameters, a replayed input)::

    [scenario]
    setpoint = 0.02
    profile = "staircase"
    levels = 4
    dwell_s = 0.4

The set loaders (:func:`pamtune.load_params`, :func:`pamtune.plants.load`) split them off with
:func:`split_scenario` into ``params.extra["scenario"]``; ``simulate``/``simulate_batch`` (and so
``tune``, ``sweep``) run that scenario when no ``scenario=`` is passed, and ``to_toml`` writes
them back into ``[scenario]``. ``table_csv`` / ``replay_csv`` name CSV files of ``(t, value)``
rows relative to the TOML file; they are read at load time.

This module sits in the ``params`` room (below ``sim``): it knows the key names and reads the
tables; :class:`~pamtune.sim.scenario.Scenario` checks the values when it is built.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError

#: Set-point profiles and replayed inputs (the one list; :mod:`pamtune.sim.scenario` uses it).
PROFILES = ("step", "staircase", "ramp", "sine", "table")
REPLAYS = ("none", "command", "input")
#: Keys of a ``[scenario]`` table that describe the profile and the replay (not schema fields).
PROFILE_KEYS = ("profile", "levels", "dwell_s", "ramp_s", "amplitude", "frequency_hz", "table", "hold",
                "replay", "replay_table", "table_csv", "replay_csv")
_CSV_KEYS = {"table_csv": "table", "replay_csv": "replay_table"}


def read_table_csv(path: str | Path, key: str) -> np.ndarray:
    """A CSV file of ``(t, value)`` rows (a header line allowed, ``#`` comments) as an ``(m, 2)`` array.

    Raises
    ------
    pamtune.errors.ConfigError
        Naming ``scenario.<key>`` when the file is missing or not two numeric columns.
    """
    f = Path(path)
    try:
        first = f.read_text().split("\n", 1)[0][:1]
        return np.loadtxt(f, delimiter=",", comments="#", ndmin=2, skiprows=0 if first in "0123456789-+." else 1)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"scenario.{key}", str(f), f"a CSV file of (t, value) rows ({exc})") from None


def resolve_csv(section: Mapping[str, Any], base_dir: str | Path | None) -> dict[str, Any]:
    """``section`` with ``table_csv`` / ``replay_csv`` replaced by the tables they name (paths
    relative to ``base_dir``)."""
    out = dict(section)
    for key, dst in _CSV_KEYS.items():
        if key in out:
            name = out.pop(key)
            if not isinstance(name, str):
                raise ConfigError(f"scenario.{key}", name, "the name of a CSV file of (t, value) rows")
            p = Path(name)
            if not p.is_absolute() and base_dir is not None:
                p = Path(base_dir) / p
            out[dst] = read_table_csv(p, key)
    return out


def split_scenario(section: Mapping[str, Any], source: str | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split a set's ``[scenario]`` table into its schema fields and its profile keys.

    Parameters
    ----------
    section : mapping
        The ``[scenario]`` table as read from TOML.
    source : str, optional
        The TOML file (CSV paths are relative to its folder; ``<name>`` for a shipped set).

    Returns
    -------
    (fields, profile) : tuple of dict
        ``fields`` for the schema (``setpoint``, ...), ``profile`` the Scenario keys with the CSV
        tables read (empty when the table has none).

    Raises
    ------
    pamtune.errors.ConfigError
        For an unknown ``profile`` or ``replay`` name.
    """
    fields = {k: v for k, v in section.items() if k not in PROFILE_KEYS}
    prof = {k: v for k, v in section.items() if k in PROFILE_KEYS}
    if "profile" in prof and prof["profile"] not in PROFILES:
        raise ConfigError("scenario.profile", prof["profile"], "one of " + ", ".join(PROFILES), source)
    if "replay" in prof and prof["replay"] not in REPLAYS:
        raise ConfigError("scenario.replay", prof["replay"], "one of " + ", ".join(REPLAYS), source)
    base = None
    if source and not source.startswith("<"):
        base = Path(source).parent
    return fields, resolve_csv(prof, base)


__all__ = ["PROFILES", "REPLAYS", "PROFILE_KEYS", "split_scenario", "resolve_csv", "read_table_csv"]
