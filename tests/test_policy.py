"""The MLP policy (pamtune.control.policy): the compiled harness law (law="mlp") equals the numpy
policy driving the plant step by step from Python (the stepper), per-instance weights run as one
batch, the PID path is untouched, files round-trip, switch counting."""
from __future__ import annotations

import numpy as np
import pytest

import pamtune.plants as pl
from pamtune.control.policy import MLPSpec, Policy, load, policy_batch, spec_for
from pamtune.errors import ConfigError
from pamtune.sim.stepper import Stepper


def _policy(params, seed: int, scale: float = 0.5) -> Policy:
    """A policy near the set's PID with random hidden layers (so every weight acts)."""
    p = pl.load(params)
    spec = spec_for(p)
    w = spec.initial(float(p["controller.kp"]), float(p["controller.ki"]), float(p["controller.kd"]), seed=seed)
    a = spec.unflatten(w)
    rng = np.random.default_rng(seed + 100)
    a["w3"][:] = rng.normal(0, scale, a["w3"].shape)
    a["b2"][:] = rng.normal(0, scale, a["b2"].shape)
    return Policy(spec, w)


def python_closed_loop(st: Stepper, policies: list[Policy], duration_s: float, pressure: str | None):
    """Each lane's policy (numpy, PolicyController.update) on the stepper's measurement, from Python."""
    obs = st.reset()
    ctls = [pol.controller(derivative_filter_s=float(st.field("controller.derivative_filter_s")[i]))
            for i, pol in enumerate(policies)]
    Ts = st.control_period_s
    u = np.empty(st.n)
    for _ in range(int(round(duration_s / st.dt)) // st.ctrl_every):
        # before the first step the stepper reports no pressure (nan); the harness's plant output
        # then reads the actuation inputs at 0 (a regulator's pressure is 0 for the first sample)
        press = np.nan_to_num(obs[pressure]) if pressure else np.zeros(st.n)
        for i, c in enumerate(ctls):
            u[i] = c.update(obs["setpoint"][i], obs["y_measured"][i], Ts, press[i])
        obs = st.step(u)
    return st.metrics()


@pytest.mark.parametrize("name,duration,inputs", [
    ("regulator-dmsp10", 0.5, {"load.mass_kg": [2.0, 3.0, 4.0]}),
    ("thesis-table1", 0.06, {"load.mass_kg": [1.0, 1.2, 0.8]}),
])
def test_compiled_policy_equals_python_policy_on_the_stepper(name, duration, inputs):
    p = pl.load(name, {"controller.derivative_filter_s": 2e-3})
    pols = [_policy(p, s) for s in range(3)]
    st = Stepper(p, inputs=inputs, seed=3)
    from pamtune.control.policy import pressure_output
    m = python_closed_loop(st, pols, duration, pressure_output(pl.plant_of(p)))
    b = pl.simulate_batch(p, inputs=inputs, duration_s=duration, seed=3, objective="iae", policy=pols[0].spec,
                          policy_weights=np.stack([q.weights for q in pols]), count_switches=True)
    # numpy's matrix products and the compiled loops sum in another order (and fastmath): rounding
    # differences only; the PWM loop is discontinuous, so a tolerance of 1e-9 relative
    np.testing.assert_allclose(m["iae"], b.cost, rtol=1e-9)
    np.testing.assert_allclose(m["final_y"], b.metrics["final_y"], rtol=1e-9)
    # the lanes' policies differ, so per-instance weights act
    assert np.ptp(b.cost) > 1e-3 * b.cost.mean()
    # a population as one batch == each policy alone (no sensor noise: the seeds do not matter)
    one = pl.simulate_batch(p, inputs={k: v[1] for k, v in inputs.items()}, n=1, duration_s=duration,
                            objective="iae", policy=pols[1], count_switches=True)
    assert one.cost[0] == b.cost[1]


def test_policy_from_pid_gains_tracks_like_the_pid():
    p = pl.load("regulator-dmsp10")
    spec = spec_for(p)
    kp, ki, kd = (float(p[f"controller.{k}"]) for k in ("kp", "ki", "kd"))
    pol = Policy(spec, spec.initial(kp, ki, kd))
    a = pl.simulate_batch(p, n=1, duration_s=1.0, objective="iae")
    b = pl.simulate_batch(p, n=1, duration_s=1.0, objective="iae", policy=pol, count_switches=True)
    # u = u_lim tanh(PID / u_lim): the same loop up to the saturation's shape
    assert abs(b.cost[0] / a.cost[0] - 1) < 0.15


def test_valve_switch_count_equals_the_steppers_and_leaves_the_pid_unchanged():
    inputs = {"kp": [800.0, 400.0]}
    p = pl.load("thesis-table1")
    st = Stepper(p, inputs=inputs, seed=0)
    obs = st.reset()
    b = pl.simulate_batch(p, inputs=inputs, duration_s=0.2, objective="iae", count_switches=True, record=1)
    U = b.signal("u")   # the harness's commands, replayed open loop on the stepper
    for k in range(U.shape[1]):
        obs = st.step(U[:, k])
    assert np.all(b.metrics["switches"] > 10)
    np.testing.assert_array_equal(b.metrics["switches"], obs["valve_switches"])
    # the PID law with switch counting compiles other code, with identical metrics
    a = pl.simulate_batch(p, inputs=inputs, duration_s=0.2, objective="iae", record=1)
    np.testing.assert_array_equal(b.data[:, :a.data.shape[1]], a.data)
    assert a.data.shape[1] + 1 == b.data.shape[1] and "switches_per_s" in b.metrics


def test_reversal_count_of_a_regulator_command():
    p = pl.load("regulator-dmsp10", {"sensor.noise_std": 2e-4})
    spec = spec_for(p)
    w0 = np.zeros(spec.n_weights)
    spec.unflatten(w0)["b3"][:] = 0.4                    # a constant command: no reversal
    w1 = spec.initial(*(float(p[f"controller.{k}"]) for k in ("kp", "ki", "kd")))
    b = pl.simulate_batch(p, n=2, duration_s=0.5, objective="iae", count_switches=True, record=1, policy=spec,
                          policy_weights=np.stack([w0, w1]))
    u = b.signal("u")
    assert b.metrics["switches"][0] == 0
    # the rule in plain Python on the recorded commands (reversals by more than 2 % of the limit)
    from pamtune.sim.harness import command_reversals
    for i in range(2):
        assert b.metrics["switches"][i] == command_reversals(u[i], 0.02)
    assert b.metrics["switches"][1] > 5


def test_file_round_trip_and_checks(tmp_path):
    pol = _policy("antagonistic-pair", 1)
    assert pol.spec.n_in == 4          # no pressure feature on the pair
    path = pol.save(tmp_path / "p.npz")
    q = load(path)
    np.testing.assert_array_equal(q.weights, pol.weights)
    assert q.spec == pol.spec
    x = np.array([0.3, -0.2, 0.1, 1.0])
    # the numpy forward == the compiled function's Python form
    from pamtune.control.policy import mlp_forward
    assert abs(pol.forward(x) - mlp_forward(pol.weights, 0, *x, 0.0, 4, 8, 8, pol.spec.u_lim, np.empty(8))) < 1e-14
    assert Policy.from_message(pol.to_message()).spec == pol.spec
    with pytest.raises(ConfigError, match="policy_weights"):
        policy_batch(pol.spec, np.zeros((2, 3)), None, 2)
    with pytest.raises(ConfigError, match="policy_index"):
        policy_batch(pol, None, np.array([0, 1]), 2)
    with pytest.raises(ConfigError, match="n_in"):
        pl.simulate_batch("regulator-dmsp10", n=1, policy=Policy(MLPSpec(n_in=4), np.zeros(MLPSpec().n_weights)))
    (tmp_path / "bad.npz").write_text("x")
    with pytest.raises(ConfigError, match="policy file"):
        load(tmp_path / "bad.npz")
