"""The compiled plant harness (pamtune.sim.harness, pamtune.plants): the Table 1 plant equals the
classic kernel's reference backend, batches equal one-by-one runs for every per-instance field of
every shipped plant, the lane loops vectorise, and the regulator plant matches independent solutions."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pamtune
from pamtune import plants as pl
from pamtune.errors import ConfigError
from pamtune.models import regulator as reg
from pamtune.models.loads import acceleration, muscle_length
from pamtune.models.muscle import tension
from pamtune.sim import harness as H

GAINS = dict(kp=np.array([778.2, 1690.7, 384.7, 3000.0, 50.0]), ki=np.array([33.0, 2.0, 264.3, 2000.0, 0.0]),
             kd=np.array([16.2, 14.4, 2.1, 0.0, 30.0]))


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    both_nan = np.isnan(a) & np.isnan(b)
    same_inf = np.isinf(a) & (a == b)
    r = np.abs(a - b) / np.maximum(np.abs(b), 1e-12)
    return np.where(both_nan | same_inf, 0.0, r)


def test_table1_on_the_harness_equals_the_classic_reference_backend():
    # noise, quantisation and the PID every step; the thesis's arm (degrees, 30 Hz camera, delay)
    # and RK4 with every other switch (empirical valve law, exp correction, 1 kHz controller with a
    # dead time, derivative on the measurement, no anti-windup)
    switches = {"valve.law": "empirical", "controller.correction": "exp", "controller.rate_hz": 1000.0,
                "sensor.delay_s": 0.003, "controller.derivative": "measurement", "controller.anti_windup": "none"}
    cases = [("thesis-table1", GAINS, dict(inputs={"sensor.noise_std": 2e-4, "sensor.quantisation": 1e-5}), None),
             ("thesis-arm", {k: v * 3e-6 for k, v in GAINS.items()}, {}, None),
             ("thesis-table1", GAINS, dict(method="rk4"), switches)]
    for name, gains, kw, over in cases:
        p = pamtune.load_params(name, over)
        a = pl.simulate_batch(p, duration_s=0.12, record=25, **gains, **kw)
        b = pamtune.simulate_batch(p, duration_s=0.12, record=25, backend="reference", **gains, **kw)
        assert np.max(_rel(a.data, b.data)) < 1e-9, name
        assert np.array_equal(a.status, b.status)
        # every recorded signal matches the classic trajectories (end-of-step values)
        scale = 1.0 if name == "thesis-table1" else 180.0 / math.pi
        pairs = {"t": "t", "setpoint": "setpoint", "y_measured": "y_measured", "y": "y", "u": "u",
                 "a_fill": "fill_valve", "a_exh": "exhaust_valve", "pressure_gauge_pa": "pressure_gauge_pa",
                 "tension_n": "tension_n"}
        for mine, classic in pairs.items():
            np.testing.assert_allclose(a.signal(mine), b.signal(classic), rtol=1e-9, atol=1e-9, err_msg=mine)
        np.testing.assert_allclose(a.signal("qd") * scale, b.signal("y_dot"), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("plant_name", ["pam-valves", "regulator-muscle", "hysteretic-muscle", "antagonistic-pair"])
def test_batch_equals_one_by_one_for_every_per_instance_field(plant_name):
    if plant_name not in pl.available():
        pytest.skip(f"{plant_name} not shipped")
    plant = pl.get(plant_name)
    sets = {v: k for k, v in pl.available_sets().items()}
    params = pl.load(sets.get(plant_name, "thesis-table1") if plant_name != "pam-valves" else "thesis-table1")
    dur = 0.03
    checked = 0
    for f in plant.lane_fields:
        base = float(params[f.key])
        lo = f.lo if f.lo is not None else -1e9
        hi = f.hi if f.hi is not None else 1e9
        cand = [base * 0.97, base * 1.03] if base != 0.0 else [0.1 * min(hi, 1.0), 0.2 * min(hi, 1.0)]
        vals = np.clip(np.array(cand + [base]), lo, hi)
        if f.key == "sensor.noise_std":
            vals = np.array([0.0, 1e-4, 2e-4])
        if f.key == "sensor.quantisation":
            vals = np.array([0.0, 1e-6, 2e-6])
        try:
            batch = pl.simulate_batch(params, duration_s=dur, inputs={f.key: vals}, seed=7)
        except ConfigError as exc:   # a field of the other load type of pam-valves (arm vs mass-spring)
            assert "load" in str(exc), exc
            checked += 1
            continue
        for i, v in enumerate(vals):
            one = pl.simulate_batch(params, duration_s=dur, inputs={f.key: np.array([v])},
                                    seeds=np.array([pamtune.sim._instance_seeds(7, 3)[i]]))
            assert np.max(_rel(one.data[0], batch.data[i])) == 0.0, (plant_name, f.key, v)
        checked += 1
    assert checked == len(plant.lane_fields) > 5


def test_main_loop_vectorises_on_avx2():
    flags = open("/proc/cpuinfo").read() if __import__("os").path.exists("/proc/cpuinfo") else ""
    if " avx2" not in flags:
        pytest.skip("no AVX2 on this CPU")
    pl.simulate_batch("thesis-table1", duration_s=0.01)
    c = next(c for c in H._COMPILED.values() if c.key[0] == id(pl.get("pam-valves")) and c.key[2] == "euler")
    rep = H.vector_report(c)
    # packed double arithmetic on 256/512-bit registers: the lane loops run 4 (8) lanes per instruction
    assert rep["packed_ymm"] + rep["packed_zmm"] >= 150, rep
    assert rep["vdivpd"] + rep["vsqrtpd"] >= 5, rep   # the plant loop's divisions and square roots are packed
    # no "new value or the old one" store became a masked store (vmaskmovpd: slow on AMD CPUs)
    assert rep["vmaskmov"] == 0, rep


def test_regulator_dead_time_and_lag_follow_the_closed_form():
    # a saturated command from t = 0: the pressure is the regulator's closed-form step response
    p = pl.load("regulator-dmsp10")
    r = pl.simulate(p, kp=1e5, ki=0.0, kd=0.0, setpoint=0.1, duration_s=0.3, record=10)   # unreachable
    t, pr, u = r.signals["t"], r.signals["reg_p"], r.signals["u"]
    keep = t <= 0.2
    assert np.all(u[keep] == 1.0)
    target = reg.regulator_setpoint(10.0, p["regulator.dead_band_v"], p["regulator.gain_pa_per_v"],
                                    p["regulator.p_max_pa"])
    ref = target * reg.regulator_step_response(t[keep], p["regulator.up_dead_time_s"], p["regulator.up_tau_fast_s"],
                                               p["regulator.up_tau_slow_s"], p["regulator.up_weight_fast"])
    assert np.max(np.abs(pr[keep] - ref)) < 2e-3 * target
    assert np.all(pr[t < p["regulator.up_dead_time_s"] - 1e-9] == 0.0)   # nothing before the dead time


def test_regulator_plant_matches_an_independent_ode_solution():
    """Closed loop with a PI controller (every step, no dead time) against scipy's LSODA on the same
    continuous-time system built from the model functions: IAE within 0.1 %."""
    p = pl.load("regulator-dmsp10", {"regulator.up_dead_time_s": 0.0, "regulator.down_dead_time_s": 0.0,
                                     "regulator.up_weight_fast": 1.0, "regulator.down_weight_fast": 1.0,
                                     "controller.rate_hz": 0.0, "controller.kd": 0.0})
    kp, ki, T_end = 3.0, 40.0, 1.5
    r = pl.simulate(p, kp=kp, ki=ki, kd=0.0, duration_s=T_end, dt_s=1e-5, method="euler", record=100)
    assert r.status == "ok" and np.max(np.abs(r.signals["u"])) < 1.0   # never saturated: no anti-windup
    g = {k.replace(".", "_"): p[k] for k in p}
    W = g["load_mass_kg"] * g["load_gravity_m_per_s2"]
    from pamtune.plants.regulator import equilibrium_length
    l0 = float(equilibrium_length(g["initial_pressure_pa"], W, g["muscle_thread_length_m"], g["muscle_turns"],
                                  g["muscle_rest_length_m"], g["muscle_braid_stiffness_n_per_m"]))
    sp = g["scenario_setpoint"]

    def f(t, s):
        q, qd, xf, xs, I, iae = s
        e = sp - q
        u = kp * e + ki * I
        c = min(max(u, 0.0), 1.0)
        target = float(reg.regulator_setpoint(10.0 * c, g["regulator_dead_band_v"], g["regulator_gain_pa_per_v"],
                                              g["regulator_p_max_pa"]))
        pr = xf   # single exponential per branch (weights 1): the output is the fast state
        up = target >= pr
        tf = g["regulator_up_tau_fast_s"] if up else g["regulator_down_tau_fast_s"]
        ts = g["regulator_up_tau_slow_s"] if up else g["regulator_down_tau_slow_s"]
        l = muscle_length(q, l0, 1.0, 0.0)
        Tn = tension(pr, l, -qd, g["muscle_thread_length_m"], g["muscle_turns"], g["muscle_rest_length_m"],
                     g["muscle_braid_stiffness_n_per_m"], g["muscle_damping_n_s_per_m"])
        qdd = acceleration(Tn, q, qd, g["load_mass_kg"], 1.0, 0.0, 0.0, g["load_damping_n_s_per_m"], W)
        return [qd, qdd, (target - xf) / tf, (target - xs) / ts, e, abs(e)]

    sol = solve_ivp(f, (0.0, T_end), [0, 0, 0, 0, 0, 0], method="LSODA", rtol=1e-9, atol=1e-12, max_step=2e-4)
    iae_ref = sol.y[5, -1]
    assert r.metrics["iae"] == pytest.approx(iae_ref, rel=1e-3)
    assert r.metrics["final_y"] == pytest.approx(sol.y[0, -1], rel=1e-3)


def test_errors_name_the_field():
    with pytest.raises(ConfigError, match="regulator.up_dead_time_s"):
        pl.simulate_batch("regulator-dmsp10", inputs={"regulator.up_dead_time_s": np.array([0.01, -1.0])})
    with pytest.raises(ConfigError, match="muscle.model|per-instance field"):
        pl.simulate_batch("regulator-dmsp10", nonsense=np.ones(3))


def test_tune_a_plant_through_the_study():
    res = pl.tune("regulator-dmsp10", objective="iae", optimizer="random", budget=16, batch=16,
                  bounds={"kp": (0.0, 10.0), "ki": (0.0, 200.0)}, duration_s=0.5)
    rec = res.recommended
    assert set(rec) >= {"kp", "ki"} and 0.0 <= rec["kp"] <= 10.0


def test_hysteretic_plant_applies_the_prandtl_ishlinskii_operator():
    """The effective pressure the muscle sees is the PI operator (numpy, pamtune.models.hysteresis)
    of the regulator's pressure sequence, and the stroke shows a loop: higher on the way down."""
    from pamtune.models import hysteresis as hy
    p = pl.load("hysteretic-dmsp10")
    # up then down: the set-point steps at t = 0 and the controller overshoots and comes back
    r = pl.simulate(p, duration_s=1.0, record=1)
    pm, pe = r.signals["pressure_gauge_pa"], r.signals["pressure_effective_pa"]
    radii, w = hy.pi_radii(p["hysteresis.radius_pa"], p["hysteresis.spread"], 4)
    ref, _ = hy.pi_operator(np.concatenate([[p["initial.pressure_pa"]], pm]), radii, w)
    np.testing.assert_allclose(pe, ref[1:], rtol=1e-12, atol=1e-6)
    assert np.max(np.abs(pe - pm)) > 0.5 * p["hysteresis.radius_pa"]   # the operator acts
    nohyst = pl.simulate(p.replace({"hysteresis.radius_pa": 0.0}), duration_s=1.0)
    assert nohyst.metrics["iae"] != r.metrics["iae"]


