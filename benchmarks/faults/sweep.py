"""Issue-10 fault checks of the sweeps room (items 13, 14 and the sweep part of 17), run as a user
would: real ``pamtune`` processes, real Zarr stores damaged on disk, a real closed port."""
from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
GRID = "kp=0:1000:250,ki=0:600:300,kd=1"          # 5 x 3 points, chunks of (1, 3): 5 chunks


def _pamtune(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pamtune", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def _one_clean_line(r: subprocess.CompletedProcess) -> bool:
    lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("pamtune: compiling")]
    return "Traceback" not in r.stderr and len(lines) == 1


def _sweep(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return _pamtune("sweep", "thesis-table1", "--grid", GRID, "--duration", "0.3", "--chunk", "3",
                    "--metrics", "t98", "--out", str(out), "--json", *extra)


def _values(path: Path):
    import numpy as np

    from pamtune.sweep import open_map
    m = open_map(path)
    return np.concatenate([m.values.ravel(), m.status.ravel().astype(float), m.metrics["t98"].ravel()])


def check_13_damaged_chunks() -> tuple[bool, str]:
    """A chunk file deleted, one truncated and one with a flipped byte, all under done flags: the
    rerun must recompute exactly those (and say so), `plot` must refuse with one line naming the
    chunk and the repair, and `sweep --repair --out` must restore the exact array."""
    import numpy as np
    with tempfile.TemporaryDirectory(prefix="fault13-") as d:
        ref, out = Path(d) / "ref.zarr", Path(d) / "m.zarr"
        import pamtune
        from pamtune.sweep import SweepSettings, parse_grid, run_sweep
        params = pamtune.load_params("thesis-table1").replace({"scenario.duration_s": 0.3})
        run_sweep(params, SweepSettings(parse_grid(GRID), metrics=["t98"], chunk=3), str(ref), progress=False)
        want = _values(ref)
        problems = []
        for how in ("rerun", "repair"):
            shutil.rmtree(out, ignore_errors=True)
            shutil.copytree(ref, out)
            (out / "cost" / "c" / "3" / "0").unlink()
            f = out / "status" / "c" / "1" / "0"
            f.write_bytes(f.read_bytes()[:7])
            g = out / "metrics" / "t98" / "c" / "4" / "0"
            b = bytearray(g.read_bytes())
            b[-3] ^= 0x01
            g.write_bytes(bytes(b))
            if how == "rerun":
                p = _pamtune("plot", str(out), "--out", str(Path(d) / "m.png"))
                if p.returncode != 2 or not _one_clean_line(p) or "--repair" not in p.stderr \
                        or "(3, 0)" not in p.stderr:
                    problems.append(f"plot of a damaged store: rc {p.returncode}, stderr {p.stderr[-300:]!r}")
                r = _sweep(out)
            else:
                r = _pamtune("sweep", "--repair", "--out", str(out), "--json")
            if r.returncode != 0 or "Traceback" in r.stderr:
                problems.append(f"{how}: rc {r.returncode}, {r.stderr[-300:]!r}")
                continue
            s = json.loads(r.stdout)
            if s["chunks_computed"] != 3 or sorted(map(tuple, s["repaired"])) != [(1, 0), (3, 0), (4, 0)]:
                problems.append(f"{how}: computed {s['chunks_computed']} chunks, repaired {s['repaired']}")
            if "recomputing" not in r.stderr:
                problems.append(f"{how}: nothing said on stderr")
            got = _values(out)
            if not np.array_equal(got, want, equal_nan=True):
                problems.append(f"{how}: the repaired array differs from the intact one")
        return (not problems), ("; ".join(problems) or "deleted, truncated and altered chunks found, named, "
                                "recomputed (rerun and --repair); plot refuses with the repair command")


def check_14_benchmark_noisy_default() -> tuple[bool, str]:
    """The README's `pamtune benchmark noisy`: the default plan must be minutes (no Bayesian
    optimisation, which costs minutes per run), fast runs first, the full protocol behind --full
    with durations in --help, and progress lines with an ETA without a TTY."""
    from pamtune.cli.benchmark import default_algorithms
    from pamtune.optim.benchmark import SLOW_ALGORITHMS, RunClock, plan_runs
    problems = []
    quick = plan_runs(default_algorithms(False), [100, 500], 10)
    full = plan_runs(default_algorithms(True), [100, 500], 20)
    if any(t[0] in SLOW_ALGORITHMS for t in quick):
        problems.append("the default protocol runs Bayesian optimisation")
    est = RunClock(quick).seconds_left()
    if est > 20 * 60:
        problems.append(f"default protocol estimated at {est / 60:.0f} min")
    if full[0][0] in SLOW_ALGORITHMS:
        problems.append("--full starts with the slowest runs")
    h = _pamtune("benchmark", "noisy", "--help").stdout
    if "--full" not in h or "hours" not in h or " min" not in h:
        problems.append("--help states no durations / no --full")
    r = _pamtune("benchmark", "noisy", "--algorithms", "random,swoa", "--budgets", "20", "--seeds", "2",
                 "--problems", "J1", "--json")
    if r.returncode != 0 or "4/4 runs (100 %)" not in r.stderr or "left" not in r.stderr:
        problems.append(f"no progress lines without a TTY (rc {r.returncode}): {r.stderr[-200:]!r}")
    return (not problems), ("; ".join(problems) or f"default {len(quick)} runs (estimated "
                            f"{est / 60:.1f} min before calibration), --full {len(full)} runs; ETA lines on stderr")


def check_17_closed_scheduler_port() -> tuple[bool, str]:
    """`sweep --scheduler tcp://127.0.0.1:<closed>`: one clear line at once (was 20 s of silence and a
    traceback-free but late error), no store left behind."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with tempfile.TemporaryDirectory(prefix="fault17-") as d:
        out = Path(d) / "never.zarr"
        t0 = time.perf_counter()
        r = _pamtune("sweep", "thesis-table1", "--grid", "kp=0:1000:500,kd=1", "--out", str(out),
                     "--scheduler", f"tcp://127.0.0.1:{port}")
        wall = time.perf_counter() - t0
        ok = (r.returncode == 2 and _one_clean_line(r) and "connection refused" in r.stderr and not out.exists()
              and wall < 15)
        return ok, f"exit {r.returncode} after {wall:.1f} s (incl. start-up): {r.stderr.strip()[:160]}"


CHECKS = [
    ("13", "sweep store: deleted/corrupted chunks are found, recomputed, refused by plot", check_13_damaged_chunks),
    ("14", "benchmark noisy: minutes by default, fast first, ETA without a TTY, --full", check_14_benchmark_noisy_default),
    ("17", "sweep --scheduler to a closed port fails at once in one line", check_17_closed_scheduler_port),
]
