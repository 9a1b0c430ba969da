"""PID controller (thesis eq. 6.12-6.14).

``u = Kp e + Ki integral(e) + Kd de/dt`` with ``e = sp - y`` (eq. 6.13), computed at the
controller's own sample rate with the measured sample interval ``dt``. Options:

* output saturation at ``+-u_lim`` (a PWM duty: positive drives the fill valve, negative the
  exhaust valve);
* anti-windup by clamping (conditional integration): the integral is frozen while the output is
  saturated and the error would drive it further into saturation;
* derivative on the error (eq. 6.12, default) or on the measurement (no set-point kick);
* the thesis's exponential correction (eq. 6.14, ``u_c = e^{u_PID}``). As printed, ``e^u`` is
  always positive and equals 1 at ``u = 0``, so it cannot command the exhaust valve nor rest at
  zero flow. pamtune reads it as ``u_c = e^{u} - 1``: zero at zero, the exponential shape the
  thesis wanted for the fill side, and it saturates smoothly at -1 (full exhaust) for large
  negative ``u``.

:func:`pid_update` is the single definition; the numba kernels compile it and :class:`PID`
calls it from Python (the bench runs that).
"""
from __future__ import annotations

import math

from ..models._jit import physics

CORRECTION_NONE = 0
CORRECTION_EXP = 1
CORRECTIONS = {"none": CORRECTION_NONE, "exp": CORRECTION_EXP}


@physics
def correction(u, mode):
    """Output correction of eq. 6.14 in pamtune's reading: ``exp(u) - 1`` if ``mode`` is
    :data:`CORRECTION_EXP`, else ``u``. The argument is capped at 50 to avoid overflow."""
    if mode == CORRECTION_EXP:
        return math.exp(min(u, 50.0)) - 1.0
    return u


@physics
def pid_update(e, y, e_prev, y_prev, integ, dt, kp, ki, kd, u_lim, anti_windup, d_on_meas, first, corr):
    """One PID sample.

    Parameters
    ----------
    e, y : float
        Current error ``sp - y`` and measurement.
    e_prev, y_prev : float
        Error and measurement at the previous sample.
    integ : float
        Integral of the error so far.
    dt : float
        Time since the previous sample [s] (measured on the bench).
    kp, ki, kd : float
        Gains.
    u_lim : float
        Output saturation (``|u| <= u_lim``).
    anti_windup : bool
        Clamp the integral while saturated.
    d_on_meas : bool
        Derivative on the measurement instead of the error.
    first : bool
        First sample: no derivative term (no history yet).
    corr : int
        Output correction mode (:data:`CORRECTIONS`).

    Returns
    -------
    (float, float)
        Saturated output ``u`` and the new integral.
    """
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


class PID:
    """Stateful PID for real-time loops (the bench server), fed the measured ``dt``.

    Parameters
    ----------
    kp, ki, kd : float
        Gains.
    u_lim : float
        Output saturation.
    anti_windup : {"clamp", "none"}
    derivative : {"error", "measurement"}
    correction : {"none", "exp"}
    """

    def __init__(self, kp: float, ki: float, kd: float, u_lim: float = 1.0, anti_windup: str = "clamp",
                 derivative: str = "error", correction: str = "none"):
        self.kp, self.ki, self.kd, self.u_lim = float(kp), float(ki), float(kd), float(u_lim)
        self.anti_windup = anti_windup == "clamp"
        self.d_on_meas = derivative == "measurement"
        self.corr = CORRECTIONS[correction]
        self.reset()

    def reset(self) -> None:
        """Forget the integral and the history."""
        self.integ = 0.0
        self.e_prev = 0.0
        self.y_prev = 0.0
        self.first = True

    def update(self, setpoint: float, y: float, dt: float) -> float:
        """Return the saturated output for measurement ``y`` taken ``dt`` seconds after the last."""
        e = setpoint - y
        u, self.integ = pid_update(e, y, self.e_prev, self.y_prev, self.integ, dt, self.kp, self.ki, self.kd,
                                   self.u_lim, self.anti_windup, self.d_on_meas, self.first, self.corr)
        self.e_prev, self.y_prev, self.first = e, y, False
        return u