def test_antagonistic_pair_is_symmetric_and_cocontraction_stiffens():
    p = pl.load("antagonistic-pair")
    still = pl.simulate(p, kp=0.0, ki=0.0, kd=0.0, duration_s=0.3)
    assert still.metrics["final_y"] == 0.0 and still.status == "ok"   # c0 alone does not move the joint
    up = pl.simulate(p, setpoint=10.0)
    down = pl.simulate(p, setpoint=-10.0)
    assert up.status == down.status == "ok"
    assert 5.0 < up.metrics["final_y"] < 15.0 and -15.0 < down.metrics["final_y"] < -5.0
    # higher co-contraction: stiffer joint, so the same differential command moves it less
    b = pl.simulate_batch(p, kp=np.array([0.02, 0.02]), ki=0.0, kd=0.0, duration_s=1.0,
                          inputs={"pair.cocontraction": np.array([0.3, 0.6])})
    assert abs(b.final_y[1]) < abs(b.final_y[0])


def test_antagonistic_pair_matches_an_independent_ode_solution():
    """PI on the angle, no dead times, single-exponential regulators: the two-muscle joint against
    LSODA on the same continuous system built from the model functions, within 0.1 %."""
    from pamtune.plants.regulator import equilibrium_length
    p = pl.load("antagonistic-pair", {"regulator.up_dead_time_s": 0.0, "regulator.down_dead_time_s": 0.0,
                                      "regulator.up_weight_fast": 1.0, "regulator.down_weight_fast": 1.0,
                                      "controller.rate_hz": 0.0})
    kp, ki, T_end = 0.01, 0.05, 1.0
    r = pl.simulate(p, kp=kp, ki=ki, kd=0.0, duration_s=T_end, dt_s=1e-5, record=100)
    assert r.status == "ok" and np.max(np.abs(r.signals["u"])) < 1.0
    g = {k.replace(".", "_"): p[k] for k in p}
    c0 = g["pair_cocontraction"]
    setp = lambda c: float(reg.regulator_setpoint(10.0 * min(max(c, 0.0), 1.0), g["regulator_dead_band_v"],
                                                  g["regulator_gain_pa_per_v"], g["regulator_p_max_pa"]))
    p0 = setp(c0)
    L, n, lr, kb, cm = (g["muscle_thread_length_m"], g["muscle_turns"], g["muscle_rest_length_m"],
                        g["muscle_braid_stiffness_n_per_m"], g["muscle_damping_n_s_per_m"])
    l0 = float(equilibrium_length(p0, g["pair_pretension_n"], L, n, lr, kb))
    rad = g["joint_pulley_radius_m"]
    sp = g["scenario_setpoint"]

    def lag(x, target):
        up = target >= x
        return (target - x) / (g["regulator_up_tau_fast_s"] if up else g["regulator_down_tau_fast_s"])

    def f(t, s):
        th, om, x1, x2, I, iae = s
        e = sp - th * 180.0 / np.pi
        u = kp * e + ki * I
        l1, l2 = muscle_length(th, l0, rad, 0.0), muscle_length(th, l0, -rad, 0.0)
        T1 = tension(x1, l1, -rad * om, L, n, lr, kb, cm)
        T2 = tension(x2, l2, rad * om, L, n, lr, kb, cm)
        acc = acceleration(T1 - T2, th, om, g["joint_inertia_kg_m2"], rad, g["joint_spring_n_m_per_rad"], 0.0,
                           g["joint_damping_n_m_s_per_rad"], 0.0)
        return [om, acc, lag(x1, setp(c0 + u)), lag(x2, setp(c0 - u)), e, abs(e)]

    sol = solve_ivp(f, (0.0, T_end), [0, 0, p0, p0, 0, 0], method="LSODA", rtol=1e-9, atol=1e-10, max_step=2e-4)
    assert r.metrics["iae"] == pytest.approx(sol.y[5, -1], rel=1e-3)
    assert r.metrics["final_y"] == pytest.approx(sol.y[0, -1] * 180.0 / np.pi, rel=1e-3)


