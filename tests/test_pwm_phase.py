"""The PWM start phase is an explicit option (issue 10 item 4): ``pwm.start_phase = "on"`` (the
default, as edge-aligned PWM peripherals do) starts every burst with the on-time, ``"off"`` with
the off-time."""
import numpy as np
import pytest

import pamtune
from pamtune.errors import ConfigError
from pamtune.models import pwm
from pamtune.params.spec import FIELD_BY_KEY
from pamtune.sim import simulate


def _first_on_interval(on_idle, duty, f=100.0, dt=1e-6, t_end=0.03):
    """Start and end [s] of the first on-interval of a burst started from rest at t = 0."""
    q, on = 0.0, on_idle
    q, on, _ = pwm.pwm_step(q, on, 0.0, f, dt, on_idle)        # idle (duty 0): waits in the start phase
    start = end = None
    for k in range(int(round(t_end / dt))):
        q, on, mean = pwm.pwm_step(q, on, duty, f, dt, on_idle)
        t = (k + 1) * dt
        if start is None and mean > 0.0:
            start = t - mean * dt if mean < 1.0 else k * dt
        if start is not None and mean < 1.0 and t - dt > start:
            end = t - (1.0 - mean) * dt
            break
    return start, end


@pytest.mark.parametrize("duty", [0.2, 0.5, 0.8])
def test_burst_starts_with_the_on_time_or_after_the_off_time(duty):
    f = 100.0
    s_on, e_on = _first_on_interval(1.0, duty, f)
    assert s_on == pytest.approx(0.0, abs=1e-9)
    assert e_on == pytest.approx(duty / f, abs=2e-6)             # on first, for d/f
    s_off, e_off = _first_on_interval(0.0, duty, f)
    assert s_off == pytest.approx((1.0 - duty) / f, abs=2e-6)   # a (1-d)/f dead time first
    assert e_off - s_off == pytest.approx(duty / f, abs=2e-6)


def test_default_is_on_and_off_is_still_available():
    assert FIELD_BY_KEY["pwm.start_phase"].default == "on"
    assert FIELD_BY_KEY["pwm.start_phase"].choices == ("on", "off")
    with pytest.raises(ConfigError, match="pwm.start_phase"):
        pamtune.load_params("thesis-table1", {"pwm.start_phase": "random"})


def test_kernel_follows_the_start_phase():
    # kp = 25 /m on a 20 mm step commands duty 0.5 while the mass has not moved
    kw = dict(kp=25.0, ki=0.0, kd=0.0, duration_s=0.012, record=1)
    on = simulate(pamtune.load_params("thesis-table1"), **kw)
    off = simulate(pamtune.load_params("thesis-table1", {"pwm.start_phase": "off"}), **kw)
    t, a_on, a_off = on.t, on.signals["fill_valve"], off.signals["fill_valve"]
    assert np.all(np.abs(on.signals["u"][:50] - 0.5) < 5e-3) and np.all(np.abs(off.signals["u"][:50] - 0.5) < 5e-3)
    assert a_on[0] > 0.0                                   # the valve opens in the first step
    assert np.all(a_off[t < 0.005 - 1e-9] == 0.0)          # closed for the (1 - d)/f = 5 ms off-time
    assert a_off[np.searchsorted(t, 0.0055)] > 0.0
    assert on.metrics["iae"] < off.metrics["iae"]
