"""Ideal-gas chamber model (thesis eq. 6.2-6.5), isothermal as in the thesis."""
from __future__ import annotations

from ._jit import physics

from .geometry import volume

#: Specific gas constant of dry air [J/(kg K)] (thesis Table 1).
R_AIR = 287.058


@physics
def pressure_rt(m, V, RT):
    """Absolute chamber pressure [Pa], eq. 6.2, with the per-instance constant ``RT = R T``
    [J/kg]: ``P = m RT / V``."""
    return m * RT / V


@physics
def pressure(m, V, R, T):
    """Absolute chamber pressure [Pa] from gas mass ``m`` [kg] in volume ``V`` [m^3], eq. 6.2:
    ``P = m R T / V`` (:func:`pressure_rt`)."""
    return pressure_rt(m, V, R * T)


@physics
def muscle_pressure(m, l, L, n, R, T):
    """Absolute pressure [Pa] of a cylindrical McKibben chamber, eq. 6.3:
    ``P = 4 pi m R T n^2 / (l (L^2 - l^2))``."""
    return pressure(m, volume(l, L, n), R, T)


@physics
def gas_mass(P, V, R, T):
    """Gas mass [kg] at absolute pressure ``P`` [Pa] in volume ``V`` [m^3]; eq. 6.5 is this at
    the initial length and pressure: ``m0 = P_atm l0 (L^2 - l0^2) / (4 pi R T n^2)``."""
    return P * V / (R * T)