def test_harness_backend_of_the_classic_api():
    a = pamtune.simulate_batch("thesis-table1", duration_s=0.1, record=20, backend="harness", **GAINS)
    b = pamtune.simulate_batch("thesis-table1", duration_s=0.1, record=20, backend="numba", **GAINS)
    # the last instance (kp 50, ki 0, kd 30: duties near 0, PWM phases shorter than a step) is
    # ill-conditioned: a 1e-14 relative change of kp moves its final_y by 1.9e-9, and the two
    # compiled codes round differently since the per-instance constants are precomputed (issue 12):
    # 1.4e-8 there (its trajectory up to 1e-6 at PWM toggles); the classic kernel equals the
    # reference backend to 1e-15 on all five
    well = slice(0, 4)
    assert np.max(_rel(a.data[well], b.data[well])) < 1e-9
    assert np.max(_rel(a.data, b.data)) < 1e-7
    np.testing.assert_allclose(a.trajectories[well], b.trajectories[well], rtol=1e-9, atol=1e-9)


def test_cache_key_covers_the_plant_sources_and_the_configuration(tmp_path):
    f = tmp_path / "plant.py"
    f.write_text("def rhs(x):\n    return -x,\n")
    d1 = H._library_digest([f])
    f.write_text("def rhs(x):\n    return -2.0 * x,\n")
    assert H._library_digest([f]) != d1                        # an edited plant is never served stale code
    assert H._library_digest([]) == H._library_digest([])
    # each configuration is its own generated file, named by its digest
    pl.simulate_batch("thesis-table1", duration_s=0.001)
    pl.simulate_batch("thesis-table1", duration_s=0.001, method="rk4")
    mine = [c for c in H._COMPILED.values() if c.key[0] == id(pl.get("pam-valves"))]
    assert len({c.path for c in mine}) == len(mine) >= 2
    assert all(c.path.exists() and c.path.parent == H.cache_dir() for c in mine)


