"""PWM of the on/off valves as a charging capacitor (thesis section 6.3, eq. 6.7-6.10).

A PWM signal of modulation frequency ``f_mod`` [Hz] (eq. 6.8: ``f_mod = 1/T``) and duty cycle
``d_c`` (eq. 6.7: ``d_c = t_on f_mod``) is produced by a capacitor whose charge ``q`` rises from 0
to 1 at the rate ``f_mod/d_c`` while the output is on (eq. 6.9) and ``f_mod/(1 - d_c)`` while it is
off (eq. 6.10); each time the charge is full the output toggles and the charge restarts. With a
constant duty this gives ``t_on = d_c/f_mod`` and ``t_off = (1-d_c)/f_mod``; when the controller
changes the duty mid-period the remaining charge is spent at the new rate, as in the thesis.
Duty 0 and 1 are held off and on (the printed rates would be infinite).

Start phase: the thesis does not say which phase a burst (t = 0, or a duty leaving 0) starts
with. ``pwm.start_phase = "on"`` (the default) starts with the on-time, as edge-aligned PWM
peripherals do (STM32 PWM mode 1, TI eHRPWM under Linux's pwm-tiehrpwm: output high from counter
zero to the compare value, so every period begins on); ``"off"`` starts with the off-time, which
delays every burst by ``(1 - d)/f`` (pamtune's behaviour before issue 10). While the duty is 0 the
capacitor rests empty in the start phase (``on_idle``).
"""
from __future__ import annotations

import math

from ._jit import physics

#: Duty cycles closer than this to 0 or 1 are treated as fully off / on.
DUTY_EPS = 1e-9


@physics
def pwm_step(q, on, duty, f_mod, dt, on_idle):
    """Advance the PWM capacitor by ``dt``.

    Parameters
    ----------
    q : float
        Charge in [0, 1).
    on : float
        Output state (1.0 on, 0.0 off).
    duty : float
        Duty cycle in [0, 1] (clipped).
    f_mod : float
        Modulation frequency [Hz].
    dt : float
        Step [s].
    on_idle : float
        State while the duty is 0, i.e. the phase the next burst starts with: 1.0 = on-phase
        first, 0.0 = off-phase first (``pwm.start_phase``).

    Returns
    -------
    (float, float, float)
        The new charge, the new output state, and the output's mean over the step.

    Notes
    -----
    A toggle inside the step is located exactly (the charge rises linearly), and the mean output
    over the step is returned so that the valve sees the right on-time: without this, switching
    instants are rounded to the step and the simulation converges only to first order in ``dt``
    (at the thesis's dt = 1e-4 s that is an IAE error of several per cent). At most one toggle per
    step is resolved (a PWM period is many steps long unless the duty is within ``f_mod dt`` of 0
    or 1). Written without branches (conditions become 0/1 factors) so that the simulator's lane
    loop vectorises.
    """
    fdt = f_mod * dt
    return pwm_step_r(q, on, duty, fdt, 1.0 / fdt, on_idle)


@physics
def pwm_step_r(q, on, duty, fdt, inv_fdt, on_idle):
    """:func:`pwm_step` with the per-instance constants ``fdt = f_mod dt`` and ``inv_fdt =
    1/(f_mod dt)`` precomputed, and one division per step: the charge advanced over the step is
    ``rate dt = fdt / a`` with ``a`` the duty of the current phase (``d`` on, ``1 - d`` off), and
    both phases' ``fdt/a`` come from the one reciprocal ``1/(a_on a_off)``.
    """
    d = min(max(duty, 0.0), 1.0)
    # eq. 6.9 (on) and 6.10 (off): the charge gained over the step is f_mod dt / a_on (a_off)
    a_on = max(d, DUTY_EPS)
    a_off = max(1.0 - d, DUTY_EPS)
    r = fdt / (a_on * a_off)
    adv_on = a_off * r                                      # f_mod dt / a_on
    adv_off = a_on * r                                      # f_mod dt / a_off
    is_on = on > 0.5                                        # on is 1.0 or 0.0
    adv = adv_on if is_on else adv_off                      # rate dt
    adv_next = adv_off if is_on else adv_on                 # rate_next dt
    a_cur = a_on if is_on else a_off
    qn = q + adv
    full = (qn >= 1.0) * 1.0
    theta = min(max((1.0 - q) * a_cur * inv_fdt, 0.0), 1.0)   # fraction of the step before the toggle
    q_after = min((1.0 - theta) * adv_next, 1.0 - 1e-12)
    q = full * q_after + (1.0 - full) * qn
    on_new = on + full * (1.0 - 2.0 * on)
    mean = full * (theta * on + (1.0 - theta) * on_new) + (1.0 - full) * on
    # duty 0 and 1: hold off / on; at duty 0 the state waits, empty, in the start phase
    modulating = (d > DUTY_EPS) * (d < 1.0 - DUTY_EPS) * 1.0
    held = (d >= 1.0 - DUTY_EPS) * 1.0
    idle = (d <= DUTY_EPS) * 1.0
    return q * modulating, on_new * modulating + held + idle * on_idle, mean * modulating + held


@physics
def valve_filter(switching_time, dt):
    """Coefficients of the valves' first-order opening over one step ``dt`` [s] with time constant
    ``switching_time`` [s] (0 = instantaneous), exact for a command held over the step.

    Returns
    -------
    (float, float)
        ``k = 1 - exp(-dt/tau)`` (the end-of-step update) and ``kbar = k tau/dt`` (the step-mean
        weight); ``(1, 0)`` for ``tau = 0``.
    """
    tau = max(switching_time, 0.0)
    k = 1.0 - math.exp(-dt / max(tau, 1e-300))
    return k, k * tau / dt


@physics
def valve_opening_step(a, command, k, kbar):
    """Advance a valve's opening fraction ``a`` towards ``command`` (the PWM output's mean over the
    step) with the coefficients of :func:`valve_filter`. The MHJ10's switching time is not verified:
    it is a parameter (default 1 ms).

    Returns
    -------
    (float, float)
        The opening at the end of the step and its mean over the step (what the flow sees).
    """
    return a + (command - a) * k, command + (a - command) * kbar
