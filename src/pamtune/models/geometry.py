"""McKibben muscle geometry for a cylindrical bladder (thesis section 3.2, eq. 3.6-3.9).

A braid thread of unrolled length ``L`` [m] winds ``n`` turns around the bladder; the muscle
length ``l`` [m] and the diameter ``D`` [m] are the legs of the right triangle whose hypotenuse
is the thread: ``L**2 = (pi*D*n)**2 + l**2``.

All functions accept scalars or NumPy arrays and are compiled into the simulator kernels as is.
"""
from __future__ import annotations

from ._jit import physics

import numpy as np

PI = 3.141592653589793


@physics
def diameter(l, L, n):
    """Bladder diameter D(l) [m], eq. 3.7: ``D = sqrt((L^2 - l^2) / (pi^2 n^2))``.

    Parameters
    ----------
    l : float or ndarray
        Muscle length [m], ``0 < l < L``.
    L : float
        Unrolled braid-thread length [m].
    n : float
        Number of turns of one thread around the muscle [-].
    """
    return np.sqrt((L * L - l * l) / (PI * PI * n * n))


@physics
def turns_factor(n):
    """``1 / (4 pi n^2)`` [-], the factor of eq. 3.8-3.10 that depends on the turns only.

    A per-instance constant: simulators compute it once per instance (in a plant's ``derive``) and
    pass it to the ``*_k`` forms below, so that no step divides by it."""
    return 1.0 / (4.0 * PI * n * n)


@physics
def volume_k(l, L, k_n):
    """Chamber volume V(l) [m^3], eq. 3.8, with ``k_n = turns_factor(n) = 1/(4 pi n^2)``:
    ``V = l (L^2 - l^2) k_n``."""
    return l * (L * L - l * l) * k_n


@physics
def volume(l, L, n):
    """Chamber volume V(l) [m^3], eq. 3.8: ``V = l (L^2 - l^2) / (4 pi n^2)`` (:func:`volume_k`)."""
    return volume_k(l, L, turns_factor(n))


@physics
def dvolume_dl_k(l, L, k_n):
    """Derivative dV/dl [m^2], eq. 3.9, with ``k_n = turns_factor(n)``: ``(L^2 - 3 l^2) k_n``.

    Negative for ``l > L/sqrt(3)``: the volume grows as the muscle shortens, which is why a
    pressurised muscle pulls.
    """
    return (L * L - 3.0 * l * l) * k_n


@physics
def dvolume_dl(l, L, n):
    """Derivative dV/dl [m^2], eq. 3.9: ``(L^2 - 3 l^2) / (4 pi n^2)`` (:func:`dvolume_dl_k`)."""
    return dvolume_dl_k(l, L, turns_factor(n))


@physics
def braid_angle(l, L):
    """Braid angle theta [rad] between a thread and the muscle axis: ``cos(theta) = l / L``."""
    return np.arccos(l / L)


@physics
def zero_force_length(L):
    """Length [m] at which the pressure-driven tension vanishes, ``L / sqrt(3)``
    (braid angle 54.74 deg; the muscle's maximum contraction)."""
    return L / np.sqrt(3.0)


@physics
def max_contraction(l_rest, L):
    """Maximum contraction ratio ``1 - (L/sqrt(3)) / l_rest`` [-] of an ideal muscle."""
    return 1.0 - zero_force_length(L) / l_rest
