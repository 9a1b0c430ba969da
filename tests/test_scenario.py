"""The shared Scenario (pamtune.sim.scenario) on the harness, and the prescribed-pressure plant.

Each non-step profile and each force model is one harness compile (15-45 s on a cold cache).
"""
import numpy as np
import pytest

import pamtune
import pamtune.plants as pl
from pamtune.sim.kernel import OUT_FIELDS
from pamtune.sim.scenario import Scenario

KP = np.array([1.0, 3.0])
DUR = 0.4


def _col(b, name):
    return b.data[:, OUT_FIELDS.index(name)]


def test_plain_step_scenario_is_todays_step_bit_for_bit():
    a = pamtune.simulate_batch("thesis-table1", kp=KP, duration_s=DUR)
    b = pamtune.simulate_batch("thesis-table1", kp=KP, duration_s=DUR, scenario=Scenario.step())
    np.testing.assert_array_equal(a.data, b.data)
    sp = float(a.params["scenario.setpoint"]) * 0.9
    c = pamtune.simulate_batch("thesis-table1", kp=KP, setpoint=sp, duration_s=DUR)
    d = pamtune.simulate_batch("thesis-table1", kp=KP, scenario=Scenario.step(setpoint=sp, duration_s=DUR))
    np.testing.assert_array_equal(c.data, d.data)


def test_step_generates_the_same_source_as_before():
    """A plain step compiles to the code without scenario support (no extra arguments)."""
    from pamtune.sim import harness as H

    plant = pl.get("pam-valves")
    sw = {k: 0 for k in H._switch_idents(plant)}
    g0 = H._Gen(plant, 32, "euler", sw, True, False, 0)
    g1 = H._Gen(plant, 32, "euler", sw, True, False, 0, ("ramp", "none"))
    for g in (g0, g1):
        g.col = {n: j for j, n in enumerate(g.params)}
        for j, nm in enumerate([f"init_{s}" for s in (*plant.states, *plant.memory)]):
            g.col[nm] = len(g.params) + j
    s0, s1 = g0.source(), g1.source()
    assert "def run(P, opts, dt, seeds, out, rec):" in s0 and "prof" not in s0 and "sp_tab" not in s0
    assert "sp = spf if t >= tst else y0" in s0
    assert "prof_iramp" in s1


@pytest.mark.parametrize("scn", [Scenario.ramp(ramp_s=0.1, step_time_s=0.05),
                                 Scenario.staircase(levels=3, dwell_s=0.08),
                                 Scenario.sine(amplitude=0.003, frequency_hz=5.0),
                                 Scenario.from_table([[0.0, 0.0], [0.1, 0.01], [0.3, 0.02], [0.35, 0.015]])],
                         ids=lambda s: s.profile)
def test_profiles_setpoint_iae_and_step_metrics(scn):
    b = pamtune.simulate_batch("thesis-table1", kp=KP, duration_s=DUR, scenario=scn, record=1, objective="iae")
    assert np.all(b.status == 0)
    t, sp, y = b.signal("t"), b.signal("setpoint"), b.signal("y")
    spf, ts = float(b.params["scenario.setpoint"]), float(b.params["scenario.step_time_s"])
    if scn.step_time_s is not None:
        ts = scn.step_time_s
    y0 = _col(b, "y0")[:, None]
    np.testing.assert_allclose(sp, scn.setpoint_at(t, spf, ts, y0), rtol=0, atol=1e-12)
    # IAE over the whole run: the sum of |sp(t_k) - y(t_k+1)| dt (the harness's accounting)
    dt = float(b.params["simulation.dt_s"])
    iae = np.sum(np.abs(scn.setpoint_at(t - dt, spf, ts, y0) - y), axis=1) * dt
    np.testing.assert_allclose(b.cost, iae, rtol=1e-9)
    # step metrics are defined for steps only
    for m in ("t98", "overshoot", "t10", "t90", "t_settle", "t_last_over"):
        assert np.all(np.isnan(_col(b, m))), m


def test_ramp_batch_equals_one_by_one():
    scn = Scenario.ramp(ramp_s=0.1)
    sps = np.array([0.01, 0.015, 0.02])
    tss = np.array([0.0, 0.02, 0.05])
    b = pamtune.simulate_batch("thesis-table1", kp=3.0, setpoint=sps, inputs={"scenario.step_time_s": tss},
                               duration_s=DUR, scenario=scn)
    for i in range(3):
        one = pamtune.simulate_batch("thesis-table1", kp=3.0, setpoint=sps[i],
                                     inputs={"scenario.step_time_s": tss[i]}, duration_s=DUR, scenario=scn)
        np.testing.assert_array_equal(b.data[i], one.data[0])


