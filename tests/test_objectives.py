"""Objectives: the direct penalisation of eq. 6.15-6.18 by hand, integral criteria against the
recorded trajectory, step_info against python-control, user objectives, clear errors."""
import numpy as np
import pytest

import pamtune
from pamtune import objectives as O
from pamtune.errors import ConfigError


def test_direct_penalty_categories_by_hand():
    ts, sp, y0 = 5.0, 0.02, 0.0
    # under 98 %: t_s + (sp - z(t_s))                                  eq 6.15
    assert O.direct_penalty(np.nan, 0.0, np.nan, 0.015, sp, y0, ts) == pytest.approx(5.0 + 0.005)
    # reached 98 %, no overshoot: the 0 -> 98 % rise time              eq 6.16
    assert O.direct_penalty(0.15, 0.0, np.nan, 0.0199, sp, y0, ts) == pytest.approx(0.15)
    # overshoot that comes back: t_s + 350 os + t_last                  eq 6.17
    assert O.direct_penalty(0.1, 0.002, 0.8, 0.0199, sp, y0, ts) == pytest.approx(5.0 + 350 * 0.002 + 0.8)
    # raise only (still beyond the set-point at t_s): t_s + 600 (z - sp)  eq 6.18
    assert O.direct_penalty(0.1, 0.003, 5.0, 0.022, sp, y0, ts) == pytest.approx(5.0 + 600 * 0.002)
    cats = O.direct_category(np.array([np.nan, 0.15, 0.1, 0.1]), np.array([0, 0, 0.002, 0.003]),
                             np.array([0.015, 0.0199, 0.0199, 0.022]), sp, y0)
    assert list(cats) == [O.DIRECT_UNDER, O.DIRECT_RISE, O.DIRECT_OVERSHOOT, O.DIRECT_RAISE_ONLY]
    # a downward step measures distances in the step's direction
    assert O.direct_penalty(np.nan, 0.0, np.nan, 0.025, 0.02, 0.03, ts) == pytest.approx(5.0 + 0.005)


def test_online_integrals_match_the_recorded_trajectory():
    r = pamtune.simulate("thesis-table1", kp=778.2, ki=33.0, kd=16.2, duration_s=1.0, record=1)
    t, y = r.t, r.y
    e = np.abs(r.metrics["setpoint"] - y)
    dt = t[1] - t[0]
    # the kernel integrates the error at the end of each step (right rectangle rule)
    assert r.metrics["iae"] == pytest.approx(np.sum(e) * dt, rel=1e-9)
    assert r.metrics["ise"] == pytest.approx(np.sum(e ** 2) * dt, rel=1e-9)
    assert r.metrics["itae"] == pytest.approx(np.sum(t * e) * dt, rel=1e-6)


@pytest.mark.parametrize("config,gains", [("thesis-table1", dict(kp=737.3, ki=371.0, kd=16.3)),
                                          ("thesis-table1", dict(kp=1690.7, ki=2.0, kd=14.4)),
                                          ("thesis-arm", {})])
def test_step_info_matches_python_control(config, gains):
    """python-control's definitions under its names (issue 10 item 19): overshoot against the
    steady-state value (the last sample), not the set-point; the same numbers as
    ``control.step_info`` on the deviation from the initial output (a step from rest at 0)."""
    ct = pytest.importorskip("control")
    r = pamtune.simulate(config, duration_s=2.0, record=1, **gains)
    ours = r.step_info()
    y0 = r.metrics["y0"]
    theirs = ct.step_info(r.y - y0, r.t - r.t[0], SettlingTimeThreshold=0.02, RiseTimeLimits=(0.1, 0.9))
    for k in ("RiseTime", "SettlingTime", "Overshoot", "Undershoot", "PeakTime"):
        assert ours[k] == pytest.approx(theirs[k], rel=1e-9, abs=1e-12), k
    for k in ("Peak", "SettlingMin", "SettlingMax", "SteadyStateValue"):
        assert ours[k] - y0 == pytest.approx(theirs[k], rel=1e-9, abs=1e-12), k
    assert ours["SteadyStateError"] == pytest.approx(r.metrics["setpoint"] - r.y[-1])
    if config == "thesis-table1" and gains["kp"] < 1000:
        # the trace: overshoot against the set-point would be larger than against the final value
        assert ours["Overshoot"] < r.metrics["overshoot_pct"]


def test_user_objectives_on_metrics_and_trajectories():
    b = pamtune.simulate_batch("thesis-table1", kp=np.array([400.0, 800.0, 2000.0]), ki=100.0, kd=16.0,
                               duration_s=1.0, objective=lambda m: m["iae"] + 0.01 * m["overshoot_pct"])
    np.testing.assert_allclose(b.cost, b.iae + 0.01 * b.overshoot_pct)

    def late_error(t, y, sp):
        return float(np.mean(np.abs(sp - y[t > 0.5])))

    obj = O.get(late_error, needs_trajectory=True)
    c = pamtune.simulate_batch("thesis-table1", kp=np.array([400.0, 800.0]), ki=100.0, kd=16.0,
                               duration_s=1.0, objective=obj)
    assert c.trajectories is not None and c.cost.shape == (2,) and np.all(c.cost >= 0)


def test_failed_instances_cost_inf_and_names_are_checked():
    b = pamtune.simulate_batch("thesis-table1", dt_s=1e-2, duration_s=1.0, kp=np.array([800.0]), ki=100.0, kd=16.0)
    for name in O.available():
        assert np.isinf(b.evaluate(name)[0]), name
    with pytest.raises(ConfigError, match="objective"):
        O.get("fastest")
    with pytest.raises(ConfigError, match="set-point"):
        O.step_info([0, 1], [1.0, 1.0], 1.0)
