"""Gain scheduling: table lookup by set-point and direction, the scheduled PID, tuning a table,
its files, the comparison against single gains and ``pamtune schedule``."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import pamtune
from pamtune.control.pid import PID
from pamtune.control.schedule import ScheduledGains, ScheduledPID, direction
from pamtune.errors import ConfigError, DataError
from pamtune.sweep.schedule import (compare_schedule, evaluate_steps, parse_bounds, step_pairs, tune_schedule,
                                    write_report, write_table)


@pytest.fixture(scope="module")
def p():
    return pamtune.load_params("thesis-table1").replace({"scenario.duration_s": 0.4})


# ---------------------------------------------------------------- lookup
def test_nearest_respects_direction():
    # a tiny up step (0.02 -> 0.021) and a big down step (0.03 -> 0.01)
    sg = ScheduledGains([0.02, 0.03], [0.021, 0.01], [[100, 1, 0.1], [900, 9, 0.9]], mode="nearest")
    assert direction(0.02, 0.021) == "up" and direction(0.03, 0.01) == "down" and direction(1, 1) == "hold"
    # (0.0205 -> 0.020) lies next to the up row in the (from, to) plane, but it is a down step
    assert sg.gains(0.0205, 0.020) == (900.0, 9.0, 0.9)
    assert sg.gains(0.0195, 0.0215) == (100.0, 1.0, 0.1)
    # no row of that direction: every row is a candidate
    only_up = ScheduledGains([0.01, 0.02], [0.02, 0.03], [[1, 2, 3], [4, 5, 6]])
    assert only_up.gains(0.03, 0.021) == (4.0, 5.0, 6.0)
    assert only_up.gains(0.02, 0.02) == (4.0, 5.0, 6.0)        # hold: the nearest row


def test_interpolate_is_linear_inside_and_nearest_outside():
    yf = np.array([0.0, 0.0, 0.02])
    yt = np.array([0.01, 0.03, 0.03])

    def lin(a, b):
        return np.array([1000 + 1e5 * a + 2e4 * b, 50 + 1e3 * a, 1 + 10 * b])
    G = np.array([lin(a, b) for a, b in zip(yf, yt)])
    down = [[0.03, 0.0, 7.0, 7.0, 7.0]]                          # a down row that must not take part
    sg = ScheduledGains(np.r_[yf, down[0][0]], np.r_[yt, down[0][1]], np.vstack([G, down[0][2:]]),
                        mode="interpolate")
    np.testing.assert_allclose(sg.gains(0.005, 0.02), lin(0.005, 0.02), rtol=1e-12)
    np.testing.assert_allclose(sg.gains(0.0, 0.01), G[0], rtol=1e-12)           # at a row: its gains
    # outside the up rows' hull: the nearest up row, whatever the mode of the table
    assert sg.gains(0.001, 0.005) == tuple(G[0])
    np.testing.assert_allclose(sg.gains(0.005, 0.022), lin(0.005, 0.022), rtol=1e-12)
    assert sg.gains(0.005, 0.022, mode="nearest") == tuple(G[1])
    assert sg.gains(0.02, 0.001) == (7.0, 7.0, 7.0)
    # two rows only (no triangle): inverse-distance weighting of the two
    two = ScheduledGains([0.01, 0.02], [0.02, 0.03], [[100, 0, 0], [300, 0, 0]], mode="interpolate")
    assert two.gains(0.015, 0.025)[0] == pytest.approx(200.0)
    assert 100.0 < two.gains(0.012, 0.022)[0] < 200.0
    many = sg.gains_many([0.005, 0.02], [0.02, 0.001])
    np.testing.assert_allclose(many, [lin(0.005, 0.02), [7, 7, 7]], rtol=1e-12)


def test_bad_tables_and_queries():
    with pytest.raises(DataError, match="same number"):
        ScheduledGains([0.0, 0.01], [0.01], [[1, 2, 3]])
    with pytest.raises(ConfigError) as e:
        ScheduledGains([0.0], [0.01], [[1, 2, 3]], mode="cubic")
    assert e.value.field == "mode" and "nearest" in e.value.allowed
    with pytest.raises(DataError, match="y_from"):
        ScheduledGains.from_rows([{"y_from": 0.0, "kp": 1, "ki": 1, "kd": 1}])
    with pytest.raises(ConfigError, match="two operating points"):
        step_pairs([0.01])
    with pytest.raises(ConfigError) as e:
        step_pairs([0.01, 0.02], "ring")
    assert e.value.field == "--pairs"
    with pytest.raises(ConfigError) as e:
        parse_bounds("kp=0:100,ki=5:1")
    assert e.value.field == "--bounds ki"
    assert step_pairs([0.02, 0.01, 0.03], "adjacent") == [(0.01, 0.02), (0.02, 0.03), (0.02, 0.01), (0.03, 0.02)]
    assert len(step_pairs([0.01, 0.02, 0.03])) == 6


def test_scheduled_pid_switches_at_setpoint_changes():
    sg = ScheduledGains([0.01, 0.03], [0.03, 0.01], [[500, 20, 1], [200, 5, 0.5]])
    spid = ScheduledPID(sg, u_lim=1.0)
    ref = PID(500, 20, 1, u_lim=1.0)
    dt = 1e-3
    for y in (0.010, 0.012, 0.015):                         # set-point 0.03 from y = 0.01: an up step
        assert spid.update(0.03, y, dt) == ref.update(0.03, y, dt)
    assert spid.gains == (500.0, 20.0, 1.0) and len(spid.switches) == 1
    u = spid.update(0.01, 0.028, dt)                        # new set-point below the output: down gains
    assert spid.gains == (200.0, 5.0, 0.5)
    assert spid.switches[-1] == (0.028, 0.01, (200.0, 5.0, 0.5))
    # the PID state (integral, previous error) is kept across the switch: same as a PID whose
    # gains were changed by hand at that moment
    ref.kp, ref.ki, ref.kd = 200.0, 5.0, 0.5
    assert u == ref.update(0.01, 0.028, dt) and spid.pid.integ == ref.integ
    spid.update(0.01, 0.027, dt)                            # same set-point: no new switch
    assert len(spid.switches) == 2
    spid.reset()
    spid.update(0.03, 0.01, dt)
    assert len(spid.switches) == 3 and spid.gains == (500.0, 20.0, 1.0)


# ---------------------------------------------------------------- tuning, files, report
@pytest.fixture(scope="module")
def tuned(p):
    return tune_schedule(p, [0.01, 0.02, 0.03], pairs="adjacent", optimizer="random", budget=16, batch=8,
                         bounds="kp=0:3000,ki=0:2000,kd=0:10", seed=3, progress=False)


def test_tune_schedule_rows_and_single(p, tuned):
    r = tuned
    assert r.steps == [(0.01, 0.02), (0.02, 0.03), (0.02, 0.01), (0.03, 0.02)]
    assert r.gains.shape == (4, 3) and (r.evaluations == 16).all()
    lo, hi = np.array(r.bounds).T
    assert np.all(r.gains >= lo) and np.all(r.gains <= hi)
    assert r.single_gains.shape == (3,)
    # each row's cost is its gains' objective on its own step; the single cost the mean over steps
    np.testing.assert_allclose(r.costs, evaluate_steps(p, r.steps, r.gains), rtol=1e-12)
    single = evaluate_steps(p, r.steps, np.repeat(r.single_gains[None], 4, axis=0))
    assert r.single_cost == pytest.approx(single.mean(), rel=1e-12)
    # same seed, same table
    r2 = tune_schedule(p, [0.01, 0.02, 0.03], pairs="adjacent", optimizer="random", budget=16, batch=8,
                       bounds="kp=0:3000,ki=0:2000,kd=0:10", seed=3, progress=False)
    np.testing.assert_array_equal(r2.gains, r.gains)


def test_table_files_and_comparison(p, tuned, tmp_path):
    files = write_table(tuned, tmp_path)
    for path in (files["csv"], files["toml"]):
        sg = ScheduledGains.from_table(path)
        np.testing.assert_array_equal(sg.gains_table, tuned.gains)
        np.testing.assert_array_equal(sg.y_to, [b for _, b in tuned.steps])
    assert ScheduledGains.from_table(tmp_path).meta["optimizer"] == "random"
    cmp = compare_schedule(p, tuned)
    pts = [0.01, 0.015, 0.02, 0.025, 0.03]
    assert cmp["eval_points"] == pts and cmp["n_steps"] == 20
    assert int(cmp["in_table"].sum()) == 4
    assert set(cmp["cost"]) == {"scheduled-nearest", "scheduled-interpolate", "single"}
    # the schedule's gains on a table step are the row's own gains; single gains everywhere
    k = [tuple(s) for s in cmp["steps"]].index((0.02, 0.01))
    np.testing.assert_array_equal(cmp["gains"]["scheduled-nearest"][k], tuned.gains[2])
    np.testing.assert_allclose(cmp["cost"]["single"],
                               evaluate_steps(p, [tuple(s) for s in cmp["steps"]],
                                              np.repeat(tuned.single_gains[None], 20, axis=0)), rtol=1e-12)
    s = cmp["summary"]["scheduled-nearest"]
    assert s["mean"] == pytest.approx(np.mean(cmp["cost"]["scheduled-nearest"]))
    assert s["wins_vs_single"] == int(np.sum(cmp["cost"]["scheduled-nearest"] < cmp["cost"]["single"]))
    rep = write_report(p, tuned, cmp, tmp_path)
    text = open(rep["report"]).read()
    assert "| scheduled-interpolate |" in text and "single" in text
    assert open(rep["evaluation"]).read().count("\n") == 21


def test_cli_schedule(tmp_path):
    out = tmp_path / "table"
    r = subprocess.run([sys.executable, "-m", "pamtune", "schedule", "thesis-table1", "--setpoints", "0.01,0.03",
                        "--optimizer", "random", "--budget", "8", "--batch", "8", "--duration", "0.3",
                        "--out", str(out), "--json"], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["rows"] == 2 and d["eval_steps"] == 6 and set(d["summary"]) == {"scheduled-nearest",
                                                                               "scheduled-interpolate", "single"}
    assert (out / "schedule.toml").is_file() and (out / "report.md").is_file() and (out / "report.png").is_file()
    assert [row["direction"] for row in d["table"]] == ["up", "down"]
    r = subprocess.run([sys.executable, "-m", "pamtune", "schedule", "thesis-table1", "--setpoints", "0.01",
                        "--out", str(tmp_path / "x"), "--json"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--setpoints" in json.loads(r.stdout)["error"]
