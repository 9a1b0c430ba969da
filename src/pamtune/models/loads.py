"""Loads driven by the muscle, written as one generalised 1-DoF template.

Both loads of the thesis are ``M q'' = r T - k (q - q_s) - c_q q' - g`` with the muscle length
``l = l_ref - r (q - q_ref)``:

mass-spring (section 6.4, eq. 6.11)
    ``q = z`` the mass height [m], up positive; ``M = m``, ``r = 1``, ``k`` the spring constant,
    ``q_s = 0`` (the spring is at rest at z = 0, Table 1), ``c_q = 0`` (the damping c is the
    muscle's dashpot), ``g = m g``. With the tension-positive ``T = -F_m`` this is exactly
    ``-F_m - c z' - m g - k z = m z''``.
arm (the angular bench of fig. 30, geometry chosen by pamtune, see ``thesis-arm``)
    ``q = theta`` the joint angle [rad]; the muscle pulls a cable round a pulley of radius ``r``
    [m] on the joint, so contraction raises the angle; a torsion return spring ``k`` [N m/rad]
    with rest angle ``q_s``; joint viscous friction ``c_q``; the arm moves in a horizontal plane,
    so ``g = 0``; ``M`` the arm's inertia about the joint [kg m^2].
"""
from __future__ import annotations

from ._jit import physics

LOAD_MASS_SPRING = 0
LOAD_ARM = 1
LOADS = {"mass_spring": LOAD_MASS_SPRING, "arm": LOAD_ARM}


@physics
def muscle_length(q, l_ref, r, q_ref):
    """Muscle length [m] at load coordinate ``q``: ``l = l_ref - r (q - q_ref)``."""
    return l_ref - r * (q - q_ref)


@physics
def acceleration(T, q, q_dot, M, r, k, q_s, c_q, g):
    """Generalised acceleration ``q''`` of the load (eq. 6.11 for the mass-spring).

    Parameters
    ----------
    T : float
        Muscle tension [N] (tension positive, dashpot included).
    q, q_dot : float
        Load coordinate and its rate (m and m/s, or rad and rad/s).
    M : float
        Mass [kg] or inertia [kg m^2].
    r : float
        Transmission: 1 for the mass-spring, pulley radius [m] for the arm.
    k, q_s : float
        Return spring constant and its rest coordinate.
    c_q : float
        Viscous friction on the load coordinate.
    g : float
        Constant load (m g [N] for the mass-spring, 0 for the horizontal arm).
    """
    return acceleration_r(T, q, q_dot, 1.0 / M, r, k, q_s, c_q, g)


@physics
def acceleration_r(T, q, q_dot, inv_M, r, k, q_s, c_q, g):
    """:func:`acceleration` with ``inv_M = 1/M`` precomputed (a per-instance constant)."""
    return (r * T - k * (q - q_s) - c_q * q_dot - g) * inv_M
