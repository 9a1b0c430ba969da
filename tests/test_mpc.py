"""pamtune.control.mpc: MPPI on the batched stepper reaches the set-point, and its IAE is the
simulator's (the harness replaying the commands MPPI chose gives the same run)."""
from __future__ import annotations

import numpy as np
import pytest

import pamtune.plants as pl
from pamtune.control.mpc import MPPI, run_mpc
from pamtune.errors import ConfigError
from pamtune.sim.scenario import Scenario


def test_mppi_reaches_the_setpoint_and_its_iae_is_the_simulators():
    r = run_mpc("regulator-dmsp10", duration_s=0.6, samples=32, horizon_s=0.3, control_period_s=0.01, sigma=0.3,
                seed=0)
    sp = pl.load("regulator-dmsp10")["scenario.setpoint"]
    assert r.t.size == 60 and r.control_period_s == pytest.approx(0.01)
    assert abs(r.metrics["final_y"] - sp) < 0.05 * sp          # 0.02 m reached within 5 % (0.3 % measured)
    assert np.all((r.u >= 0.0) & (r.u <= 1.0))                  # the regulator's acting range
    # the harness replaying the held commands: the same IAE (independent of the stepper's metrics code)
    rows = []
    for k, u in enumerate(r.u):
        rows += [(k * 0.01, u), ((k + 1) * 0.01 - 2.5e-4, u)]
    b = pl.simulate_batch("regulator-dmsp10", n=1, duration_s=0.6, objective="iae",
                          scenario=Scenario.replay_command(np.array(rows)))
    assert r.metrics["iae"] == pytest.approx(float(b.cost[0]), rel=1e-12)
    assert r.metrics["overshoot_pct"] == pytest.approx(float(b.overshoot_pct[0]), rel=1e-9, abs=1e-12)
    # and it is a controller: far below holding the start command (0, no motion: IAE = sp x T)
    assert r.metrics["iae"] < 0.5 * sp * 0.6
    assert r.instance_steps_per_step == 32 * 30 * 100 and r.step_ms > 0


def test_mppi_rejects_what_it_cannot_use():
    ctl = MPPI("regulator-dmsp10", samples=8, horizon_s=0.05, control_period_s=0.01)
    with pytest.raises(ConfigError):
        ctl.act(np.zeros(3))
    with pytest.raises(ConfigError):
        MPPI("regulator-dmsp10", samples=2)
    with pytest.raises(ConfigError):
        MPPI("regulator-dmsp10", control_period_s=0.0105)
