"""PWM of the on/off valves as a charging capacitor (thesis section 6.3, eq. 6.7-6.10).

A PWM signal of modulation frequency ``f_mod`` [Hz] (eq. 6.8: ``f_mod = 1/T``) and duty cycle
``d_c`` (eq. 6.7: ``d_c = t_on f_mod``) is produced by a capacitor whose charge ``q`` rises from 0
to 1 at the rate ``f_mod/d_c`` while the output is on (eq. 6.9) and ``f_mod/(1 - d_c)`` while it is
off (eq. 6.10); each time the charge is full the output toggles and the charge restarts. With a
constant duty this gives ``t_on = d_c/f_mod`` and ``t_off = (1-d_c)/f_mod``; when the controller
changes the duty mid-period the remaining charge is spent at the new rate, as in the thesis.
Duty 0 and 1 are held off and on (the printed rates would be infinite).
"""
from __future__ import annotations

from ._jit import physics

#: Duty cycles closer than this to 0 or 1 are treated as fully off / on.
DUTY_EPS = 1e-9


@physics
def pwm_step(q, on, duty, f_mod, dt):
    """Advance the PWM capacitor by ``dt`` [s].

    Parameters
    ----------
    q : float
        Capacitor charge in [0, 1).
    on : float
        Output state, 1.0 (on) or 0.0 (off).
    duty : float
        Commanded duty cycle, clipped to [0, 1].
    f_mod : float
        Modulation frequency [Hz].
    dt : float
        Time step [s].

    Returns
    -------
    (float, float)
        The new charge and output state.

    Notes
    -----
    Written without branches (conditions become 0/1 factors) so that the simulator's lane loop
    vectorises.
    """
    d = min(max(duty, 0.0), 1.0)
    # eq. 6.9 (on) and 6.10 (off) charging rates
    rate = on * (f_mod / max(d, DUTY_EPS)) + (1.0 - on) * (f_mod / max(1.0 - d, DUTY_EPS))
    q = q + rate * dt
    full = (q >= 1.0) * 1.0
    q = q - full
    on = on + full * (1.0 - 2.0 * on)
    # duty 0 and 1: hold off / on
    modulating = (d > DUTY_EPS) * (d < 1.0 - DUTY_EPS) * 1.0
    return q * modulating, on * modulating + (d >= 1.0 - DUTY_EPS) * 1.0


@physics
def valve_opening_step(a, on, switching_time, dt):
    """First-order opening of a valve towards its command ``on`` with time constant
    ``switching_time`` [s] (0 = instantaneous). The MHJ10's switching time is not verified:
    it is a parameter (default 1 ms)."""
    k = min(dt / max(switching_time, 1e-300), 1.0)
    return a + (on - a) * k
