"""PID controller (thesis eq. 6.12-6.14).

``u = Kp e + Ki integral(e) + Kd de/dt`` with ``e = sp - y`` (eq. 6.13), computed at the
controller's own sample rate with the measured sample interval ``dt``. Options:

* output saturation at ``+-u_lim`` (a PWM duty: positive drives the fill valve, negative the
  exhaust valve);
* anti-windup by clamping (conditional integration): the integral is frozen while the output is
  saturated and the error would drive it further into saturation;
* derivative on the error (eq. 6.12, default) or on the measurement (no set-point kick);
* an optional first-order derivative filter (time constant ``controller.derivative_filter_s``,
  0 = none, the default) and set-point weighting of the proportional term
  (``controller.setpoint_weight`` b, default 1), both per instance like the gains;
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
def pid_update(e, ep, y, e_prev, y_prev, integ, d_prev, dt, kp, ki, kd, tf, u_lim, anti_windup, d_on_meas, first,
               corr):
    """One PID sample.

    ``u = kp ep + ki integral(e) + kd D`` with ``ep = b sp - y`` (set-point weighting; ``ep = e``
    at ``b = 1``) and ``D`` the derivative of the error (or of ``-y``), filtered by
    ``1 / (1 + tf s)`` discretised by backward Euler: ``D_k = a D_{k-1} + (1 - a) (x_k - x_{k-1})/dt``
    with ``a = tf / (tf + dt)``. ``tf = 0`` is the unfiltered derivative of eq. 6.12, exactly.

    Parameters
    ----------
    e, ep, y : float
        Current error ``sp - y``, proportional error ``b sp - y`` and measurement.
    e_prev, y_prev : float
        Error and measurement at the previous sample.
    integ : float
        Integral of the error so far.
    d_prev : float
        Filtered derivative at the previous sample (0 before the first).
    dt : float
        Time since the previous sample [s] (measured on the bench).
    kp, ki, kd : float
        Gains.
    tf : float
        Derivative filter time constant [s] (0 = unfiltered).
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
    (float, float, float)
        Saturated output ``u``, the new integral and the new filtered derivative.
    """
    no_history = first | (dt <= 0.0)
    h = 1.0 if no_history else dt   # no division by zero on the branch that is not taken
    d_raw = -(y - y_prev) / h if d_on_meas else (e - e_prev) / h
    return _pid_output(e, ep, d_raw, no_history, integ, d_prev, dt, derivative_filter_coefficient(tf, dt), kp, ki, kd,
                       u_lim, anti_windup, corr)


@physics
def derivative_filter_coefficient(tf, dt):
    """``a = tf / (tf + dt)`` of :func:`pid_update`'s derivative filter (0 when unfiltered,
    ``tf <= 0``): a per-instance constant where the sample interval is fixed."""
    return tf / (tf + dt) if tf > 0.0 else 0.0


@physics
def pid_update_r(e, ep, y, e_prev, y_prev, integ, d_prev, dt, inv_dt, a, kp, ki, kd, u_lim, anti_windup, d_on_meas,
                 first, corr):
    """:func:`pid_update` for a fixed sample interval ``dt``, with ``inv_dt = 1/dt`` and the filter
    coefficient ``a = derivative_filter_coefficient(tf, dt)`` precomputed (no division per sample;
    the derivative is ``x * inv_dt`` instead of ``x / dt``, equal to rounding)."""
    no_history = first | (dt <= 0.0)
    d_raw = -(y - y_prev) * inv_dt if d_on_meas else (e - e_prev) * inv_dt
    return _pid_output(e, ep, d_raw, no_history, integ, d_prev, dt, a, kp, ki, kd, u_lim, anti_windup, corr)


@physics
def _pid_output(e, ep, d_raw, no_history, integ, d_prev, dt, a, kp, ki, kd, u_lim, anti_windup, corr):
    """The rest of a PID sample from the raw derivative: filter, integral, output, saturation and
    anti-windup (see :func:`pid_update`)."""
    # written as selects combined with bitwise & / | (no short-circuit branches) so that the
    # simulator's lane loops stay branch-free; the results are those of the if/else form
    d_raw = 0.0 if no_history else d_raw
    filtered = a > 0.0
    d = a * d_prev + (1.0 - a) * d_raw if filtered else d_raw
    new_integ = integ + e * dt
    u = correction(kp * ep + ki * new_integ + kd * d, corr)
    saturated = (u > u_lim) | (u < -u_lim)
    clamp = saturated & anti_windup & ((u > 0.0) == (e > 0.0))
    new_integ = integ if clamp else new_integ
    u = correction(kp * ep + ki * integ + kd * d, corr) if clamp else u
    u = min(max(u, -u_lim), u_lim) if saturated else u
    return u, new_integ, d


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
    derivative_filter_s : float
        Derivative filter time constant [s] (0 = unfiltered; see :func:`pid_update`).
    setpoint_weight : float
        Set-point weight ``b`` of the proportional term (1 = ``kp e``).
    """

    def __init__(self, kp: float, ki: float, kd: float, u_lim: float = 1.0, anti_windup: str = "clamp",
                 derivative: str = "error", correction: str = "none", derivative_filter_s: float = 0.0,
                 setpoint_weight: float = 1.0):
        self.kp, self.ki, self.kd, self.u_lim = float(kp), float(ki), float(kd), float(u_lim)
        self.tf, self.b = float(derivative_filter_s), float(setpoint_weight)
        self.anti_windup = anti_windup == "clamp"
        self.d_on_meas = derivative == "measurement"
        self.corr = CORRECTIONS[correction]
        self.reset()

    def reset(self) -> None:
        """Forget the integral and the history."""
        self.integ = 0.0
        self.e_prev = 0.0
        self.y_prev = 0.0
        self.d = 0.0
        self.first = True

    def update(self, setpoint: float, y: float, dt: float) -> float:
        """Return the saturated output for measurement ``y`` taken ``dt`` seconds after the last."""
        e = setpoint - y
        u, self.integ, self.d = pid_update(e, self.b * setpoint - y, y, self.e_prev, self.y_prev, self.integ, self.d,
                                           dt, self.kp, self.ki, self.kd, self.tf, self.u_lim, self.anti_windup,
                                           self.d_on_meas, self.first, self.corr)
        self.e_prev, self.y_prev, self.first = e, y, False
        return u
