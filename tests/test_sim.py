"""The batched simulator: backends agree, batches equal one-by-one, an independent ODE solution,
early termination, failure flags, equilibrium and clear errors."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pamtune
from pamtune.errors import ConfigError
from pamtune.models import geometry, muscle, valves
from pamtune.sim import simulate, simulate_batch, static_equilibrium

GAINS = dict(kp=np.array([778.2, 1690.7, 384.7, 3000.0, 50.0]), ki=np.array([33.0, 2.0, 264.3, 2000.0, 0.0]),
             kd=np.array([16.2, 14.4, 2.1, 0.0, 30.0]))


def test_numba_equals_reference_on_every_switch():
    # two configurations cover every switch (each distinct one costs a kernel compile)
    cases = [dict(inputs={"sensor.noise_std": 2e-4, "controller.derivative_filter_s": [0.0, 1e-3, 5e-3, 0.0, 2e-2],
                          "controller.setpoint_weight": [1.0, 0.5, 1.0, 0.2, 0.9]}),
             dict(method="rk4", params={"valve.law": "empirical", "controller.correction": "exp",
                                        "controller.rate_hz": 30.0, "sensor.delay_s": 0.066,
                                        "controller.derivative": "measurement", "controller.anti_windup": "none"})]
    for c in cases:
        c = dict(c)
        p = pamtune.load_params("thesis-table1", c.pop("params", None))
        a = simulate_batch(p, duration_s=0.12, record=25, **GAINS, **c)
        b = simulate_batch(p, duration_s=0.12, record=25, backend="reference", **GAINS, **c)
        np.testing.assert_allclose(a.data, b.data, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.trajectories, b.trajectories, rtol=1e-9, atol=1e-12)


def test_batch_equals_one_by_one_and_is_split_invariant():
    big = simulate_batch("thesis-table1", duration_s=0.5, kp=np.tile(GAINS["kp"], 30), ki=np.tile(GAINS["ki"], 30),
                         kd=np.tile(GAINS["kd"], 30))
    for i in range(5):
        one = simulate("thesis-table1", duration_s=0.5, kp=GAINS["kp"][i], ki=GAINS["ki"][i], kd=GAINS["kd"][i])
        assert one.metrics["iae"] == pytest.approx(big.iae[i], rel=1e-12)
        assert big.iae[i] == pytest.approx(big.iae[i + 5 * 17], rel=1e-12)   # same gains, other block
    # thread count and block width do not change the numbers
    t1 = simulate_batch("thesis-table1", duration_s=0.3, threads=1, **GAINS)
    t2 = simulate_batch("thesis-table1", duration_s=0.3, threads=2, **GAINS)
    np.testing.assert_array_equal(t1.data, t2.data)


def test_noise_stream_depends_on_seed_and_index_only():
    kw = dict(duration_s=0.3, inputs={"sensor.noise_std": 5e-4})
    a = simulate_batch("thesis-table1", kp=np.full(70, 800.0), ki=100.0, kd=16.0, seed=3, **kw)
    b = simulate_batch("thesis-table1", kp=np.full(3, 800.0), ki=100.0, kd=16.0, seed=3, **kw)
    c = simulate_batch("thesis-table1", kp=np.full(3, 800.0), ki=100.0, kd=16.0, seed=4, **kw)
    np.testing.assert_array_equal(a.data[:3], b.data)
    assert not np.allclose(b.iae, c.iae)
    assert len(set(np.round(a.iae, 12))) > 60   # instances get distinct streams


def test_per_instance_seeds():
    kw = dict(duration_s=0.3, inputs={"sensor.noise_std": 5e-4}, kp=np.full(4, 800.0), ki=100.0, kd=16.0)
    a = simulate_batch("thesis-table1", seeds=np.array([11, 12, 13, 14], dtype=np.uint64), **kw)
    b = simulate_batch("thesis-table1", seeds=np.array([13, 99, 11, 7], dtype=np.uint64), **kw)
    assert a.iae[0] == b.iae[2] and a.iae[2] == b.iae[0] and a.iae[1] != b.iae[1]
    with pytest.raises(ConfigError, match="seeds"):
        simulate_batch("thesis-table1", seeds=np.array([1, 2]), **kw)


def _independent_open_loop(p, t_end):
    """The fill phase (valve fully open, exhaust shut) written directly from the models, solved by
    scipy's Radau with tight tolerances."""
    Lt, n, l0 = p["muscle.thread_length_m"], p["muscle.turns"], p["muscle.initial_length_m"]
    R, T, patm = p["gas.gas_constant_j_per_kg_k"], p["gas.temperature_k"], p["gas.atmospheric_pressure_pa"]
    M, k, g = p["load.mass_kg"], p["load.spring_n_per_m"], p["load.gravity_m_per_s2"]
    psup = patm + p["supply.gauge_pressure_pa"]
    C, b, tau = p["valve.sonic_conductance_m3_per_s_pa"], p["valve.critical_pressure_ratio"], p["valve.switching_time_s"]
    c, kb, lr = p["muscle.damping_n_s_per_m"], p["muscle.braid_stiffness_n_per_m"], p["muscle.rest_length_m"]

    def rhs(t, s):
        z, zd, m, a = s
        l = l0 - z
        P = m * R * T / geometry.volume(l, Lt, n)
        Tm = muscle.pressure_tension(P - patm, l, Lt, n) + kb * max(l - lr, 0.0) + c * (-zd)
        return [zd, (Tm - k * z - M * g) / M, a * valves.iso6358_flow(psup, P, C, b, T), (1.0 - a) / tau]

    m0 = patm * geometry.volume(l0, Lt, n) / (R * T)
    ts = np.linspace(0, t_end, 61)
    sol = solve_ivp(rhs, (0, t_end), [0.0, 0.0, m0, 0.0], method="LSODA", rtol=1e-10, atol=[1e-12, 1e-10, 1e-14, 1e-12],
                    t_eval=ts)
    return sol.t, sol.y[0]


