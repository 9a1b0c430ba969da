"""Valve mass-flow laws (thesis section 6.2) behind one interface.

Two on/off valves drive the muscle: a *fill* valve from the supply and an *exhaust* valve to the
atmosphere (thesis 6.8.2: two FESTO MHJ10 fast switching valves). A law gives the mass flow
[kg/s] between two ports at absolute pressures ``p1`` and ``p2`` [Pa], positive from port 1 to
port 2, for a fully open valve; the simulator multiplies it by the valve's opening fraction.

``iso6358_flow``
    ISO 6358 (1989 form, subsonic exponent m = 0.5): sonic conductance ``C`` [m^3/(s Pa)] and
    critical pressure ratio ``b``. Choked (``p_dn/p_up <= b``): ``C rho0 p_up sqrt(T0/T)``;
    subsonic: times ``sqrt(1 - ((p_dn/p_up - b)/(1 - b))^2)``. Reverse flow swaps the ports.
    The default MHJ10-class values C = 0.4 dm^3/(s bar) = 4e-9 m^3/(s Pa), b = 0.38 are an
    *estimate* (one public simulator's values; no datasheet value was found).

``empirical_flow``
    The thesis's empirical law, eq. 6.6, *as pamtune reads it*. As printed,
    ``m_dot = m_max (1 - exp(((P_out - P_in)/(P_in - P_atm))^(s+f)))`` is ill defined: while the
    valve passes flow ``P_out < P_in`` so the base is negative and a fractional power of it is not
    real; even for integer powers ``1 - exp(+...)`` is negative (flow against the pressure
    drop); and for the exhaust valve ``P_in - P_atm = P_in - P_out`` makes the normalised
    difference identically 1. pamtune's reading keeps the shape the text describes (flow decays
    nearly exponentially as the pressure difference vanishes)::

        x     = (p1 - p2) / dP_ref          (dP_ref = supply gauge pressure, a constant)
        m_dot = sign(x) m_max (1 - exp(-|x|^(s + f)))

    which equals the printed law for the fill valve with the sign inside the exponential fixed
    and the base taken in absolute value, and gives the exhaust valve the same fixed reference.
    Only the sum ``s + f`` is identifiable from flow data; both are kept to match the thesis.
"""
from __future__ import annotations

from ._jit import physics

import numpy as np

#: ISO 6358 reference density [kg/m^3] and temperature [K] of the standard reference atmosphere.
RHO0 = 1.185
T0 = 293.15

#: Integer codes of the flow laws, as the simulator kernels take them.
LAW_ISO6358 = 0
LAW_EMPIRICAL = 1
LAWS = {"iso6358": LAW_ISO6358, "empirical": LAW_EMPIRICAL}


@physics
def iso6358_flow(p1, p2, C, b, T):
    """ISO 6358 mass flow [kg/s] from port 1 to port 2 (negative when it runs backwards).

    Parameters
    ----------
    p1, p2 : float or ndarray
        Absolute pressures of the two ports [Pa].
    C : float
        Sonic conductance [m^3/(s Pa)].
    b : float
        Critical pressure ratio [-], ``0 <= b < 1``.
    T : float
        Upstream gas temperature [K] (isothermal model: the gas temperature).
    """
    return iso6358_flow_r(p1, p2, 1.0 / np.maximum(p1, p2), iso6358_gain(C, T), b, 1.0 / (1.0 - b))


@physics
def iso6358_gain(C, T):
    """``C rho0 sqrt(T0/T)`` [kg/(s Pa)]: the choked mass flow per upstream pascal, a per-instance
    constant of :func:`iso6358_flow_r`."""
    return C * RHO0 * np.sqrt(T0 / T)


@physics
def iso6358_flow_r(p1, p2, inv_hi, gain, b, inv_1mb):
    """:func:`iso6358_flow` with its divisions precomputed: ``inv_hi = 1/max(p1, p2)``,
    ``gain = iso6358_gain(C, T)``, ``inv_1mb = 1/(1 - b)`` (the last two per-instance constants;
    a simulator that knows ``1/p`` of a port, e.g. the constant supply, passes it)."""
    hi = np.maximum(p1, p2)
    lo = np.minimum(p1, p2)
    x = np.maximum((lo * inv_hi - b) * inv_1mb, 0.0)
    phi = np.sqrt(np.maximum(1.0 - x * x, 0.0))
    return np.sign(p1 - p2) * gain * hi * phi




@physics
def empirical_flow(p1, p2, m_max, s, f, dp_ref):
    """Thesis eq. 6.6 in pamtune's well-defined reading (see module docstring) [kg/s].

    Parameters
    ----------
    p1, p2 : float or ndarray
        Absolute pressures of the two ports [Pa].
    m_max : float
        Flow scale [kg/s]; the flow at the full reference difference is ``m_max (1 - 1/e)``.
    s, f : float
        Exponent parameters; only ``s + f`` matters.
    dp_ref : float
        Reference pressure difference [Pa] (the supply gauge pressure).
    """
    return empirical_flow_r(p1, p2, m_max, s + f, 1.0 / dp_ref)


@physics
def empirical_flow_r(p1, p2, m_max, exponent, inv_dp_ref):
    """:func:`empirical_flow` with the per-instance constants ``exponent = s + f`` and
    ``inv_dp_ref = 1/dp_ref`` precomputed."""
    x = (p1 - p2) * inv_dp_ref
    return np.sign(x) * m_max * (1.0 - np.exp(-np.power(np.abs(x), exponent)))


@physics
def flow(law, p1, p2, C, b, T, m_max, s, f, dp_ref):
    """Mass flow [kg/s] of a fully open valve from port 1 to 2 under ``law`` (an integer code
    from :data:`LAWS`). This is the one interface the simulator calls."""
    if law == LAW_EMPIRICAL:
        return empirical_flow(p1, p2, m_max, s, f, dp_ref)
    return iso6358_flow(p1, p2, C, b, T)


@physics
def flow_r(law, p1, p2, inv_hi, gain, b, inv_1mb, m_max, exponent, inv_dp_ref):
    """:func:`flow` with the divisions precomputed (:func:`iso6358_flow_r`,
    :func:`empirical_flow_r`): what a simulator calls with per-instance constants."""
    if law == LAW_EMPIRICAL:
        return empirical_flow_r(p1, p2, m_max, exponent, inv_dp_ref)
    return iso6358_flow_r(p1, p2, inv_hi, gain, b, inv_1mb)