def test_plant_config_file_with_a_base_set(tmp_path):
    f = tmp_path / "rig.toml"
    f.write_text('base = "hysteretic-dmsp10"\n[load]\nmass_kg = 20.0\n[regulator]\nup_dead_time_s = 0.03\n')
    p = pl.load(f)
    assert p.plant is pl.get("hysteretic-muscle") and p.name == "rig"
    assert p["load.mass_kg"] == 20.0 and p["regulator.up_dead_time_s"] == 0.03
    assert p["regulator.down_dead_time_s"] == pl.load("hysteretic-dmsp10")["regulator.down_dead_time_s"]
    assert "description" in p.extra["meta"]
    f.write_text('base = "thesis-table1"\nplant = "regulator-muscle"\n')
    with pytest.raises(ConfigError, match="base"):
        pl.load(f)
    f.write_text('plant = "regulator-muscle"\n[regulator]\nno_such = 1.0\n')
    with pytest.raises(ConfigError, match="regulator.no_such"):
        pl.load(f)


@pytest.mark.parametrize("name", ["regulator", "hysteresis", "antagonistic_pair"])
def test_example_configs_of_the_plants(name):
    from pathlib import Path
    cfg = Path(__file__).resolve().parents[1] / "examples" / name / "config.toml"
    p = pl.load(cfg)
    r = pl.simulate(p, duration_s=0.5)
    assert r.status == "ok" and r.metrics["iae"] > 0 and len(r.signals["t"]) > 10
