"""``pamtune tune`` as a real process: SIGKILL mid-study and resume; CLI errors.

The kill test runs the installed console script in a subprocess writing a real SQLite store,
kills it with SIGKILL once some evaluations are committed, reruns the same command and checks in
the SQLite file that every evaluation index 0..budget-1 is stored exactly once, that the resumed
run evaluated only what was missing, and that the stored history equals the one of an
uninterrupted run with the same settings.
"""
from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pytest
from _procs import sigkill_when

optuna.logging.set_verbosity(optuna.logging.WARNING)

PAMTUNE = [sys.executable, "-m", "pamtune"]
BUDGET = 120
ARGS = ["thesis-table1", "--objective", "iae", "--optimizer", "swoa", "--budget", str(BUDGET),
        "--batch", "1", "--duration", "0.3", "--seed", "3", "--jitter", "0.05",
        "--bounds", "kp=0:5000,ki=0:4000,kd=0:20", "--study-name", "kill", "--no-progress"]


def _cli_ok() -> bool:
    r = subprocess.run(PAMTUNE + ["tune", "--help"], capture_output=True, text=True)
    return r.returncode == 0


def _count(db: Path) -> int:
    """Finished trials in the SQLite file (raw SQL, no Optuna), 0 before the schema exists."""
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            return int(con.execute("SELECT COUNT(*) FROM trials WHERE state IN "
                                   "('COMPLETE', 'FAIL')").fetchone()[0])
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def _stored(db: Path) -> list[optuna.trial.FrozenTrial]:
    st = optuna.load_study(study_name="kill", storage=f"sqlite:///{db}")
    return [t for t in st.get_trials(deepcopy=False) if "pamtune" in t.user_attrs]


@pytest.fixture(scope="module")
def cli_available():
    if not _cli_ok():
        pytest.fail("python -m pamtune tune --help failed")


def test_sigkill_mid_study_then_resume_loses_and_repeats_nothing(tmp_path, cli_available):
    db = tmp_path / "runs.db"
    cmd = PAMTUNE + ["tune", *ARGS, "--study", str(db), "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    sigkill_when(proc, lambda: _count(db) >= 20, "pamtune tune (20 evaluations)", poll_s=0.05)
    at_kill = _stored(db)
    n_kill = len(at_kill)
    assert 20 <= n_kill < BUDGET, "killed mid-study"
    evals_kill = sorted(t.user_attrs["pamtune"]["eval"] for t in at_kill)
    assert evals_kill == list(range(n_kill)), "the store holds a prefix of the study"
    ids_kill = {t.user_attrs["pamtune"]["trial_id"] for t in at_kill}

    # the same command again resumes
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert out["replayed"] == n_kill
    assert out["evaluated_this_run"] == BUDGET - n_kill, "only the missing evaluations are run"
    assert out["evaluations"] == BUDGET

    trials = _stored(db)
    evals = [t.user_attrs["pamtune"]["eval"] for t in trials]
    ids = [t.user_attrs["pamtune"]["trial_id"] for t in trials]
    assert len(trials) == BUDGET and sorted(evals) == list(range(BUDGET)), "nothing lost or repeated"
    assert len(set(ids)) == BUDGET
    assert ids_kill <= set(ids), "the evaluations finished before the kill are kept"
    # each finished trial of the first run is still stored unchanged
    before = {t.user_attrs["pamtune"]["eval"]: (t.params, t.value) for t in at_kill}
    now = {t.user_attrs["pamtune"]["eval"]: (t.params, t.value) for t in trials}
    assert all(now[e] == before[e] for e in before)

    # and the whole history equals an uninterrupted run with the same settings
    order = sorted(trials, key=lambda t: t.user_attrs["pamtune"]["eval"])
    X = np.array([[t.params[k] for k in ("kp", "ki", "kd")] for t in order])
    y = np.array([t.value if t.value is not None else np.inf for t in order])
    ref_db = tmp_path / "ref.db"
    r2 = subprocess.run(PAMTUNE + ["tune", *ARGS, "--study", str(ref_db), "--json"],
                        capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r2.returncode == 0, r2.stderr[-2000:]
    st = optuna.load_study(study_name="kill", storage=f"sqlite:///{ref_db}")
    rt = sorted((t for t in st.get_trials(deepcopy=False) if "pamtune" in t.user_attrs),
                key=lambda t: t.user_attrs["pamtune"]["eval"])
    Xr = np.array([[t.params[k] for k in ("kp", "ki", "kd")] for t in rt])
    yr = np.array([t.value if t.value is not None else np.inf for t in rt])
    assert np.array_equal(X, Xr) and np.array_equal(y, yr)
    assert out["recommended"] == json.loads(r2.stdout)["recommended"]


@pytest.mark.parametrize("extra, field", [
    (["--bounds", "kp=5:1,ki=0:1,kd=0:1"], "--bounds.kp"),
    (["--bounds", "kp=0:5,ki"], "--bounds"),
    (["--budget", "0"], "--budget"),
    (["--budget", "ten"], "--budget"),
    (["--objective", "nope"], "--objective"),
    (["--optimizer", "nope"], "--optimizer"),
    (["--optimizer", "swoa", "--option", "no_such=1"], "option swoa.no_such"),
    (["--jitter", "2"], "--jitter"),
])
def test_cli_errors_name_field_value_and_allowed(extra, field, cli_available):
    r = subprocess.run(PAMTUNE + ["tune", "thesis-table1", "--budget", "4", *extra, "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (r.stdout, r.stderr)
    err = json.loads(r.stdout or r.stderr)
    text = json.dumps(err)
    assert field in text, text
    assert "allowed" in text, text