@pytest.mark.parametrize("method,dt,tol", [("rk4", 1e-5, 2e-3), ("euler", 1e-4, 2e-2)])
def test_fill_phase_matches_independent_ode_solution(method, dt, tol):
    # a set-point out of reach and a huge kp hold the fill valve open (duty 1) all the time
    p = pamtune.load_params("thesis-table1", {"scenario.setpoint": 0.2, "controller.kp": 1e6,
                                              "controller.ki": 0.0, "controller.kd": 0.0})
    t_ref, z_ref = _independent_open_loop(p, 0.15)
    r = simulate(p, duration_s=0.15, dt_s=dt, method=method, record=1)
    z = np.interp(t_ref, r.t, r.y)
    assert np.all(r.signals["u"][1:] == 1.0)
    assert z_ref[-1] > 0.01                       # the mass really moved
    err = np.max(np.abs(z - z_ref)) / np.max(np.abs(z_ref))
    assert err < tol


def test_step_size_convergence():
    """With the controller at a fixed 10 kHz, the plant converges as dt shrinks: RK4 at 1e-4 s is
    within 0.5 % of RK4 at 1e-5 s in IAE, and the thesis's Euler at 1e-4 s within 3 %, its error
    about halving with the step (first order). With the PWM starting in its off-phase: with the
    on-phase first (the default) the closed loop's limit cycle is chaotic and its IAE converges
    only in the mean (docs/simulator.md has the full study, benchmarks/bench_convergence.py)."""
    p = pamtune.load_params("thesis-table1", {"controller.rate_hz": 10000.0, "pwm.start_phase": "off"})
    kw = dict(kp=GAINS["kp"][:4], ki=GAINS["ki"][:4], kd=GAINS["kd"][:4], duration_s=1.0)
    ref = simulate_batch(p, method="rk4", dt_s=1e-5, **kw).iae
    rk = simulate_batch(p, method="rk4", dt_s=1e-4, **kw).iae
    e1 = simulate_batch(p, dt_s=1e-4, **kw).iae
    e2 = simulate_batch(p, dt_s=5e-5, **kw).iae
    np.testing.assert_allclose(rk, ref, rtol=5e-3)
    np.testing.assert_allclose(e1, ref, rtol=3e-2)
    err1, err2 = np.abs(e1 / ref - 1), np.abs(e2 / ref - 1)
    assert np.all(err2 < 0.75 * err1)


