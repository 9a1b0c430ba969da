"""Proportional pressure regulator: static characteristic and step dynamics.

A 0-10 V command ``u`` sets a proportional pressure regulator (rig A of ``docs/real_rigs.md``).
Two parts, each defined once here:

static characteristic (:func:`regulator_setpoint`)
    a dead band below ``u_dead`` (the output stays at 0), then a straight line of slope
    ``gain`` [Pa/V], saturated at ``p_max`` [Pa]: ``p_set = clip(gain (u - u_dead), 0, p_max)``.
dynamics (:func:`regulator_step`, :func:`regulator_step_response`)
    the normalised step response is a dead time plus a double exponential, with different
    constants when the pressure rises (filling) and falls (venting)::

        y(t) = 0                                               t < theta
        y(t) = 1 - w exp(-(t-theta)/tau_f) - (1-w) exp(-(t-theta)/tau_s)   t >= theta

    A single first-order lag is the special case ``w = 1``. In a simulation the response is the
    sum of two first-order states (weights ``w`` and ``1 - w``) that both follow the delayed
    set-point; the branch (up or down) is chosen per step from the sign of ``target - p``.

The dead time itself is a delay of the command, applied by the simulator (it needs the command's
history); :func:`regulator_step_response` is the closed form used by tests and by the settling-time
check.
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import physics


@physics
def regulator_setpoint(u, u_dead, gain, p_max):
    """Static output [Pa gauge] for command ``u`` [V]: ``clip(gain (u - u_dead), 0, p_max)``.

    Parameters
    ----------
    u : float or ndarray
        Command [V].
    u_dead : float
        End of the dead band [V] (no output below it).
    gain : float
        Slope [Pa/V] above the dead band.
    p_max : float
        Saturation [Pa gauge].
    """
    return np.minimum(np.maximum(gain * (u - u_dead), 0.0), p_max)


@physics
def first_order_step(x, target, tau, dt):
    """Exact update of ``x' = (target - x)/tau`` over ``dt`` with ``target`` held; ``tau = 0`` jumps."""
    k = 1.0 - math.exp(-dt / max(tau, 1e-300))
    return x + (target - x) * k


@physics
def regulator_step(xf, xs, p, target, dt, tf_up, ts_up, w_up, tf_dn, ts_dn, w_dn):
    """Advance the regulator's two lag states by ``dt`` towards the (already delayed) ``target``.

    Parameters
    ----------
    xf, xs : float
        Fast and slow states [Pa].
    p : float
        Present output [Pa] (``w xf + (1-w) xs`` of the last step); decides the branch.
    target : float
        Set-point the regulator is driving to [Pa].
    dt : float
        Step [s].
    tf_up, ts_up, w_up : float
        Fast and slow time constants [s] and fast weight [-] while filling.
    tf_dn, ts_dn, w_dn : float
        The same while venting.

    Returns
    -------
    (float, float, float)
        New fast state, slow state and output pressure [Pa].
    """
    up = target >= p
    tf = tf_up if up else tf_dn
    ts = ts_up if up else ts_dn
    w = w_up if up else w_dn
    xf = first_order_step(xf, target, tf, dt)
    xs = first_order_step(xs, target, ts, dt)
    return xf, xs, w * xf + (1.0 - w) * xs


def regulator_step_response(t, theta, tau_f, tau_s, w):
    """Normalised step response ``y(t)`` [-]: dead time ``theta`` then a double exponential
    (the closed form of :func:`regulator_step` for one branch)."""
    t = np.asarray(t, dtype=float)
    tt = np.maximum(t - theta, 0.0)
    y = 1.0 - w * np.exp(-tt / tau_f) - (1.0 - w) * np.exp(-tt / max(tau_s, 1e-300))
    return np.where(t >= theta, y, 0.0)


SETTLING_RULES = ("rate", "final", "deviation")


def settling_time_reading(t, y, rule="rate", window=10, band=0.005):
    """Settling time [s] of a sampled reading ``y`` after a step at ``t[0]``, as a settle detector
    with a ``window``-sample trailing moving average ``ma`` and a tolerance ``band`` (units of ``y``)
    reads it. ``nan`` if the rule never holds.

    ``rule``:

    ``"rate"`` (online: what a detector that cannot know the final value can test)
        the first sample at which ``|ma[k] - ma[k-1]| <= band``, once the detector is armed: armed
        at the first sample where the moving average has moved by more than ``band`` in one sample
        (so that a dead time before the response does not count as settled);
    ``"final"`` (offline, the textbook settling time)
        the time after which ``|ma - ma[-1]| <= band`` for good (``ma[-1]``: the last sample's
        moving average, the final value of a long enough record);
    ``"deviation"`` (online)
        the first sample, after ``window`` samples, at which ``|y[k] - ma[k]| <= band``.

    The moving average over the first ``window - 1`` samples averages the samples there are.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if rule not in SETTLING_RULES:
        raise ValueError(f"rule {rule!r}: one of {', '.join(SETTLING_RULES)}")
    c = np.cumsum(np.concatenate([[0.0], y]))
    k = np.arange(1, len(y) + 1)
    lo = np.maximum(k - int(window), 0)
    ma = (c[k] - c[lo]) / (k - lo)
    if rule == "final":
        return settling_time(t, ma, ma[-1], band)
    if rule == "deviation":
        ok = np.nonzero(np.abs(y - ma)[window:] <= band)[0]
        return float(t[window + ok[0]]) if ok.size else math.nan
    d = np.abs(np.diff(ma))
    armed = np.nonzero(d > band)[0]
    if not armed.size:
        return math.nan
    ok = np.nonzero(d[armed[0]:] <= band)[0]
    return float(t[armed[0] + ok[0] + 1]) if ok.size else math.nan


def settling_time(t, y, final, band):
    """First time after which ``|y - final| <= band`` for good [s] (``nan`` if never)."""
    t = np.asarray(t, float)
    out = np.abs(np.asarray(y, float) - final) > band
    if not out.any():
        return float(t[0])
    last = int(np.nonzero(out)[0][-1])
    return float(t[last + 1]) if last + 1 < len(t) else float("nan")
