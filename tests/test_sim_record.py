"""Recorded signals are end-of-step values, all of them (issue 10 item 3): pressure and tension no
longer lag one step behind position, velocity and valve openings."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pamtune
from pamtune.models import geometry, muscle, valves
from pamtune.sim import simulate


def _fill_phase(p, t_eval):
    """Fill valve held open from t = 0 (exhaust shut), written directly from the models and solved
    by LSODA at tight tolerances: position, gauge pressure and tension at ``t_eval``."""
    Lt, n, l0 = p["muscle.thread_length_m"], p["muscle.turns"], p["muscle.initial_length_m"]
    R, T, patm = p["gas.gas_constant_j_per_kg_k"], p["gas.temperature_k"], p["gas.atmospheric_pressure_pa"]
    M, k, g = p["load.mass_kg"], p["load.spring_n_per_m"], p["load.gravity_m_per_s2"]
    psup = patm + p["supply.gauge_pressure_pa"]
    C, b, tau = p["valve.sonic_conductance_m3_per_s_pa"], p["valve.critical_pressure_ratio"], p["valve.switching_time_s"]
    c, kb, lr = p["muscle.damping_n_s_per_m"], p["muscle.braid_stiffness_n_per_m"], p["muscle.rest_length_m"]

    def parts(s):
        z, zd, m, a = s
        l = l0 - z
        P = m * R * T / geometry.volume(l, Lt, n)
        Tm = muscle.pressure_tension(P - patm, l, Lt, n) + kb * max(l - lr, 0.0) + c * (-zd)
        return P, Tm

    def rhs(t, s):
        z, zd, m, a = s
        P, Tm = parts(s)
        return [zd, (Tm - k * z - M * g) / M, a * valves.iso6358_flow(psup, P, C, b, T), (1.0 - a) / tau]

    m0 = patm * geometry.volume(l0, Lt, n) / (R * T)
    sol = solve_ivp(rhs, (0, t_eval[-1]), [0.0, 0.0, m0, 0.0], method="LSODA", rtol=1e-11,
                    atol=[1e-13, 1e-11, 1e-15, 1e-13], t_eval=t_eval)
    pt = np.array([parts(sol.y[:, j]) for j in range(sol.y.shape[1])])
    return sol.y[0], pt[:, 0] - patm, pt[:, 1]


def test_recorded_pressure_and_tension_match_an_independent_solution_at_their_time_stamps():
    p = pamtune.load_params("thesis-table1", {"scenario.setpoint": 0.2, "controller.kp": 1e6,
                                              "controller.ki": 0.0, "controller.kd": 0.0})
    r = simulate(p, duration_s=0.1, method="rk4", dt_s=1e-4, record=1)
    assert np.all(r.signals["u"] == 1.0)
    t = r.t
    z, pg, tn = _fill_phase(p, t)
    err = lambda a, b: np.max(np.abs(a - b)) / np.max(np.abs(b))  # noqa: E731
    assert err(r.y, z) < 1e-4
    # one step of lag is 1.5e-3 of the peak pressure and 1.6e-2 of the peak tension here
    assert err(r.signals["pressure_gauge_pa"], pg) < 1e-4
    assert err(r.signals["tension_n"], tn) < 1e-3


@pytest.mark.parametrize("name", ["thesis-table1", "thesis-arm"])
def test_recorded_tension_is_the_tension_of_the_recorded_state(name):
    """Consistency of every recorded sample: tension = tension(recorded pressure, the muscle length
    of the recorded position, the recorded velocity)."""
    p = pamtune.load_params(name)
    r = simulate(p, duration_s=0.4, record=3)
    deg = np.pi / 180.0
    if p["load.type"] == "mass_spring":
        q, qd, rq, qref = r.y, r.signals["y_dot"], 1.0, p["load.initial_position_m"]
    else:
        q, qd, rq, qref = r.y * deg, r.signals["y_dot"] * deg, p["load.pulley_radius_m"], p["load.initial_angle_deg"] * deg
    l = p["muscle.initial_length_m"] - rq * (q - qref)
    expect = muscle.tension(r.signals["pressure_gauge_pa"], l, -rq * qd, p["muscle.thread_length_m"], p["muscle.turns"],
                            p["muscle.rest_length_m"], p["muscle.braid_stiffness_n_per_m"], p["muscle.damping_n_s_per_m"])
    np.testing.assert_allclose(r.signals["tension_n"], expect, rtol=1e-9, atol=1e-9 * np.max(np.abs(expect)))
    assert np.ptp(r.signals["pressure_gauge_pa"]) > 1e4   # the muscle was really driven
