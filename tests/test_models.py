"""Physics models against hand-computed values, and their invariants (hypothesis)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pamtune.control.pid import PID, correction, CORRECTION_EXP, CORRECTION_NONE
from pamtune.models import gas, geometry, loads, muscle, pwm, valves

L, N = 0.145, 1.6  # Table 1 thread length [m] and turns


def test_geometry_hand_values():
    l = 0.127
    V = l * (L**2 - l**2) / (4 * math.pi * N**2)           # eq 3.7 by hand
    assert geometry.volume(l, L, N) == pytest.approx(V, rel=1e-12)
    assert V == pytest.approx(1.9328e-5, rel=1e-4)            # 0.127 * 0.004896 / 32.170 = 19.3 cm^3
    assert geometry.diameter(l, L, N) == pytest.approx(math.sqrt(L**2 - l**2) / (math.pi * N), rel=1e-12)
    assert geometry.dvolume_dl(l, L, N) == pytest.approx((L**2 - 3 * l**2) / (4 * math.pi * N**2), rel=1e-12)
    assert geometry.braid_angle(l, L) == pytest.approx(math.acos(l / L))
    assert geometry.zero_force_length(L) == pytest.approx(L / math.sqrt(3))
    assert geometry.max_contraction(0.127, L) == pytest.approx(1 - L / math.sqrt(3) / 0.127)


def test_dvolume_is_derivative_of_volume():
    l = np.linspace(0.09, 0.14, 7)
    h = 1e-7
    fd = (geometry.volume(l + h, L, N) - geometry.volume(l - h, L, N)) / (2 * h)
    np.testing.assert_allclose(geometry.dvolume_dl(l, L, N), fd, rtol=1e-6)


def test_gas_ideal_law_round_trip():
    V, R, T = 3e-5, 287.05, 293.15
    P = 4e5
    m = gas.gas_mass(P, V, R, T)
    assert m == pytest.approx(P * V / (R * T))
    assert gas.pressure(m, V, R, T) == pytest.approx(P)
    assert gas.muscle_pressure(m, 0.127, L, N, R, T) == pytest.approx(m * R * T / geometry.volume(0.127, L, N))


def test_tension_hand_value_and_sign_convention():
    dP, l = 3e5, 0.12
    expected = -dP * (L**2 - 3 * l**2) / (4 * math.pi * N**2)   # eq 3.10, tension positive
    assert expected > 0
    assert muscle.pressure_tension(dP, l, L, N) == pytest.approx(expected)
    # zero pressure-driven tension at l = L/sqrt(3)
    assert muscle.pressure_tension(dP, L / math.sqrt(3), L, N) == pytest.approx(0.0, abs=1e-9)


def test_braid_stiffness_restores():
    """Eq 6.1 as printed pushes a stretched muscle further out; pamtune's braid term pulls back."""
    l_rest, k = 0.127, 3e6
    assert muscle.braid_tension(l_rest + 1e-3, l_rest, k) == pytest.approx(3e3)   # stretched: pulls
    assert muscle.braid_tension(l_rest - 1e-3, l_rest, k) == 0.0                  # slack braid: nothing
    T_stretched = muscle.tension(0.0, l_rest + 1e-3, 0.0, L, N, l_rest, k, 0.0)
    assert T_stretched > 0   # tension positive = pulls the ends together = restores


def test_dashpot_opposes_lengthening():
    assert muscle.tension(0.0, 0.12, 0.1, L, N, 0.127, 3e6, 100.0) == pytest.approx(10.0)
    assert muscle.dashpot_tension(-0.1, 100.0) == pytest.approx(-10.0)