def test_early_stop_on_cross_and_cap():
    kw = dict(kp=np.array([778.2, 1.0]), ki=np.array([33.0, 0.0]), kd=np.array([16.2, 0.0]))
    s = simulate_batch("thesis-table1", stop_on_cross=True, **kw)
    assert s.status[0] == 1 and s.t_end[0] < 0.2        # crossed quickly and stopped
    assert s.status[1] == 0 and s.t_end[1] == pytest.approx(5.0, abs=1e-3)
    full = simulate_batch("thesis-table1", **kw)
    cap = 0.5 * full.iae[1]
    assert full.iae[0] < cap
    capped = simulate_batch("thesis-table1", objective="iae", cap=cap, **kw)
    assert capped.status[1] == 2 and cap < capped.cost[1] <= full.iae[1] and capped.t_end[1] < 5.0
    assert capped.cost[0] == pytest.approx(full.iae[0])
    with pytest.raises(ConfigError, match="cap"):
        simulate_batch("thesis-table1", objective="direct", cap=1.0, **kw)


def test_divergence_and_geometry_are_flagged_not_raised():
    # a step far too large for explicit Euler with the stiff braid
    r = simulate_batch("thesis-table1", dt_s=1e-2, duration_s=1.0, kp=np.array([800.0]), ki=100.0, kd=16.0)
    assert r.status[0] in (3, 4) and not r.ok[0]
    assert np.isinf(r.evaluate("iae")[0])
    good = simulate_batch("thesis-table1", duration_s=0.5, kp=np.array([800.0, 800.0]), ki=100.0,
                          kd=np.array([16.0, 16.0]), supply=np.array([6e5, 6e5]))
    assert np.all(good.ok)


def test_static_equilibrium_balances_forces():
    p = pamtune.load_params("thesis-table1")
    for gauge in (1e5, 2e5, 4e5):
        z = static_equilibrium(p, gauge)
        l = p["muscle.initial_length_m"] - z
        Tm = muscle.pressure_tension(gauge, l, p["muscle.thread_length_m"], p["muscle.turns"])
        assert Tm == pytest.approx(p["load.spring_n_per_m"] * z + p["load.mass_kg"] * p["load.gravity_m_per_s2"], rel=1e-8)
    assert static_equilibrium(p, 4e5) > static_equilibrium(p, 2e5) > 0


def test_closed_loop_settles_at_static_equilibrium_pressure():
    p = pamtune.load_params("thesis-table1")
    r = simulate(p, kp=800.0, ki=300.0, kd=16.0, duration_s=3.0)
    sp = p["scenario.setpoint"]
    assert r.metrics["final_y"] == pytest.approx(sp, abs=1e-3)
    # the mean pressure late in the run holds the mass at the set-point
    late = r.t > 2.0
    z_at_mean = static_equilibrium(p, float(np.mean(r.signals["pressure_gauge_pa"][late])))
    assert z_at_mean == pytest.approx(sp, abs=1.5e-3)


def test_arm_runs_in_degrees():
    r = simulate("thesis-arm", duration_s=1.0)
    assert r.params.measurement_unit == "deg"
    assert r.metrics["y0"] == pytest.approx(83.0, abs=0.1)
    assert r.status == "ok"


@pytest.mark.parametrize("kw,field", [
    (dict(kp=np.array([1.0, 2.0]), ki=np.array([1.0, 2.0, 3.0])), "ki"),
    (dict(inputs={"muscle.nope": 1.0}), "muscle.nope"),
    (dict(inputs={"muscle.damping_n_s_per_m": -1.0}), "muscle.damping_n_s_per_m"),
    (dict(backend="cuda"), "backend"),
    (dict(method="leapfrog"), "method"),
    (dict(objective="fastest"), "objective"),
])
def test_bad_inputs_name_the_field(kw, field):
    with pytest.raises(ConfigError) as e:
        simulate_batch("thesis-table1", duration_s=0.01, **{"kp": 800.0, **kw})
    assert field in str(e.value)


def test_bad_config_values_are_clear(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('base = "thesis-table1"\n[muscle]\nrest_length_m = 0.2\n')
    with pytest.raises(ConfigError) as e:
        pamtune.load_params(f)
    assert "rest_length_m" in str(e.value) and "bad.toml" in str(e.value)
    f.write_text('[valve]\nlaw = "magic"\n')
    with pytest.raises(ConfigError, match="iso6358"):
        pamtune.load_params(f)
    f.write_text('[supply]\ngauge_pressure_pa = "six bar"\n')
    with pytest.raises(ConfigError, match="gauge_pressure_pa"):
        pamtune.load_params(f)
    with pytest.raises(ConfigError, match="config"):
        pamtune.load_params(tmp_path / "missing.toml")
