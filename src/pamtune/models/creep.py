"""Stroke creep of a muscle after a pressure step: a branch-wise first-order relaxation.

After a step of the equilibrium stroke ``s_eq`` a muscle moves most of the way at once and then
creeps: ``s(t) = s_eq - a (s_eq - s_0) exp(-t / tau)`` after a step from ``s_0``, i.e. a fraction
``a`` of the step arrives with time constant ``tau``; rig A's authors fitted ``a`` and ``tau``
separately for rising (up) and falling (down) strokes. In a simulation the creeping part is a
state ``c`` that follows ``s_eq`` with time constant ``tau`` and the output is
``s = (1 - a) s_eq + a c`` (:func:`creep_step`); the branch is chosen from the sign of ``s_eq - c``.
"""
from __future__ import annotations

from ._jit import physics
from .regulator import first_order_step


@physics
def creep_step(c, s_eq, dt, a_up, tau_up, a_dn, tau_dn):
    """Advance the creep state ``c`` [m] by ``dt`` towards ``s_eq`` [m].

    Returns
    -------
    (float, float)
        The new state and the creeping stroke ``(1 - a) s_eq + a c`` [m].
    """
    up = s_eq >= c
    a = a_up if up else a_dn
    tau = tau_up if up else tau_dn
    c = first_order_step(c, s_eq, tau, dt)
    return c, (1.0 - a) * s_eq + a * c
