"""Run every benchmark under benchmarks/ in turn (``make bench``), quick settings where a script has
them, and write each one's output to benchmarks/results/NAME.md."""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> int:
    out_dir = HERE / "results"
    out_dir.mkdir(exist_ok=True)
    failed = []
    for script in sorted(HERE.glob("bench_*.py")):
        help_text = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True).stdout
        args = ["--quick"] if "--quick" in help_text else []
        t0 = time.perf_counter()
        print(f"== {script.name} {' '.join(args)}", flush=True)
        p = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True)
        (out_dir / f"{script.stem}.md").write_text(p.stdout)
        print(p.stdout[-3000:])
        print(f"-- {script.name}: exit {p.returncode}, {time.perf_counter() - t0:.0f} s", flush=True)
        if p.returncode:
            failed.append(script.name)
            print(p.stderr[-2000:], file=sys.stderr)
    if failed:
        print("failed: " + ", ".join(failed), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
