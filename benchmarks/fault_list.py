"""Run the whole fault list of issue 10 and report zero failures or what still fails.

Usage::

    .venv/bin/python benchmarks/fault_list.py [--only 6,7,13] [--json]

Each check lives in ``benchmarks/faults/<room>.py`` (see its package docstring); it reproduces one
item of the issue the way a user or an attacker would and says whether the fault is gone. The exit
code is the number of failed checks (0: nothing lost, nothing run twice, no traceback, no lock-out).
"""
from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _collect() -> list[tuple[str, str, str, object]]:
    sys.path.insert(0, str(HERE))
    import faults  # noqa: E402

    found = []
    for mod in sorted(m.name for m in pkgutil.iter_modules(faults.__path__)):
        module = importlib.import_module(f"faults.{mod}")
        for item, name, check in getattr(module, "CHECKS", []):
            found.append((mod, str(item), name, check))
    found.sort(key=lambda c: (int("".join(ch for ch in c[1] if ch.isdigit()) or 0), c[1], c[2]))
    return found


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default="", help="comma-separated item numbers to run (default: all)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = ap.parse_args(argv)
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    rows = []
    for room, item, name, check in _collect():
        if only and item not in only:
            continue
        t0 = time.perf_counter()
        try:
            ok, detail = check()
        except Exception as exc:  # a check that crashes is a failure, with its traceback kept
            ok, detail = False, f"check raised {type(exc).__name__}: {exc}\n{traceback.format_exc()}"
        rows.append({"item": item, "room": room, "name": name, "ok": bool(ok), "detail": str(detail),
                     "seconds": round(time.perf_counter() - t0, 2)})
        if not args.json:
            mark = "ok  " if ok else "FAIL"
            print(f"{mark} item {item:>3} [{room}] {name} ({rows[-1]['seconds']} s): {detail}", flush=True)
    failed = sum(not r["ok"] for r in rows)
    if args.json:
        print(json.dumps({"checks": rows, "failed": failed, "total": len(rows)}, indent=2))
    else:
        print(f"{len(rows) - failed} passed, {failed} failed")
    return min(failed, 125)


if __name__ == "__main__":
    sys.exit(main())
