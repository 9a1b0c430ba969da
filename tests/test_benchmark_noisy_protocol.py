"""`pamtune benchmark noisy` as a new user meets it (issue 10 item 14): the default protocol is the
quick one (no Bayesian-optimisation peers), fast runs come first, and without a TTY the progress is
lines on stderr with the time left; the thesis's full protocol is behind --full."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from pamtune.cli.benchmark import FULL_SEEDS, QUICK_SEEDS, default_algorithms
from pamtune.optim.benchmark import SLOW_ALGORITHMS, RunClock, format_duration, plan_runs, run_benchmark

ROOT = Path(__file__).resolve().parents[1]


def test_default_protocol_leaves_out_the_slow_peers_and_full_keeps_them():
    quick, full = default_algorithms(False), default_algorithms(True)
    assert quick and not set(quick) & set(SLOW_ALGORITHMS)
    assert set(quick) < set(full) and "skopt" in full and "swoa" in quick
    assert QUICK_SEEDS < FULL_SEEDS == 20
    n_quick = len(plan_runs(quick, [100, 500], QUICK_SEEDS))
    n_full = len(plan_runs(full, [100, 500], FULL_SEEDS))
    assert n_quick < 0.7 * n_full


def test_fast_runs_first_small_budgets_first():
    """Before: the slow Bayesian-optimisation runs were scheduled first (minutes before the first
    progress step)."""
    tasks = plan_runs(["skopt", "swoa", "random"], [500, 100], 3)
    slow = [t[0] in SLOW_ALGORITHMS for t in tasks]
    assert slow == sorted(slow) and not slow[0] and slow[-1]
    fast = [t for t in tasks if t[0] not in SLOW_ALGORITHMS]
    assert [t[2] for t in fast] == sorted(t[2] for t in fast) and fast[0][2] == 100
    assert {t[3] for t in fast[:4]} == {0}                        # seed by seed within a budget


def test_run_clock_learns_from_finished_runs():
    tasks = [("swoa", "J1", 100, s) for s in range(4)] + [("swoa", "J1", 500, s) for s in range(4)]
    c = RunClock(tasks)
    prior = c.seconds_left()
    c.done("swoa", 100, 2.0)
    # 3 more at 100 evaluations (2 s each), 4 at 500 (scaled by the budget ratio: 10 s each)
    assert abs(c.seconds_left() - (3 * 2.0 + 4 * 10.0)) < 1e-9 and c.seconds_left() != prior
    assert RunClock(tasks, workers=2).seconds_left() == prior / 2
    assert format_duration(75) == "1 min 15 s" and format_duration(5400) == "1 h 30 min"


def test_log_lines_with_eta_without_a_tty():
    said: list[str] = []
    res = run_benchmark(["random", "swoa"], [20], 2, problems=("J1",), progress="log", log=said.append,
                        log_every_s=0.0)
    assert len(res["runs"]) == 4
    assert "4 runs to do" in said[1] and "estimated" in said[1]
    steps = [t for t in said if "/4 runs" in t]
    assert len(steps) == 4 and steps[-1].startswith("benchmark noisy: 4/4 runs (100 %)")
    assert all("left" in t and "elapsed" in t for t in steps)


def test_cli_without_tty_prints_progress_lines_and_help_states_durations(tmp_path):
    cmd = [sys.executable, "-m", "pamtune", "benchmark", "noisy", "--algorithms", "random,swoa", "--budgets",
           "20", "--seeds", "2", "--problems", "J1", "--json"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["config"]["protocol"] == "quick"
    assert "runs to do" in p.stderr and "4/4 runs (100 %)" in p.stderr and "left" in p.stderr  # before: nothing
    h = subprocess.run([sys.executable, "-m", "pamtune", "benchmark", "noisy", "--help"], capture_output=True,
                       text=True, timeout=120, cwd=ROOT).stdout
    assert "--full" in h and " min" in h and "hours" in h and "%%" not in h
