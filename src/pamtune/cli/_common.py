"""Helpers shared by CLI sub-commands: JSON output, common options."""
from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np


def add_json_flag(p: argparse.ArgumentParser) -> None:
    """Add the ``--json`` flag (machine-readable output on stdout)."""
    p.add_argument("--json", action="store_true", help="print results as one JSON object on stdout")


def _default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if hasattr(o, "to_dict"):
        return o.to_dict()
    return str(o)


def _clean(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None if math.isnan(o) else ("inf" if o > 0 else "-inf")
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def print_json(obj: Any) -> None:
    """Print ``obj`` as strict JSON (NaN -> null, inf -> "inf")."""
    text = json.dumps(obj, default=_default)
    print(json.dumps(_clean(json.loads(text, parse_constant=lambda c: float(c))), indent=2))
