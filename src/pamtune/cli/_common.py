"""Helpers shared by CLI sub-commands: JSON output, common options."""
from __future__ import annotations

import argparse
from typing import Any



def add_json_flag(p: argparse.ArgumentParser) -> None:
    """Add the ``--json`` flag (machine-readable output on stdout)."""
    p.add_argument("--json", action="store_true", help="print results as one JSON object on stdout")


def print_json(obj: Any) -> None:
    """Print ``obj`` as strict JSON (:func:`pamtune.io.dumps_json`: NaN -> null, inf -> "inf")."""
    from ..io import dumps_json

    print(dumps_json(obj))


# --------------------------------------------------------------------------- output paths
#: ``dest`` names of options that name a file or folder a command writes. :func:`output_actions`
#: finds them in every parser, so that a new ``--out``/``--csv``/``--plot`` option is checked by
#: :func:`pamtune.cli.main` before the command runs, without anyone remembering to.
OUTPUT_DESTS = frozenset({"out", "csv", "plot", "png", "log", "state_dir", "report", "save", "output"})


def add_output_argument(p: argparse.ArgumentParser, *flags: str, kind: str = "file", **kw: Any) -> argparse.Action:
    """Add an option that names an output path (``kind`` ``"file"`` or ``"dir"``).

    The path is checked up front by :func:`check_output_path` (via :func:`pamtune.cli.main`):
    a file's folder must exist, a folder's nearest existing ancestor must be a writable folder.
    """
    action = p.add_argument(*flags, **kw)
    action.output_kind = kind  # type: ignore[attr-defined]
    return action


def output_kind(action: argparse.Action) -> str | None:
    """``"file"``, ``"dir"`` or None (not an output path) for one argparse action.

    An explicit ``output_kind`` attribute (:func:`add_output_argument`) wins; otherwise an option
    whose ``dest`` is in :data:`OUTPUT_DESTS` and that takes a value is an output: a folder when
    its ``dest`` ends in ``_dir`` or its help speaks of a directory or folder, else a file
    (declare the kind with :func:`add_output_argument` where the help says neither).
    """
    kind = getattr(action, "output_kind", None)
    if kind:
        return kind
    if action.dest not in OUTPUT_DESTS or action.nargs == 0 or isinstance(action.default, bool):
        return None
    text = (action.help or "").lower()
    if action.dest.endswith("_dir") or any(w in text for w in ("director", "folder")):
        return "dir"
    return "file"


def check_output_path(path: Any, field: str, kind: str = "file") -> None:
    """Raise :class:`~pamtune.errors.ConfigError` unless ``path`` can be written.

    Parameters
    ----------
    path : str or path-like or None
        None passes (the option was not given).
    field : str
        The option or config field, named in the message (``--csv``).
    kind : {"file", "dir"}
        ``"file"``: its folder must exist and be writable, and the path must not be a folder.
        ``"dir"``: created with its parents if needed, so the nearest existing ancestor must be a
        writable folder, and the path itself must not be a file.
    """
    import os
    from pathlib import Path

    from ..errors import ConfigError

    if path is None or path == "" or str(path) == "-":
        return
    p = Path(os.path.expanduser(str(path)))
    if kind == "file":
        if p.is_dir():
            raise ConfigError(field, str(path), "a file path, not an existing folder")
        parent = p.parent if str(p.parent) else Path(".")
        if not parent.is_dir():
            why = "is a file" if parent.exists() else "does not exist"
            raise ConfigError(field, str(path), f"a file in an existing folder ({str(parent)!r} {why}; create it first)")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise ConfigError(field, str(path), f"a file in a writable folder ({str(parent)!r} is not writable)")
        if p.exists() and not os.access(p, os.W_OK):
            raise ConfigError(field, str(path), "a writable file (it exists and is read-only)")
        return
    if p.exists():
        if not p.is_dir():
            raise ConfigError(field, str(path), "a folder path (it exists and is a file)")
        if not os.access(p, os.W_OK | os.X_OK):
            raise ConfigError(field, str(path), "a writable folder")
        return
    anc = p.absolute().parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise ConfigError(field, str(path), f"a folder that can be created ({str(anc)!r} is a file)")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ConfigError(field, str(path), f"a folder that can be created ({str(anc)!r} is not writable)")


def output_actions(parser: argparse.ArgumentParser) -> list[tuple[argparse.Action, str]]:
    """The output-path actions of one parser (not its sub-parsers), with their kind."""
    out = []
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            continue
        kind = output_kind(a)
        if kind:
            out.append((a, kind))
    return out


def check_output_args(parsers: list[argparse.ArgumentParser], args: argparse.Namespace) -> None:
    """Check every output path given on the command line of the chosen (sub-)parsers."""
    for parser in parsers:
        for action, kind in output_actions(parser):
            value = getattr(args, action.dest, None)
            if isinstance(value, (list, tuple)):
                values = value
            else:
                values = [value]
            name = action.option_strings[-1] if action.option_strings else action.dest.upper()
            for v in values:
                if isinstance(v, str):
                    check_output_path(v, name, kind)


# --------------------------------------------------------------------------- help text
_RST_ROLE = None


def clean_rst(text: str) -> str:
    """Plain text from a numpydoc/RST fragment for ``--help``: no double backticks, roles
    (``:mod:`x``` -> ``x``), literal-block ``::`` markers or doubled ``%%``."""
    import re

    global _RST_ROLE
    if _RST_ROLE is None:
        _RST_ROLE = re.compile(r":(?:mod|func|class|meth|attr|data|obj|ref|doc|term):`~?([^`]+)`")
    text = _RST_ROLE.sub(r"\1", text)
    text = text.replace("``", "")
    text = re.sub(r"\s*::(\s*)$", r":\1", text, flags=re.M)  # "Example::" -> "Example:"
    text = re.sub(r"(\S)::(\s)", r"\1:\2", text)
    return text.replace("%%", "%")


class CleanHelpFormatter(argparse.HelpFormatter):
    """Help formatter that cleans RST (:func:`clean_rst`), re-wraps prose paragraphs and keeps
    indented blocks (examples) as written."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        import textwrap

        text = clean_rst(textwrap.dedent(text)).strip("\n")
        out = []
        for para in text.split("\n\n"):
            groups: list[tuple[bool, list[str]]] = []  # (literal?, lines)
            for ln in para.split("\n"):
                lit = ln.startswith((" ", "\t"))
                if groups and groups[-1][0] == lit:
                    groups[-1][1].append(ln)
                else:
                    groups.append((lit, [ln]))
            block = []
            for lit, lines in groups:
                if lit:  # an indented block (an example): as written
                    block.append("\n".join(indent + ln for ln in lines))
                else:
                    block.append(textwrap.fill(" ".join(ln.strip() for ln in lines), width,
                                               initial_indent=indent, subsequent_indent=indent))
            out.append("\n".join(block))
        return "\n\n".join(out)

    def _expand_help(self, action: argparse.Action) -> str:
        return clean_rst(super()._expand_help(action))


# --------------------------------------------------------------------------- configs
def load_config(config: Any, overrides: Any = None) -> Any:
    """The parameter set a command runs: a shipped set or config file of any plant
    (:func:`pamtune.plants.load`), or a fitted rig file (``pamtune fit dynamic ... --out
    FITTED.toml``: a TOML with a ``[recording]`` table), mapped onto its plant by
    :func:`pamtune.rigs.to_plant.load_rig_params`."""
    from ..rigs.rig import is_rig_file

    if is_rig_file(config):
        from ..rigs.to_plant import load_rig_params
        return load_rig_params(config, overrides)
    from ..plants import load
    return load(config, overrides)
