"""The batched stepper (pamtune.sim.stepper): a PID driven from Python reproduces the compiled
simulator, batch == one-by-one, and lane states copy exactly."""
from __future__ import annotations

import numpy as np
import pytest

import pamtune.plants as pl
from pamtune.control.pid import derivative_filter_coefficient, pid_update_r
from pamtune.errors import ConfigError
from pamtune.sim.stepper import Stepper


def pid_closed_loop(st: Stepper, duration_s: float) -> dict[str, np.ndarray]:
    """The harness's PID (pamtune.control.pid.pid_update_r, the same arguments) on the stepper's
    measured output, one control period per step, from Python."""
    p = st.params
    obs = st.reset()
    n = st.n
    kp, ki, kd = (st.field(k) for k in ("kp", "ki", "kd"))
    ulim, b, tf = (st.field(k) for k in ("controller.output_limit", "controller.setpoint_weight",
                                         "controller.derivative_filter_s"))
    aw = p["controller.anti_windup"] == "clamp"
    dm = p["controller.derivative"] == "measurement"
    corr = {"none": 0, "exp": 1}[p["controller.correction"]]
    Ts = st.sample_s
    e_prev, y_prev, integ, d_prev = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    u = np.empty(n)
    for k in range(int(round(duration_s / st.dt)) // st.steps_per_period):
        y, sp = obs["y_measured"], obs["setpoint"]
        for i in range(n):
            e = sp[i] - y[i]
            u[i], integ[i], d_prev[i] = pid_update_r(e, b[i] * sp[i] - y[i], y[i], e_prev[i], y_prev[i], integ[i],
                                                     d_prev[i], Ts, 1.0 / Ts, derivative_filter_coefficient(tf[i], Ts),
                                                     kp[i], ki[i], kd[i], ulim[i], aw, dm, k == 0, corr)
            e_prev[i], y_prev[i] = e, y[i]
        obs = st.step(u)
    return st.metrics()


def test_regulator_pid_from_python_equals_the_simulator_with_noise_delay_and_quantisation():
    p = pl.load("regulator-dmsp10", {"sensor.noise_std": 2e-4, "sensor.delay_s": 0.003,
                                     "sensor.quantisation": 1e-5})
    inputs = {"load.mass_kg": [2.0, 3.0, 4.0], "kp": [2.3, 4.0, 1.0]}
    st = Stepper(p, inputs=inputs, seed=7)
    m = pid_closed_loop(st, 0.6)
    b = pl.simulate_batch(p, inputs=inputs, duration_s=0.6, seed=7, objective="iae")
    # same operations in the same order: equal to rounding (measured 2.4e-15)
    np.testing.assert_allclose(m["iae"], b.cost, rtol=1e-12)
    np.testing.assert_allclose(m["final_y"], b.metrics["final_y"], rtol=1e-12)
    np.testing.assert_array_equal(np.isnan(m["t98"]), np.isnan(b.t98))
    np.testing.assert_allclose(m["t98"], b.t98, rtol=0, atol=1e-12, equal_nan=True)
    assert np.all(m["valve_switches"] == 0)            # a proportional regulator has no valve to switch
    # the noise acts (else the test would not check the sensor path)
    b0 = pl.simulate_batch(p.replace({"sensor.noise_std": 0.0}), inputs=inputs, duration_s=0.6, objective="iae")
    assert np.all(np.abs(b0.cost / b.cost - 1) > 1e-6)


def test_pam_valves_pid_from_python_equals_the_simulator():
    inputs = {"kp": [800.0, 400.0, 100.0], "load.mass_kg": [1.0, 1.2, 0.8]}
    st = Stepper("thesis-table1", inputs=inputs)
    m = pid_closed_loop(st, 0.3)
    b = pl.simulate_batch("thesis-table1", inputs=inputs, duration_s=0.3, objective="iae")
    # 4.8e-10 measured on kp 800 (3e-14 on the others; with pwm.start_phase = "off" 5.6e-15 on all,
    # not run here: one more compile of each): the default on-phase PWM limit cycle near the
    # set-point amplifies rounding differences between two compilations of the same arithmetic
    # (docs/simulator.md: a 1e-12 set-point change moves the 5 s IAE by up to 2.4 %)
    np.testing.assert_allclose(m["iae"], b.cost, rtol=1e-8)
    np.testing.assert_allclose(m["max_pressure_pa"], b.metrics["max_pressure_pa"], rtol=1e-8)
    np.testing.assert_allclose(m["t98"], b.t98, rtol=0, atol=1e-12)
    assert np.all(m["valve_switches"] > 0)


def test_batch_equals_one_by_one_and_states_copy_exactly():
    inputs = {"load.mass_kg": [2.0, 3.5, 5.0], "regulator.up_dead_time_s": [0.02, 0.044, 0.07]}
    rng = np.random.default_rng(3)
    U = rng.uniform(-0.2, 1.0, size=(40, 3))
    st = Stepper("regulator-dmsp10", inputs=inputs)
    S = st.advance(U)
    for i in range(3):
        one = Stepper("regulator-dmsp10", inputs={k: v[i] for k, v in inputs.items()}, n=1,
                      seeds=st.seeds[i:i + 1])
        rows = []
        for k in range(40):
            o = one.step(U[k, i])
            rows.append([o[s][0] for s in one.signals])
        np.testing.assert_array_equal(np.array(rows), S[:, i, :])
    # copy lane 1 after 20 periods into 4 lanes of another stepper: the same future, exactly
    st.reset()
    st.advance(U[:20])
    state = st.get_state().take([1, 1, 1, 1])
    other = Stepper("regulator-dmsp10", n=4)
    other.advance(np.zeros((7, 4)))       # another ring position: the state is position-free
    other.set_state(state)
    rest = st.advance(U[20:])
    cloned = other.advance(np.repeat(U[20:, 1:2], 4, axis=1))
    for k in range(4):
        np.testing.assert_array_equal(cloned[:, k, :], rest[:, 1, :])
    assert st.signals.index("pressure_gauge_pa") > 0


def test_reset_of_one_lane_and_set_field():
    st = Stepper("regulator-dmsp10", n=2)
    first = st.advance(np.full((30, 2), 0.5))
    st.set_field("setpoint", 0.03, lanes=[1])
    assert st.field("setpoint").tolist() == [0.02, 0.03]
    again = st.advance(np.full((30, 2), 0.5))
    # lane 1 restarted (its clock and trajectory from 0), lane 0 went on
    assert again[0, 1, st.signals.index("t")] == pytest.approx(st.control_period_s)
    np.testing.assert_array_equal(again[:, 1, st.signals.index("y")], first[:, 1, st.signals.index("y")])
    assert again[0, 0, 0] > first[-1, 0, 0]
    assert again[-1, 1, st.signals.index("setpoint")] == 0.03
    with pytest.raises(ConfigError):
        st.step(np.zeros(3))
    with pytest.raises(ConfigError):
        Stepper("regulator-dmsp10", n=2, control_period_s=1.5e-4)


def held_table(U: np.ndarray, period_s: float, sample_s: float) -> np.ndarray:
    """A (t, u) table that holds ``U[k]`` over period k when read (linearly) at controller samples."""
    rows = []
    for k, u in enumerate(U):
        rows += [(k * period_s, u), ((k + 1) * period_s - 0.25 * sample_s, u)]
    return np.array(rows)


@pytest.mark.parametrize("name, period", [("regulator-dmsp10", 0.01), ("thesis-table1", 0.002)])
def test_a_long_control_period_equals_the_harness_replaying_the_held_command(name, period):
    """Dead times stay counted in the set's controller samples (44/96 ms for the regulator, not
    rounded to the 10 ms period) and the sensor samples at each: the harness replaying the held
    command table gives the same run."""
    from pamtune.sim.scenario import Scenario

    st = Stepper(name, n=1, control_period_s=period)
    rng = np.random.default_rng(1)
    U = rng.uniform(-0.3, 1.0, 30)
    S = st.advance(U[:, None])
    dur = 30 * period
    b = pl.simulate_batch(name, n=1, duration_s=dur, objective="iae", record=1,
                          scenario=Scenario.replay_command(held_table(U, period, st.sample_s)))
    np.testing.assert_allclose(st.metrics()["iae"], b.cost, rtol=1e-12)
    y = b.signal("y")[0]
    np.testing.assert_allclose(st.signal(S, "y")[:, 0], y[st.steps_per_period - 1::st.steps_per_period], rtol=1e-12,
                               atol=1e-15)
