"""Muscle tension: ideal McKibben force (eq. 3.10), braid stiffness (eq. 6.1, sign fixed) and
dashpot (section 6.1).

Sign convention
---------------
pamtune uses **tension positive**: a muscle that pulls on its load has ``T > 0``. The thesis
writes eq. 3.10 as ``F_m = dP (L^2 - 3 l^2) / (4 pi n^2)``, which is *negative* when the muscle
pulls (``l > L/sqrt(3)``), and compensates with ``-F_m`` in eq. 6.11. In tension-positive form:

    T_pressure = dP (3 l^2 - L^2) / (4 pi n^2) = -dP dV/dl

Eq. 6.1 as printed adds ``+k_b (l - l_rest)`` to the thesis's (pulling-negative) ``F_m``; for a
stretched muscle (``l > l_rest``) that term is positive, i.e. it *pushes*, which would make the
braid help the load stretch the muscle further. A braid that has reached its saturation angle
resists further stretching, so in tension-positive form the braid term is
``+k_b max(l - l_rest, 0)``: a stretched muscle pulls back. ``tests/test_models.py`` checks this.
"""
from __future__ import annotations

from ._jit import physics

import numpy as np

from .geometry import dvolume_dl_k, turns_factor


@physics
def pressure_tension(dP, l, L, n):
    """Pressure-driven tension [N] of the ideal cylindrical muscle (eq. 3.10, tension positive).

    Parameters
    ----------
    dP : float or ndarray
        Gauge pressure ``P_int - P_ext`` [Pa].
    l : float or ndarray
        Muscle length [m].
    L, n : float
        Braid-thread length [m] and turns [-].

    Returns
    -------
    float or ndarray
        ``dP (3 l^2 - L^2) / (4 pi n^2)``; zero at ``l = L/sqrt(3)``, negative below it (an ideal
        muscle shorter than that would push, which a real braid cannot: the simulator clamps
        tension at zero, see :func:`tension`).
    """
    return pressure_tension_k(dP, l, L, turns_factor(n))


@physics
def pressure_tension_k(dP, l, L, k_n):
    """:func:`pressure_tension` with ``k_n = turns_factor(n) = 1/(4 pi n^2)`` precomputed:
    ``-dP dV/dl``."""
    return -dP * dvolume_dl_k(l, L, k_n)


@physics
def braid_tension(l, l_rest, k_braid):
    """Restoring tension [N] of the braid stretched beyond its rest length (eq. 6.1 with the sign
    fixed): ``k_braid * max(l - l_rest, 0)``."""
    return k_braid * np.maximum(l - l_rest, 0.0)


@physics
def dashpot_tension(l_dot, c):
    """Tension [N] of the dashpot in parallel with the muscle (fig. 33): ``c * dl/dt``.

    It resists elongation (``l_dot > 0`` raises the tension) and shortening alike.
    """
    return c * l_dot


@physics
def tension(dP, l, l_dot, L, n, l_rest, k_braid, c):
    """Total muscle tension [N], tension positive (thesis F_mk of section 6.1).

    The pressure and braid parts are clamped at zero (a braided sleeve cannot push); the dashpot
    acts on top. ``T = max(pressure_tension + braid_tension, 0) + dashpot_tension``.
    """
    return tension_k(dP, l, l_dot, L, turns_factor(n), l_rest, k_braid, c)


@physics
def tension_k(dP, l, l_dot, L, k_n, l_rest, k_braid, c):
    """:func:`tension` with ``k_n = turns_factor(n) = 1/(4 pi n^2)`` precomputed (a per-instance
    constant of the simulators)."""
    static = np.maximum(pressure_tension_k(dP, l, L, k_n) + braid_tension(l, l_rest, k_braid), 0.0)
    return static + dashpot_tension(l_dot, c)
