"""The PID's first-order derivative filter and set-point weighting (issue 14 item 0): closed-form
responses, the defaults identical to the unfiltered eq. 6.12, and the kernel wired to the same
pid_update."""
import math

import numpy as np
import pytest

import pamtune
from pamtune.control.pid import PID, correction
from pamtune.sim import simulate_batch


def _eq_6_12(e, y, e_prev, y_prev, integ, dt, kp, ki, kd, u_lim, anti_windup, d_on_meas, first, corr):
    """pamtune's PID sample before the filter existed (commit bebf56b), verbatim."""
    if first or dt <= 0.0:
        d = 0.0
    elif d_on_meas:
        d = -(y - y_prev) / dt
    else:
        d = (e - e_prev) / dt
    new_integ = integ + e * dt
    u = correction(kp * e + ki * new_integ + kd * d, corr)
    if u > u_lim or u < -u_lim:
        if anti_windup and (u > 0.0) == (e > 0.0):
            new_integ = integ
            u = correction(kp * e + ki * new_integ + kd * d, corr)
        u = min(max(u, -u_lim), u_lim)
    return u, new_integ


@pytest.mark.parametrize("derivative", ["error", "measurement"])
@pytest.mark.parametrize("corr", ["none", "exp"])
def test_defaults_are_bit_identical_to_the_unfiltered_pid(derivative, corr):
    rng = np.random.default_rng(4)
    pid = PID(700.0, 90.0, 15.0, u_lim=1.0, derivative=derivative, correction=corr)
    assert pid.tf == 0.0 and pid.b == 1.0
    integ, e_prev, y_prev, first = 0.0, 0.0, 0.0, True
    for k in range(2000):
        sp, y, dt = 0.02, 0.02 * math.sin(k / 50.0) + rng.normal(0, 1e-4), 1e-4 * (1 + 0.1 * rng.random())
        u = pid.update(sp, y, dt)
        u_old, integ = _eq_6_12(sp - y, y, e_prev, y_prev, integ, dt, 700.0, 90.0, 15.0, 1.0, True,
                                derivative == "measurement", first, pid.corr)
        e_prev, y_prev, first = sp - y, y, False
        assert u == u_old and pid.integ == integ


def test_filtered_derivative_of_a_ramp_has_the_closed_form_response():
    """y = r t: the raw derivative is -r from the second sample on; through 1/(1 + Tf s) by backward
    Euler, D_k = -r (1 - a^k) with a = Tf/(Tf + h), which tends to the continuous -r (1 - exp(-t/Tf))."""
    kd, r, h, tf = 2.0, 0.5, 1e-3, 0.02
    pid = PID(0.0, 0.0, kd, u_lim=1e9, derivative="measurement", derivative_filter_s=tf)
    a = tf / (tf + h)
    for k in range(300):
        u = pid.update(0.0, r * k * h, h)
        assert u == pytest.approx(-kd * r * (1.0 - a ** k), rel=1e-12, abs=1e-15)
        t = k * h
        assert abs(u + kd * r * (1.0 - math.exp(-t / tf))) <= kd * r * h / tf   # first order in h/Tf


def test_filter_on_the_error_and_a_step_kick():
    """A set-point step seen by the derivative on the error: unfiltered, a one-sample kick
    kd*step/h; filtered, kd*step/(Tf + h) decaying by a = Tf/(Tf + h) per sample."""
    kd, h, tf, step = 1.0, 1e-3, 9e-3, 0.01
    raw = PID(0.0, 0.0, kd, u_lim=1e9)
    filt = PID(0.0, 0.0, kd, u_lim=1e9, derivative_filter_s=tf)
    for p in (raw, filt):
        p.update(0.0, 0.0, h)
    assert raw.update(step, 0.0, h) == pytest.approx(kd * step / h)
    assert raw.update(step, 0.0, h) == 0.0
    a = tf / (tf + h)
    for k in range(1, 20):
        assert filt.update(step, 0.0, h) == pytest.approx(kd * step / (tf + h) * a ** (k - 1), rel=1e-12)


def test_setpoint_weight_scales_only_the_proportional_set_point():
    pid = PID(10.0, 3.0, 0.0, u_lim=1e9, setpoint_weight=0.25)
    u = pid.update(2.0, 0.5, 0.1)
    assert u == pytest.approx(10.0 * (0.25 * 2.0 - 0.5) + 3.0 * (2.0 - 0.5) * 0.1, rel=1e-15)


def test_kernel_pid_equals_the_python_pid_on_the_recorded_measurements():
    """Replaying the kernel's recorded (noisy) measurements through :class:`PID` gives the kernel's
    recorded outputs: filter and weighting are wired per instance, like the gains."""
    p = pamtune.load_params("thesis-table1", {"sensor.noise_std": 3e-4})
    tf = np.array([0.0, 2e-3, 1e-2])
    b = np.array([1.0, 0.6, 0.3])
    res = simulate_batch(p, kp=800.0, ki=100.0, kd=2.0, tf=tf, setpoint_weight=b, duration_s=0.05, record=1)
    dt = p["simulation.dt_s"]
    for i in range(3):
        pid = PID(800.0, 100.0, 2.0, derivative_filter_s=tf[i], setpoint_weight=b[i])
        ys, us = res.signal("y_measured")[i], res.signal("u")[i]
        replay = np.array([pid.update(p["scenario.setpoint"], y, dt) for y in ys])
        np.testing.assert_allclose(replay, us, rtol=1e-9, atol=1e-12)
    # the filter and the weighting change the response
    assert len(set(np.round(res.iae, 12))) == 3


def test_filter_tames_derivative_noise():
    """0.5 mm of sensor noise through kd = 1 at 10 kHz: the raw derivative saturates the duty;
    a 20 ms filter makes the output an order of magnitude quieter."""
    p = pamtune.load_params("thesis-table1", {"sensor.noise_std": 5e-4})
    res = simulate_batch(p, kp=50.0, ki=0.0, kd=1.0, tf=np.array([0.0, 2e-2]), duration_s=0.3, record=1,
                         seeds=np.array([3, 3], dtype=np.uint64))
    u = res.signal("u")[:, 1000:]
    assert np.std(u[1]) < 0.1 * np.std(u[0])


def test_bench_pid_takes_the_filter_and_weight_from_the_parameter_set():
    """The bench server's PID runs with the configured filter and weighting, as the simulator does."""
    from pamtune.bench.drivers import VirtualDriver
    from pamtune.bench.server import BenchServer
    p = pamtune.load_params("thesis-table1", {"controller.derivative_filter_s": 4e-3, "controller.setpoint_weight": 0.7})
    srv = BenchServer(p, VirtualDriver(p), host=None, state_dir=None)
    pid = srv._make_pid({"kp": 1.0, "ki": 0.0, "kd": 0.5})
    assert (pid.tf, pid.b, pid.kd) == (4e-3, 0.7, 0.5)
