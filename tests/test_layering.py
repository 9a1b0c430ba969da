"""No room imports another room's private names (``_x``); the room layering itself is the
import-linter contract in pyproject.toml (``lint-imports``, run by ``make test``)."""
from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "pamtune"


def _room(parts: tuple[str, ...]) -> str:
    return parts[0] if parts else ""


def test_no_private_names_imported_across_rooms():
    bad = []
    for f in SRC.rglob("*.py"):
        rel = f.relative_to(SRC).with_suffix("").parts
        pkg = rel[:-1] if rel[-1] != "__init__" else rel[:-1]
        here = _room(rel)
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if not isinstance(node, ast.ImportFrom):
                continue
            if node.level:
                base = pkg[:len(pkg) - (node.level - 1)] if node.level > 1 else pkg
                target = (*base, *(node.module.split(".") if node.module else ()))
            elif node.module and node.module.split(".")[0] == "pamtune":
                target = tuple(node.module.split(".")[1:])
            else:
                continue
            there = _room(target)
            if there == here or not there:
                continue
            for a in node.names:
                if a.name.startswith("_") and not a.name.startswith("__"):
                    bad.append(f"{f.relative_to(SRC)}:{node.lineno}: {'.'.join(target)}.{a.name}")
    assert not bad, "private names imported across rooms (make them public in the lower room):\n" + "\n".join(bad)