def test_iso6358_branches_by_hand():
    C, b, T = 4e-9, 0.38, 293.15
    rho0, T0 = valves.RHO0, valves.T0
    p_up = 7e5
    choked = valves.iso6358_flow(p_up, 1e5, C, b, T)
    assert choked == pytest.approx(C * rho0 * p_up * math.sqrt(T0 / T))
    p_dn = 6e5
    x = (p_dn / p_up - b) / (1 - b)
    assert valves.iso6358_flow(p_up, p_dn, C, b, T) == pytest.approx(C * rho0 * p_up * math.sqrt(T0 / T) * math.sqrt(1 - x * x))
    assert valves.iso6358_flow(p_dn, p_up, C, b, T) == pytest.approx(-valves.iso6358_flow(p_up, p_dn, C, b, T))
    assert valves.iso6358_flow(p_up, p_up, C, b, T) == 0.0
    # continuous at the critical ratio
    pc = b * p_up
    assert valves.iso6358_flow(p_up, pc * (1 + 1e-9), C, b, T) == pytest.approx(choked, rel=1e-6)


def test_empirical_law_is_well_defined():
    """Eq 6.6 as printed takes a fractional power of a negative number; pamtune's reading is real,
    odd in the pressure difference and saturates at m_max."""
    m_max, s, f, dp = 5.2e-3, 0.5, 0.0, 6e5
    q = valves.empirical_flow(7e5, 4e5, m_max, s, f, dp)
    x = 3e5 / dp
    assert q == pytest.approx(m_max * (1 - math.exp(-x ** 0.5)))
    assert np.isfinite(q) and q > 0
    assert valves.empirical_flow(4e5, 7e5, m_max, s, f, dp) == pytest.approx(-q)
    assert valves.empirical_flow(1e9, 0.0, m_max, s, f, dp) == pytest.approx(m_max)
    assert valves.flow(valves.LAW_EMPIRICAL, 7e5, 4e5, 1, 1, 1, m_max, s, f, dp) == pytest.approx(q)


def test_pwm_duty_cycle_and_frequency():
    """The charging-capacitor model (eq 6.7-6.10) gives the commanded duty at f_mod."""
    f, dt = 100.0, 1e-5
    for duty in (0.1, 0.37, 0.5, 0.9):
        for step in (dt, 7.3e-4):   # fine and coarse steps: toggles inside a step are located
            q, on, ons, mean, switches = 0.0, 1.0, 0, 0.0, 0
            nsteps = int(round(1.0 / step))
            for _ in range(nsteps):
                q, new, m = pwm.pwm_step(q, on, duty, f, step, 0.0)
                switches += new != on
                on = new
                ons += on
                mean += m
            assert mean / nsteps == pytest.approx(duty, abs=2e-3)
            assert switches / 2 == pytest.approx(f, abs=1.5)
            assert ons / nsteps == pytest.approx(duty, abs=0.08 if step > dt else 2e-3)
    # a toggle half-way through a step: the mean output over the step is one half
    q, on, m = pwm.pwm_step(0.9, 1.0, 0.5, 100.0, 1e-3, 0.0)   # rate 200/s: full after 0.5 ms of 1 ms
    assert on == 0.0 and m == pytest.approx(0.5) and q == pytest.approx(0.1)
    assert pwm.pwm_step(0.3, 1.0, 0.0, f, dt, 0.0) == (0.0, 0.0, 0.0)
    assert pwm.pwm_step(0.3, 0.0, 1.0, f, dt, 0.0) == (0.0, 1.0, 1.0)
    assert pwm.pwm_step(0.3, 0.0, 1.0, f, dt, 1.0) == (0.0, 1.0, 1.0)
    assert pwm.pwm_step(0.3, 0.0, 0.0, f, dt, 1.0) == (0.0, 1.0, 0.0)   # idle: off, waiting in the on-phase


def test_valve_opening_first_order_exact():
    a, tau, dt = 0.0, 1e-3, 1e-4
    k, kbar = pwm.valve_filter(tau, dt)
    means = []
    for _ in range(10):
        a, mean = pwm.valve_opening_step(a, 1.0, k, kbar)
        means.append(mean)
    assert a == pytest.approx(1 - math.exp(-1e-3 / tau))          # exact at the step ends
    # the step means integrate the exact opening: integral of 1 - exp(-t/tau) over 1 ms
    assert sum(means) * dt == pytest.approx(1e-3 - tau * (1 - math.exp(-1.0)), rel=1e-9)
    assert pwm.valve_opening_step(0.2, 1.0, *pwm.valve_filter(0.0, dt)) == (1.0, 1.0)


