"""The ``pamtune`` command line.

Each sub-command lives in its own module ``pamtune.cli.<name>`` that defines
``register(subparsers) -> None``; the parser it adds sets ``func=run`` where
``run(args) -> int``.  Modules import their heavy dependencies inside ``run`` so that
``pamtune --help`` stays fast.  Errors derived from :class:`pamtune.errors.PamtuneError`
are printed as one clear line (or a JSON object with ``--json``) and exit with status 2.
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys

from .. import __version__
from ..errors import PamtuneError

#: Sub-command modules, in the order ``--help`` lists them. A module that is absent is skipped.
COMMANDS = [
    "simulate", "params", "demo", "tune", "benchmark", "sweep", "plot", "schedule",
    "fit", "design", "bench", "track",
]


def build_parser() -> argparse.ArgumentParser:
    """Build the full argument parser with every available sub-command."""
    parser = argparse.ArgumentParser(
        prog="pamtune",
        description="Design, simulate, sense and tune pneumatic-artificial-muscle systems.",
    )
    parser.add_argument("--version", action="version", version=f"pamtune {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:  # a command not built yet
            if exc.name == f"{__name__}.{name}":
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pamtune`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except PamtuneError as exc:
        if getattr(args, "json", False):
            print(json.dumps({"error": str(exc), "type": type(exc).__name__}))
        else:
            print(f"pamtune {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pamtune {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
