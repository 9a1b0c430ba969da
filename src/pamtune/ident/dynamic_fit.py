"""Hook of ``pamtune fit dynamic``: :mod:`pamtune.cli.fit` registers the sub-command through
:func:`register_cli` once this module exists. The library is :mod:`pamtune.ident.dynamic`."""
from __future__ import annotations

import argparse

from .dynamic import DynamicFit, fit_dynamic, load_recording, simulate_recording  # noqa: F401


def register_cli(sub: argparse._SubParsersAction) -> None:
    """Add ``dynamic`` to the ``pamtune fit`` sub-commands."""
    from ..cli.fit_dynamic import register

    register(sub)