def test_mass_spring_load_matches_eq_6_11():
    # mass-spring: q = z (up), l = l0 - z, M z'' = T - k z - c z' - m g
    M, k, g = 0.5, 300.0, 9.8
    T, z, zd = 20.0, 0.01, 0.1
    a = loads.acceleration(T, z, zd, M, 1.0, k, 0.0, 0.0, M * g)
    assert a == pytest.approx((T - k * z - M * g) / M)
    assert loads.muscle_length(0.01, 0.127, 1.0, 0.0) == pytest.approx(0.117)


def test_pid_hand_values_and_antiwindup():
    pid = PID(2.0, 1.0, 0.5, u_lim=10.0)
    u1 = pid.update(1.0, 0.0, 0.1)          # e=1: P 2 + I 0.1, no D on the first sample
    assert u1 == pytest.approx(2.1)
    u2 = pid.update(1.0, 0.5, 0.1)          # e=0.5: P 1 + I 0.15 + D 0.5*(0.5-1)/0.1
    assert u2 == pytest.approx(1.0 + 0.15 - 2.5)
    sat = PID(100.0, 100.0, 0.0, u_lim=1.0)
    for _ in range(100):
        assert sat.update(1.0, 0.0, 0.01) == 1.0
    assert sat.integ == pytest.approx(0.0)   # clamped: no windup while saturated
    wind = PID(100.0, 100.0, 0.0, u_lim=1.0, anti_windup="none")
    for _ in range(100):
        wind.update(1.0, 0.0, 0.01)
    assert wind.integ == pytest.approx(1.0)
    dm = PID(0.0, 0.0, 1.0, derivative="measurement", u_lim=1e9)
    dm.update(0.0, 0.0, 0.1)
    assert dm.update(5.0, 0.1, 0.1) == pytest.approx(-1.0)   # set-point jump does not kick


def test_exp_correction_eq_6_14():
    assert correction(0.5, CORRECTION_EXP) == pytest.approx(math.exp(0.5) - 1)
    assert correction(0.5, CORRECTION_NONE) == 0.5
    assert np.isfinite(correction(1e6, CORRECTION_EXP))


lengths = st.floats(min_value=0.5, max_value=0.999)


@settings(max_examples=200, deadline=None)
@given(frac=lengths, Lt=st.floats(0.05, 1.0), n=st.floats(0.5, 10.0))
def test_volume_positive_over_working_range(frac, Lt, n):
    assert geometry.volume(frac * Lt, Lt, n) > 0


@settings(max_examples=200, deadline=None)
@given(frac=st.floats(0.58, 0.99), p1=st.floats(0, 8e5), dp=st.floats(1.0, 8e5))
def test_tension_monotone_in_pressure_above_zero_force_length(frac, p1, dp):
    """Above l = L/sqrt(3) the pressure-driven tension grows with pressure."""
    l = frac * L
    assert muscle.pressure_tension(p1 + dp, l, L, N) > muscle.pressure_tension(p1, l, L, N)


@settings(max_examples=200, deadline=None)
@given(p1=st.floats(1e4, 1e6), p2=st.floats(1e4, 1e6), C=st.floats(1e-10, 1e-8), b=st.floats(0.0, 0.9))
def test_flow_from_high_to_low_and_bounded_by_choked(p1, p2, C, b):
    q = valves.iso6358_flow(p1, p2, C, b, 293.15)
    assert np.sign(q) == np.sign(p1 - p2) or q == 0
    assert abs(q) <= C * valves.RHO0 * max(p1, p2) * math.sqrt(valves.T0 / 293.15) * (1 + 1e-12)


@settings(max_examples=100, deadline=None)
@given(v=st.floats(0.1, 2.0), x=st.floats(-0.01, 0.01))
def test_passive_dashpot_dissipates(v, x):
    """Energy sanity: with no pressure the dashpot's power on the muscle is never negative."""
    c = 100.0
    T = muscle.tension(0.0, 0.12 + x, v, L, N, 0.127, 3e6, c) - muscle.tension(0.0, 0.12 + x, 0.0, L, N, 0.127, 3e6, c)
    assert T * v >= 0