def test_replayed_command_reproduces_the_closed_loop():
    """Record a closed loop's command every step, replay it open loop: the same response."""
    a = pamtune.simulate_batch("thesis-table1", kp=3.0, duration_s=DUR, record=1, n=1)
    u = a.signal("u")[0]
    dt = float(a.params["simulation.dt_s"])
    tt = np.arange(u.size) * dt   # u of row k was computed at step k (t = k dt)
    b = pamtune.simulate_batch("thesis-table1", kp=0.0, ki=0.0, kd=0.0, duration_s=DUR, record=1, n=1,
                               scenario=Scenario.replay_command(np.stack([tt, u], axis=1)))
    np.testing.assert_allclose(b.signal("y")[0], a.signal("y")[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(b.signal("u")[0], u, rtol=0, atol=0)


def test_scenario_from_toml_and_bench_profile():
    s = Scenario.from_toml({"setpoint": 0.02, "step_time_s": 0.1, "duration_s": 1.0, "profile": "ramp", "ramp_s": 0.3})
    assert s == Scenario.ramp(ramp_s=0.3, setpoint=0.02, step_time_s=0.1, duration_s=1.0)
    assert Scenario.from_toml({"setpoint": 0.02}).is_plain_step
    assert Scenario.step().bench_profile(0.0, 0.02, 0.1, 1.0) == [(0.0, 0.0), (0.1, 0.02)]
    st = Scenario.staircase(levels=2, dwell_s=0.5)
    assert st.bench_profile(0.0, 0.02, 0.1, 2.0) == [(0.0, 0.0), (0.1, 0.01), (0.6, 0.02)]
    hb = Scenario.from_bench_profile([(0.0, 0.0), (0.1, 0.02)], duration_s=1.0)
    np.testing.assert_array_equal(hb.setpoint_at([0.05, 0.1, 0.5], 0, 0, 0), [0.0, 0.02, 0.02])
    with pytest.raises(pamtune.errors.ConfigError):
        Scenario("zigzag")
    with pytest.raises(pamtune.errors.ConfigError):
        Scenario.from_toml({"profile": "table"})


# ---------------------------------------------------------------------------------------------------
# prescribed pressure, force models
TAB = np.array([[0.0, 0.0], [0.1, 0.0], [0.5, 3.0e5], [0.9, 3.0e5], [1.1, 1.5e5], [1.5, 1.5e5]])


def _reference(params, force, tab=TAB, dur=1.5):
    """solve_ivp (LSODA, tight tolerances) on the same continuous system; ``force(p, l)`` is the
    static model (NumPy, unclamped)."""
    from scipy.integrate import solve_ivp

    from pamtune.plants.prescribed import derive

    v = {k.replace(".", "_"): (params[k]) for k in params.keys()}
    d = derive({k: (np.asarray(x, float) if not isinstance(x, str) else x) for k, x in v.items()}, 1e-4)
    l_init, W = float(d["l_init"]), float(d["weight_n"])
    M, cl = params["load.mass_kg"], params["load.damping_n_s_per_m"]
    l0, kb, c = params["muscle.rest_length_m"], params["muscle.braid_stiffness_n_per_m"], params["muscle.damping_n_s_per_m"]

    def f(t, x):
        q, qd = x
        l = l_init - q
        p = max(np.interp(t, tab[:, 0], tab[:, 1]), 0.0)
        T = max(force(p, l) + kb * max(l - l0, 0.0), 0.0) + c * (-qd)
        return [qd, (T - cl * qd - W) / M]

    ts = np.linspace(0.0, dur, 15001)
    sol = solve_ivp(f, (0.0, dur), [0.0, 0.0], method="LSODA", t_eval=ts, rtol=1e-10, atol=1e-13,
                    max_step=1e-3)
    return ts, sol.y[0]


def _compare(name, force, over=None):
    p = pl.load(name, over or {})
    b = pl.simulate_batch(p, scenario=Scenario.replay_input(TAB), duration_s=1.5, method="rk4", dt_s=1e-4,
                          record=10, n=1)
    assert b.status[0] == 0
    t, y = b.signal("t")[0], b.signal("y")[0]
    ts, yr = _reference(p, force)
    yr_at = np.interp(t, ts, yr)
    scale = np.max(np.abs(yr))
    assert scale > 2e-3   # the muscle moved (mm)
    # metrics within 0.1 %: final stroke, peak stroke, integral of |y| (the IAE about 0)
    fin, pk = float(_col(b, "final_y")[0]), float(_col(b, "peak_y")[0])   # at t = 1.5 s; over every step
    print(name, "final", fin, yr[-1], "peak", pk, yr.max(), "max dev / peak", np.max(np.abs(y - yr_at)) / scale)
    assert abs(fin - yr[-1]) <= 1e-3 * scale   # of the stroke range (the final stroke may be ~0)
    assert abs(pk - yr.max()) <= 1e-3 * yr.max()
    iy, iyr = np.trapezoid(np.abs(y), t), np.trapezoid(np.abs(yr_at), t)
    assert abs(iy - iyr) <= 1e-3 * iyr
    return b


def test_prescribed_pressure_gaylord_matches_solve_ivp():
    from pamtune.models.muscle import pressure_tension

    p = pl.load("prescribed-dmsp10")
    L, n = p["muscle.thread_length_m"], p["muscle.turns"]
    b = _compare("prescribed-dmsp10", lambda pp, l: float(pressure_tension(pp, l, L, n)))
    # the pressure is the replayed trace at mid-step
    pr = b.signal("pressure_gauge_pa")[0]
    np.testing.assert_allclose(pr[1:], np.interp(b.signal("t")[0][1:] - 0.5e-4, TAB[:, 0], TAB[:, 1]),
                               rtol=1e-9, atol=1e-6)


def test_prescribed_pressure_tondu_lopez_matches_solve_ivp():
    """A Tondu-Lopez muscle (the model pamtune fit static fits) simulated against the NumPy model."""
    from pamtune.models.force_models import get_model

    p = pl.load("prescribed-tondu")
    m = get_model("tondu-lopez", rest_radius_m=p["force.rest_radius_m"],
                  rest_braid_angle_deg=p["force.rest_braid_angle_deg"], rest_length_m=p["muscle.rest_length_m"],
                  k0=p["force.k0"], k_a=p["force.k_a"], k_p_pa=p["force.k_p_pa"])
    _compare("prescribed-tondu", lambda pp, l: float(m.force(pp, l, clamp=False)))


def test_compiled_force_models_equal_the_static_models():
    """The one definition of each static model (pamtune.models.force_models), compiled by numba as
    the harness compiles it, equals the model class's NumPy force."""
    from numba import njit

    from pamtune.models.force_models import (elastic_model_tension, get_model, klute_hannaford_tension,
                                             tondu_lopez_tension)

    tl = get_model("tondu-lopez", rest_radius_m=0.006, rest_braid_angle_deg=23.0, rest_length_m=0.25, k0=1.1,
                   k_a=0.4, k_p_pa=2e5)
    el = get_model("elastic", thread_length_m=0.266, turns=2.9, rest_length_m=0.25, beta_per_pa=1e-7,
                   bladder_force_n=30.0, bladder_length_m=0.004, bladder_stiffness_n_per_m=500.0)
    kh = get_model("klute-hannaford", thread_length_m=0.266, turns=2.9, rest_length_m=0.25, wall_thickness_m=1e-3,
                   c10_pa=3e5, c01_pa=2e4)
    c_tl = njit(lambda p, l: tondu_lopez_tension(p, l, 0.25, 0.006, 23.0, 1.1, 0.4, 2e5))
    c_el = njit(lambda p, l: elastic_model_tension(p, l, 0.266, 2.9, 0.25, 1e-7, 30.0, 0.004, 500.0))
    c_kh = njit(lambda p, l: klute_hannaford_tension(p, l, 0.266, 2.9, 0.25, 1e-3, 3e5, 2e4))
    for pp in (0.5e5, 2e5, 5e5):
        for l in (0.2, 0.23, 0.249, 0.255):
            for comp, model in ((c_tl, tl), (c_el, el), (c_kh, kh)):
                assert comp(pp, l) == pytest.approx(float(model.force(pp, l, clamp=False)), rel=1e-12, abs=1e-9)


def test_prescribed_batch_equals_one_by_one():
    scn = Scenario.replay_input(TAB)
    masses = np.array([20.0, 30.0, 40.0])
    k0 = np.array([1.0, 1.1, 1.2])
    b = pl.simulate_batch("prescribed-tondu", scenario=scn, duration_s=0.6,
                          inputs={"load.mass_kg": masses, "force.k0": k0})
    for i in range(3):
        one = pl.simulate_batch("prescribed-tondu", scenario=scn, duration_s=0.6,
                                inputs={"load.mass_kg": masses[i], "force.k0": k0[i]})
        np.testing.assert_array_equal(b.data[i], one.data[0])


@pytest.mark.parametrize("model", ["tondu-lopez", "elastic", "klute-hannaford"])
def test_prescribed_batch_equals_one_by_one_for_every_force_field(model):
    from pamtune.plants.prescribed import PLANT

    scn = Scenario.replay_input(TAB)
    extra = {"tondu-lopez": {"force.k_a": 0.5}, "elastic": {"force.bladder_force_n": 20.0},
             "klute-hannaford": {}}[model]
    base = pl.load("prescribed-dmsp10", {"muscle.force_model": model, **extra})   # every field acts
    mine = {"tondu-lopez": ("rest_radius_m", "rest_braid_angle_deg", "k0", "k_a", "k_p_pa"),
            "elastic": ("beta_per_pa", "bladder_force_n", "bladder_length_m", "bladder_stiffness_n_per_m"),
            "klute-hannaford": ("wall_thickness_m", "c10_pa", "c01_pa")}[model]
    for f in PLANT.lane_fields:
        if f.section != "force" or f.name not in mine:
            continue
        b0 = float(base[f.key])
        vals = np.clip([b0 * 0.9 if b0 else 0.5 * f.hi * 1e-3, b0 * 1.1 if b0 else f.hi * 1e-3, b0], f.lo, f.hi)
        b = pl.simulate_batch(base, scenario=scn, duration_s=0.7, inputs={f.key: vals})
        assert len(set(np.round(b.data[:, OUT_FIELDS.index("final_y")], 15))) > 1, f.key   # the field acts
        for i in range(3):
            one = pl.simulate_batch(base, scenario=scn, duration_s=0.7, inputs={f.key: vals[i]})
            np.testing.assert_array_equal(b.data[i], one.data[0], err_msg=f.key)


def test_prescribed_without_a_trace_says_so():
    with pytest.raises(pamtune.errors.ConfigError, match="replay"):
        pl.simulate_batch("prescribed-dmsp10", duration_s=0.01)


def test_bench_evaluator_takes_a_scenario():
    from pamtune.bench.client import BenchEvaluator

    d = BenchEvaluator("tcp://127.0.0.1:1", "thesis-table1")
    s = BenchEvaluator("tcp://127.0.0.1:1", "thesis-table1", profile=Scenario.step())
    assert d.profile == s.profile and d.duration_s == s.duration_s
    st = BenchEvaluator("tcp://127.0.0.1:1", "thesis-table1", profile=Scenario.staircase(levels=2, dwell_s=0.3,
                                                                                         duration_s=1.0))
    assert len(st.profile) in (2, 3) and st.duration_s == 1.0
    assert st.profile[-1][1] == pytest.approx(float(st.params["scenario.setpoint"]))


def test_scenario_files_of_the_examples():
    from pathlib import Path

    ex = Path(__file__).resolve().parents[1] / "examples" / "scenario"
    st = Scenario.load(ex / "staircase.toml")
    assert st == Scenario.staircase(levels=4, dwell_s=0.4, duration_s=2.0)
    rp = Scenario.load(ex / "replay_pressure.toml")
    assert rp.replay == "input" and rp.duration_s == 1.5
    np.testing.assert_array_equal(np.asarray(rp.replay_table), TAB)
    r = pl.simulate("prescribed-tondu", scenario=rp)
    assert r.status == "ok" or r.metrics["status"] == 0
    assert r.signals["pressure_gauge_pa"].max() == pytest.approx(3e5)


def test_identification_experiment_gives_the_shared_scenario():
    from pamtune.ident.dynamic import Experiment

    t = np.arange(0, 1.0001, 0.01)
    e = Experiment("a", t, np.where(t >= 0.1, 0.02, 0.0), np.zeros_like(t), u=np.full_like(t, 0.1))
    s = e.scenario
    assert s.is_plain_step and s.setpoint == 0.02 and s.initial_y == 0.0 and s.duration_s == pytest.approx(1.0)
    assert 0.09 < s.step_time_s < 0.1
    e2 = Experiment("b", t, np.where(t >= 0.1, 0.02, 0.0) + np.where(t >= 0.5, 0.01, 0.0), np.zeros_like(t))
    assert e2.scenario.profile == "table" and e2.scenario.hold
    assert e.replay_scenario().replay == "command"
    with pytest.raises(pamtune.errors.ConfigError):
        e2.replay_scenario()


def test_prescribed_pressure_elastic_matches_solve_ivp():
    from pamtune.models.force_models import get_model

    over = {"muscle.force_model": "elastic", "force.beta_per_pa": 2e-7, "force.bladder_force_n": 20.0,
            "force.bladder_length_m": 0.004, "force.bladder_stiffness_n_per_m": 300.0}
    p = pl.load("prescribed-dmsp10", over)
    m = get_model("elastic", thread_length_m=p["muscle.thread_length_m"], turns=p["muscle.turns"],
                  rest_length_m=p["muscle.rest_length_m"], beta_per_pa=2e-7, bladder_force_n=20.0,
                  bladder_length_m=0.004, bladder_stiffness_n_per_m=300.0)
    _compare("prescribed-dmsp10", lambda pp, l: float(m.force(pp, l, clamp=False)), over)


def test_prescribed_pressure_klute_hannaford_matches_solve_ivp():
    """A Klute-Hannaford muscle (Mooney-Rivlin bladder, compiled from pamtune.models.force_models)
    in the dynamic plant against LSODA on the NumPy model."""
    from pamtune.models.force_models import get_model

    over = {"muscle.force_model": "klute-hannaford", "force.wall_thickness_m": 1.0e-3, "force.c10_pa": 3e5,
            "force.c01_pa": 2e4}
    p = pl.load("prescribed-dmsp10", over)
    m = get_model("klute-hannaford", thread_length_m=p["muscle.thread_length_m"], turns=p["muscle.turns"],
                  rest_length_m=p["muscle.rest_length_m"], wall_thickness_m=1e-3, c10_pa=3e5, c01_pa=2e4)
    assert float(m.elastic_tension(0.22)) < -50.0   # the bladder term matters at this contraction
    _compare("prescribed-dmsp10", lambda pp, l: float(m.force(pp, l, clamp=False)), over)


def test_klute_hannaford_bladder_term_is_the_derivative_of_its_energy():
    """dE/dl of the compiled Mooney-Rivlin term against a finite difference of the wall energy
    E(l) = int W 2 pi R l0 dR integrated by scipy.quad (independent of the 6-point quadrature and of
    the analytic derivative)."""
    from scipy.integrate import quad

    from pamtune.models.force_models import mooney_rivlin_dedl
    from pamtune.models.geometry import diameter

    l0, L, n, t0, c10, c01 = 0.25, 0.266, 2.9, 1e-3, 3e5, 2e4
    Ro = 0.5 * float(diameter(l0, L, n))
    Ri = Ro - t0

    def energy(l):
        ro2 = (L * L - l * l) / (4 * np.pi ** 2 * n * n)
        lam1 = l / l0

        def w(R):
            lam2 = np.sqrt(ro2 - (Ro * Ro - R * R) * l0 / l) / R
            lam3 = 1.0 / (lam1 * lam2)
            i1 = lam1 ** 2 + lam2 ** 2 + lam3 ** 2
            i2 = (lam1 * lam2) ** 2 + (lam2 * lam3) ** 2 + (lam3 * lam1) ** 2
            return (c10 * (i1 - 3) + c01 * (i2 - 3)) * 2 * np.pi * R * l0
        return quad(w, Ri, Ro, epsabs=0, epsrel=1e-13)[0]

    for l in (0.2, 0.22, 0.24, 0.252):
        h = 1e-6
        fd = (energy(l + h) - energy(l - h)) / (2 * h)
        assert float(mooney_rivlin_dedl(l, l0, L, n, t0, c10, c01)) == pytest.approx(fd, rel=1e-6)


def test_scenario_initial_state_is_an_equilibrium():
    """Scenario.initial sets the initial pressure; a trace held at it keeps the muscle at rest."""
    p0 = 2.0e5
    scn = Scenario.replay_input([[0.0, p0], [1.0, p0]], initial={"initial.pressure_pa": p0}, duration_s=0.5)
    b = pl.simulate_batch("prescribed-tondu", scenario=scn, record=10, inputs={"load.mass_kg": [10.0, 30.0]})
    assert np.max(np.abs(b.signal("y"))) < 1e-9
    moved = pl.simulate_batch("prescribed-tondu", scenario=scn.with_(initial={}), duration_s=0.5)
    assert float(moved.metrics["peak_y"][0]) > 2e-4   # from a vented start the same trace lifts the load


# ---------------------------------------------------------------------------------------------------
# a parameter set's own [scenario] profile (pamtune.params.scenario_table)
def test_a_sets_own_scenario_table_runs_its_profile(tmp_path):
    """Profile keys in a classic set's [scenario] run that profile by default (== the explicit
    Scenario, bit for bit), an explicit scenario= replaces it, and to_toml writes it back."""
    path = tmp_path / "stairs.toml"
    path.write_text('base = "thesis-table1"\n[scenario]\nsetpoint = 0.01\nprofile = "staircase"\n'
                    'levels = 3\ndwell_s = 0.08\n')
    p = pamtune.load_params(str(path))
    assert p.extra["scenario"] == {"profile": "staircase", "levels": 3, "dwell_s": 0.08}
    assert p["scenario.setpoint"] == 0.01
    own = pamtune.simulate_batch(p, kp=KP, duration_s=DUR, record=1, objective="iae")
    by_name = pamtune.simulate_batch(str(path), kp=KP, duration_s=DUR, record=1, objective="iae")
    ref = pamtune.simulate_batch("thesis-table1", kp=KP, duration_s=DUR, record=1, objective="iae",
                                 scenario=Scenario.staircase(levels=3, dwell_s=0.08, setpoint=0.01))
    np.testing.assert_array_equal(own.data, ref.data)
    np.testing.assert_array_equal(by_name.data, ref.data)
    assert np.unique(np.round(own.signal("setpoint")[0], 12)).size == 3   # three stairs (the first at t = 0)
    step = pamtune.simulate_batch(p, kp=KP, duration_s=DUR, record=1, objective="iae", scenario=Scenario.step())
    assert not np.array_equal(step.data, own.data)
    again = tmp_path / "again.toml"
    again.write_text(p.to_toml())
    assert pamtune.load_params(str(again)).extra["scenario"] == p.extra["scenario"]


def test_a_plant_sets_own_scenario_replays_a_csv_trace(tmp_path):
    """A prescribed-pressure set with `replay = "input"` and `replay_csv` in its own [scenario] runs
    without a scenario argument, as the explicit replay does."""
    np.savetxt(tmp_path / "trace.csv", TAB, delimiter=",", header="t_s,p_pa", comments="")
    path = tmp_path / "rig.toml"
    path.write_text('base = "prescribed-tondu"\n[scenario]\nreplay = "input"\nreplay_csv = "trace.csv"\n')
    p = pl.load(str(path))
    np.testing.assert_array_equal(p.extra["scenario"]["replay_table"], TAB)
    own = pl.simulate_batch(p, duration_s=0.6, inputs={"load.mass_kg": [20.0, 30.0]})
    ref = pl.simulate_batch("prescribed-tondu", scenario=Scenario.replay_input(TAB), duration_s=0.6,
                            inputs={"load.mass_kg": [20.0, 30.0]})
    np.testing.assert_array_equal(own.data, ref.data)
    assert "replay_table = [[0.0, 0.0]" in p.to_toml()


def test_the_bench_runs_a_sets_own_profile(tmp_path):
    from pamtune.bench.client import BenchEvaluator

    path = tmp_path / "stairs.toml"
    path.write_text('base = "thesis-table1"\n[scenario]\nprofile = "staircase"\nlevels = 2\ndwell_s = 0.3\n'
                    'duration_s = 1.0\n')
    own = BenchEvaluator("tcp://127.0.0.1:1", str(path))
    ref = BenchEvaluator("tcp://127.0.0.1:1", "thesis-table1",
                         profile=Scenario.staircase(levels=2, dwell_s=0.3, duration_s=1.0))
    assert own.profile == ref.profile and len(own.profile) in (2, 3) and own.duration_s == 1.0


@pytest.mark.parametrize("text, field", [('profile = "zigzag"', "scenario.profile"),
                                         ('replay = "pressure"', "scenario.replay"),
                                         ('replay = "input"\nreplay_csv = "missing.csv"', "scenario.replay_csv"),
                                         ('profile = "ramp"\nramp_s = -1.0', "scenario.ramp_s")])
def test_bad_profile_keys_in_a_set_name_the_field(tmp_path, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(f'base = "thesis-table1"\n[scenario]\n{text}\n')
    with pytest.raises(pamtune.errors.ConfigError) as exc:
        p = pamtune.load_params(str(path))
        pamtune.simulate_batch(p, kp=1.0, duration_s=0.01)
    assert exc.value.field == field
