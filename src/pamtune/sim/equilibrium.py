"""Static equilibria of the muscle and its load."""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from ..errors import ConfigError
from ..models import gas, geometry
from ..models.loads import acceleration, muscle_length
from ..models.muscle import tension
from ..params import ParameterSet
from . import kernel as K


def _net_force(P: np.ndarray, q: float, gauge: float) -> float:
    l = muscle_length(q, P[K.I_L_INIT], P[K.I_RQ], P[K.I_QREF])
    T = tension(gauge, l, 0.0, P[K.I_THREAD], P[K.I_TURNS], P[K.I_L_REST], P[K.I_KB], 0.0)
    return acceleration(T, q, 0.0, P[K.I_M], P[K.I_RQ], P[K.I_KQ], P[K.I_QS], P[K.I_CQ], P[K.I_G]) * P[K.I_M]


def _q_range(P: np.ndarray) -> tuple[float, float]:
    """Coordinates where the muscle is just below its thread length and at L/sqrt(3)."""
    L = P[K.I_THREAD]
    l_hi = L * (1 - 1e-6)
    l_lo = L / math.sqrt(3.0) * (1 - 1e-3)
    q_at = lambda l: P[K.I_QREF] + (P[K.I_L_INIT] - l) / P[K.I_RQ]  # noqa: E731
    return q_at(l_hi), q_at(l_lo)


def equilibrium_coordinate(P: np.ndarray, gauge_pressure: float) -> float:
    """Rest coordinate [m or rad] of a packed instance at a fixed muscle gauge pressure [Pa]."""
    a, b = _q_range(P)
    fa, fb = _net_force(P, a, gauge_pressure), _net_force(P, b, gauge_pressure)
    if fa * fb > 0:
        raise ConfigError("gauge_pressure", gauge_pressure,
                          "a pressure at which the muscle can balance the load between l = L and l = L/sqrt(3)")
    return brentq(lambda q: _net_force(P, q, gauge_pressure), a, b, xtol=1e-13, rtol=1e-13, maxiter=500)


def static_equilibrium(params: ParameterSet, gauge_pressure: float) -> float:
    """Rest position of the load at a fixed muscle gauge pressure.

    Parameters
    ----------
    params : ParameterSet
        The system.
    gauge_pressure : float
        Muscle gauge pressure [Pa] held constant.

    Returns
    -------
    float
        The mass height z [m] for the mass-spring, the joint angle [deg] for the arm (the
        measurement units of the parameter set).
    """
    from .pack import pack
    P = pack(params)[0]
    return equilibrium_coordinate(P, float(gauge_pressure)) * P[K.I_SCALE]


def holding_pressure(P: np.ndarray, q: float) -> float:
    """Gauge pressure [Pa] that holds a packed instance at rest at coordinate ``q``."""
    # net force increases with pressure wherever the muscle can pull (l > L/sqrt(3))
    f0 = _net_force(P, q, 0.0)
    if f0 >= 0:
        return 0.0
    hi = 1e5
    while _net_force(P, q, hi) < 0:
        hi *= 2
        if hi > 1e9:
            raise ConfigError("initial_y", q * P[K.I_SCALE], "a position the muscle can hold (above its zero-force length)")
    return brentq(lambda pg: _net_force(P, q, pg), 0.0, hi, xtol=1e-9)


def holding_gas_mass(P: np.ndarray, q: float) -> float:
    """Gas mass [kg] that holds a packed instance at rest at coordinate ``q``."""
    pg = holding_pressure(P, q)
    l = muscle_length(q, P[K.I_L_INIT], P[K.I_RQ], P[K.I_QREF])
    V = geometry.volume(l, P[K.I_THREAD], P[K.I_TURNS])
    return gas.gas_mass(pg + P[K.I_PATM], V, P[K.I_R], P[K.I_T])
