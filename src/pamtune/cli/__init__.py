"""The ``pamtune`` command line.

Each sub-command lives in its own module ``pamtune.cli.<name>`` that defines
``register(subparsers) -> None``; the parser it adds sets ``func=run`` where
``run(args) -> int``.  Modules import their heavy dependencies inside ``run`` so that
``pamtune --help`` stays fast.  Errors derived from :class:`pamtune.errors.PamtuneError`
are printed as one clear line (or a JSON object with ``--json``) and exit with status 2.

:func:`main` also closes three classes of defect for every sub-command at once: output paths
(options named like ``--out``, ``--csv``, ``--plot``; see :func:`pamtune.cli._common.output_kind`)
are checked before any work starts; a mistyped flag is reported with the sub-command's own usage;
output piped into a reader that closes early (``| head``) ends quietly (exit 141, as SIGPIPE).
Help texts are cleaned of RST markup by :class:`pamtune.cli._common.CleanHelpFormatter`.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import sys

from .. import __version__
from ..errors import PamtuneError

#: Sub-command modules, in the order ``--help`` lists them (each must exist: ``pamtune.cli.<name>``).
COMMANDS = [
    "simulate", "params", "demo", "tune", "learn", "benchmark", "sweep", "plot", "schedule",
    "fit", "design", "bench", "track", "validate",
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
        importlib.import_module(f"{__name__}.{name}").register(sub)
    from ._common import CleanHelpFormatter

    for p in _all_parsers(parser):
        p.formatter_class = CleanHelpFormatter
    return parser


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def _all_parsers(p: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """``p`` and every (nested) sub-parser below it."""
    out = [p]
    for sp in _subparsers(p).values():
        out += _all_parsers(sp)
    return out


def _chosen_parsers(parser: argparse.ArgumentParser, argv: list[str]) -> list[argparse.ArgumentParser]:
    """The chain of parsers the command line selects: top level, sub-command, sub-sub-command."""
    chain = [parser]
    for tok in argv:
        subs = _subparsers(chain[-1])
        if tok in subs:
            chain.append(subs[tok])
    return chain


def _quiet_broken_pipe() -> int:
    """The reader of stdout went away (``pamtune ... | head``): end quietly, as on SIGPIPE."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 141


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pamtune`` console script."""
    from ._common import check_output_args

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    chain = _chosen_parsers(parser, argv)
    try:
        args, extras = parser.parse_known_args(argv)
        if extras:  # report a mistyped flag with the usage of the sub-command it was given to
            chain[-1].error("unrecognized arguments: " + " ".join(extras))
        if not getattr(args, "func", None):
            parser.print_help()
            sys.stdout.flush()
            return 0
    except BrokenPipeError:
        return _quiet_broken_pipe()
    try:
        check_output_args(chain, args)  # before any work: nothing computed is lost
        rc = int(args.func(args) or 0)
        sys.stdout.flush()
        return rc
    except BrokenPipeError:
        return _quiet_broken_pipe()
    except PamtuneError as exc:
        if getattr(args, "json", False):
            print(json.dumps({"error": str(exc), "type": type(exc).__name__}))
        else:
            print(f"pamtune {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the environment failed (disk full, file vanished): one line, exit 1
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        msg = f"{exc.strerror or exc}{where}"
        if getattr(args, "json", False):
            print(json.dumps({"error": msg, "type": type(exc).__name__}))
        else:
            print(f"pamtune {args.command}: error: {msg}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"pamtune {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
