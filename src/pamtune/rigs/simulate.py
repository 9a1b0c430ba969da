"""Open-loop replay of a recording through a rig model: the recording's inputs in, its outputs out.

Three drives (``[plant] drive``):

``pressure``
    the measured pressure is replayed: muscle + load (+ hysteresis and creep) give the stroke;
``regulator``
    the command goes through the proportional regulator (:mod:`pamtune.models.regulator`: dead
    band, saturation, dead time, up/down double exponential) to the pressure; the stroke follows
    from the simulated pressure, or from the measured one (``position_from = "measured_pressure"``,
    which separates the regulator's errors from the muscle's);
``valves``
    PWM duties of a fill and an exhaust valve drive the chamber: ISO 6358 flows
    (:func:`pamtune.models.valves.iso6358_flow`) from the supply and to the atmosphere (plus an
    optional exhaust back pressure, never flowing back; the exhaust may have its own law
    (``valves.exhaust_law``: ISO 6358 or the thesis's empirical law of
    :func:`pamtune.models.valves.empirical_flow`), dead time, critical pressure ratio, flow scale and
    exponent), the ideal
    gas (:func:`pamtune.models.gas.pressure`) in the muscle's volume
    (:func:`pamtune.models.geometry.volume`) plus a dead volume. The PWM is averaged (duty times the
    open valve's flow; the PWM frequency is not needed, and is often not known).

The muscle is quasi-static: at every instant its length solves ``T(p_eff, l) + braid(l) = F_load(l)``
with ``T`` the rig's static force model (:mod:`pamtune.models.force_models`), ``braid`` the braid
stiffness beyond the rest length (:func:`pamtune.models.muscle.braid_tension`), ``F_load`` the
hanging load plus a spring, and ``p_eff`` the pressure through the rig's hysteresis operator
(:mod:`pamtune.models.hysteresis`). The equilibrium is tabulated once per parameter set over the
pressure (bisection, vectorised) and interpolated. The stroke then creeps
(:mod:`pamtune.models.creep`); in a valve-driven replay the crept length sets the chamber volume.

Conventions: each part of a recording is replayed from its first row, whose measured pressure and
position are the initial state (positions are contraction changes from that row, added to its
measured value); the hysteresis state at that row is built from the *measured* pressure before it
(in the same cycle for recordings of independent cycles, which start virgin). For quasi-static
samples (no time column) a row's inputs were applied ``sample_period_s`` before it was sampled.

This is plain numpy plus two small numba loops (regulator, chamber); it will move into the unified
plant harness later.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..models import hysteresis as hy
from ..models.creep import creep_step
from ..models.gas import pressure as gas_pressure
from ..models.geometry import volume
from ..models.muscle import braid_tension
from ..models.regulator import regulator_setpoint, regulator_step
from ..models.valves import LAWS, flow
from .recording import Recording
from .rig import Rig

try:
    from numba import njit
except ImportError:  # pragma: no cover
    def njit(*a, **k):
        return (lambda f: f) if not a or not callable(a[0]) else a[0]

R_AIR = 287.058


@dataclass
class Replay:
    """Predicted signals on the replayed rows.

    Attributes
    ----------
    index : ndarray
        Row indices (into the recording's kept rows) that were replayed.
    signals : dict of str to ndarray
        Predicted ``position`` [m] and/or ``pressure`` [Pa], one value per replayed row.
    segments : list of (int, int)
        ``(start, stop)`` row ranges replayed independently.
    """

    index: np.ndarray
    signals: dict[str, np.ndarray]
    segments: list[tuple[int, int]] = field(default_factory=list)


def equilibrium_table(rig: Rig, p_max_pa: float, n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """Quasi-static muscle length [m] against gauge pressure [Pa] on ``[0, p_max_pa]``.

    Solves ``T(p, l) + braid_tension(l) - F_load(l) = 0`` by bisection on
    ``(L/sqrt(3), min(L, 1.5 l0))``; where the muscle cannot hold the load the upper end is
    returned (fully stretched).
    """
    model = rig.force_model()
    l0, L, _ = rig.geometry()
    kb = rig.get("muscle.braid_stiffness_n_per_m")
    W = rig.get("load.force_n")
    kl = rig.get("load.stiffness_n_per_m")
    p = np.linspace(0.0, max(p_max_pa, 1e3), n)
    lo = np.full(n, L / math.sqrt(3.0) * (1.0 + 1e-9))
    hi = np.full(n, min(L * (1.0 - 1e-9), 1.5 * l0))

    def f(ll):
        return model.force(p, ll) + braid_tension(ll, l0, kb) - W - kl * (l0 - ll)

    for _ in range(44):   # 2^-44 of the bracket: far below a micrometre
        mid = 0.5 * (lo + hi)
        pos = f(mid) > 0.0
        hi = np.where(pos, mid, hi)
        lo = np.where(pos, lo, mid)
    return p, 0.5 * (lo + hi)


def _segments(rec: Recording, mask: np.ndarray) -> list[tuple[int, int, int]]:
    """(history_start, start, stop) of each contiguous run of ``mask`` (split at cycle changes)."""
    idx = np.nonzero(mask)[0]
    if not len(idx):
        return []
    out = []
    start = prev = int(idx[0])
    for k in list(idx[1:]) + [None]:
        if k is not None and k == prev + 1 and rec.cycle[k] == rec.cycle[prev]:
            prev = int(k)
            continue
        c = rec.cycle[start]
        hist = int(np.nonzero(rec.cycle == c)[0][0]) if c > 0 else 0
        out.append((hist, start, prev + 1))
        if k is not None:
            start = prev = int(k)
    return out


def _pi_params(rig: Rig):
    if rig.hysteresis == "none" or rig.get("hysteresis.radius_pa") <= 0.0:
        return np.zeros(1), np.ones(1)
    return hy.pi_radii(rig.get("hysteresis.radius_pa"), rig.get("hysteresis.spread"),
                       int(rig.get("hysteresis.plays")))


def _pi_state(history: np.ndarray, first: float, radii: np.ndarray) -> np.ndarray:
    """Play outputs at a segment's first row, from the measured pressure before it."""
    y = hy.pi_initial_state(history[0] if len(history) else first, radii)
    for x in history:
        y = hy.play(x, y, radii)
    return y


def _creep(rig: Rig, s_eq: np.ndarray, dt: np.ndarray) -> np.ndarray:
    a_up, a_dn = rig.get("creep.up_fraction"), rig.get("creep.down_fraction")
    if a_up == 0.0 and a_dn == 0.0:
        return s_eq
    t_up, t_dn = rig.get("creep.up_tau_s"), rig.get("creep.down_tau_s")
    c = s_eq[0]
    out = np.empty_like(s_eq)
    out[0] = s_eq[0]
    for k in range(1, len(s_eq)):
        c, out[k] = creep_step(c, s_eq[k], dt[k], a_up, t_up, a_dn, t_dn)
    return out


@njit(cache=True)
def _regulator_loop(u_up, u_dn, p0, dt, u_dead, gain, p_max, tf_u, ts_u, w_u, tf_d, ts_d, w_d):  # pragma: no cover - numba
    n = len(u_up)
    out = np.empty(n)
    xf = p0
    xs = p0
    p = p0
    for j in range(n):
        t_up = regulator_setpoint(u_up[j], u_dead, gain, p_max)
        t_dn = regulator_setpoint(u_dn[j], u_dead, gain, p_max)
        if t_up > p:
            target = t_up
        elif t_dn < p:
            target = t_dn
        else:
            target = p
        xf, xs, p = regulator_step(xf, xs, p, target, dt, tf_u, ts_u, w_u, tf_d, ts_d, w_d)
        out[j] = p
    return out


def _input_at(t_rows: np.ndarray, values: np.ndarray, tau: np.ndarray, staircase: bool, period: float) -> np.ndarray:
    """Zero-order hold of a row input at internal times ``tau``: a transient row's value holds from
    its time on; a quasi-static row's value was applied ``period`` before its sample."""
    if staircase:
        k = np.searchsorted(t_rows, tau, side="left")
    else:
        k = np.searchsorted(t_rows, tau, side="right") - 1
    return values[np.clip(k, 0, len(values) - 1)]


def _input_mean(t_rows: np.ndarray, values: np.ndarray, tau: np.ndarray, dt: float, before: float) -> np.ndarray:
    """Mean over ``[tau, tau + dt)`` of a transient's zero-order-held row input (``before`` ahead of
    the first row): exact, so a delay moves the flow continuously (a fit can estimate it)."""
    t_ext = np.concatenate([[t_rows[0] - 1e6], t_rows, [t_rows[-1] + 1e6]])
    v_ext = np.concatenate([[before], values])
    U = np.concatenate([[0.0], np.cumsum(v_ext * np.diff(t_ext))])   # integral at t_ext
    return (np.interp(tau + dt, t_ext, U) - np.interp(tau, t_ext, U)) / dt


def replay_regulator(rig: Rig, t: np.ndarray, u: np.ndarray, p0: float, staircase: bool,
                     period: float | None, dt: float = 0.005) -> np.ndarray:
    """Pressure [Pa gauge] at the row times ``t`` for the command ``u`` [V], from ``p0``."""
    g = rig.get
    T = period or 0.0
    t_start = t[0] - T if staircase else t[0]
    tau = np.arange(t_start + dt, t[-1] + 1e-12 + dt * 0.5, dt)
    mid = tau - 0.5 * dt    # the command at the middle of each step, delayed
    u_up = _input_at(t, u, mid - g("regulator.up_dead_time_s"), staircase, T)
    u_dn = _input_at(t, u, mid - g("regulator.down_dead_time_s"), staircase, T)
    p = _regulator_loop(u_up, u_dn, float(p0), dt, g("regulator.dead_band_v"), g("regulator.gain_pa_per_v"),
                        g("regulator.p_max_pa"), g("regulator.up_tau_fast_s"), g("regulator.up_tau_slow_s"),
                        g("regulator.up_weight_fast"), g("regulator.down_tau_fast_s"),
                        g("regulator.down_tau_slow_s"), g("regulator.down_weight_fast"))
    return np.interp(t, np.concatenate([[t_start], tau]), np.concatenate([[p0], p]))


@njit(cache=True)
def _wsum(w, y):  # pragma: no cover - numba
    s = 0.0
    for i in range(len(w)):
        s += w[i] * y[i]
    return s


@njit(cache=True)
def _valve_loop(vf, ve, dt, m0, y0, radii, weights, p_grid, l_grid, L, n, vdead, ps_abs, p_atm,
                c_fill, c_exh, b, b_exh, p_exh_down, T_gas, law, law_exh, m_fill, m_exh, expo, expo_exh, dp_ref,
                dp_ref_exh, a_up, t_up, a_dn, t_dn):  # pragma: no cover
    steps = len(vf)
    p_out = np.empty(steps)
    l_out = np.empty(steps)
    m = m0
    y = y0.copy()
    l = np.interp(_wsum(weights, y), p_grid, l_grid)
    c = -l                      # creep state (a contraction), at rest at the start
    for j in range(steps):
        p_abs = gas_pressure(m, volume(l, L, n) + vdead, R_AIR, T_gas)
        pg = p_abs - p_atm
        for i in range(len(radii)):
            y[i] = max(pg - radii[i], min(pg + radii[i], y[i]))
        l_eq = np.interp(_wsum(weights, y), p_grid, l_grid)
        c, s_c = creep_step(c, -l_eq, dt, a_up, t_up, a_dn, t_dn)
        l = -s_c                # the crept length sets the volume
        mdot = (vf[j] * flow(law, ps_abs, p_abs, c_fill, b, T_gas, m_fill, expo, 0.0, dp_ref)
                - ve[j] * max(flow(law_exh, p_abs, p_exh_down, c_exh, b_exh, T_gas, m_exh, expo_exh, 0.0, dp_ref_exh), 0.0))
        m = max(m + mdot * dt, 1e-12)
        p_out[j] = pg
        l_out[j] = l
    return p_out, l_out


def _or_default(rig: Rig, key: str, default: float) -> float:
    """``rig.get(key)``, or ``default`` where the rig leaves it unset (nan)."""
    v = rig.get(key)
    return default if math.isnan(v) else v


def replay(rig: Rig, rec: Recording, mask: np.ndarray | None = None) -> Replay:
    """Replay the rows ``mask`` (default all) of ``rec`` through ``rig``; see the module docstring."""
    n = len(rec)
    mask = np.ones(n, bool) if mask is None else np.asarray(mask, bool)
    sig = rec.signals
    staircase = rec.kind == "staircase"
    T = rec.sample_period_s or 0.0
    want = set(rig.outputs)
    pm = sig.get("pressure")
    p_hi = max(float(np.max(pm)) * 1.3 if pm is not None else 0.0,
               rig.get("valves.supply_pressure_pa") * 1.05 if rig.drive == "valves" else 0.0,
               rig.get("regulator.p_max_pa") * 1.05 if rig.drive == "regulator" else 0.0, 2e4)
    need_pos = "position" in want
    p_grid, l_grid = equilibrium_table(rig, p_hi) if (need_pos or rig.drive == "valves") else (None, None)
    radii, weights = _pi_params(rig)
    l0, L, nt = rig.geometry()
    out = {k: np.full(n, np.nan) for k in want}
    segs = _segments(rec, mask)
    for hist, a, b in segs:
        t = sig["time"][a:b]
        dts = np.diff(t, prepend=t[0] - (T if staircase else 0.0))
        p_pred = None
        l_traj = None
        if rig.drive == "regulator":
            p0 = float(pm[a]) if pm is not None else float(regulator_setpoint(sig["command"][a],
                        rig.get("regulator.dead_band_v"), rig.get("regulator.gain_pa_per_v"), rig.get("regulator.p_max_pa")))
            p_pred = replay_regulator(rig, t, sig["command"][a:b], p0, staircase, T)
        elif rig.drive == "valves":
            dt = rig.get("sim.step_s")
            tau = np.arange(t[0], t[-1] + dt * 0.5, dt)
            d = rig.get("valves.dead_time_s")
            d_exh = _or_default(rig, "valves.exhaust_dead_time_s", d)
            # before the first row the valves were as in the row before it (closed at the start)
            vf = _input_mean(t, sig["valve_fill"][a:b], tau - d, dt, sig["valve_fill"][a - 1] if a > 0 else 0.0)
            ve = _input_mean(t, sig["valve_exhaust"][a:b], tau - d_exh, dt, sig["valve_exhaust"][a - 1] if a > 0 else 0.0)
            p0 = float(pm[a]) if pm is not None else 0.0
            y0 = _pi_state(pm[hist:a] if pm is not None else np.zeros(0), p0, radii)
            l_start = float(np.interp(np.dot(weights, y0), p_grid, l_grid))
            T_gas = rig.get("gas.temperature_k")
            p_atm = rig.get("gas.atmosphere_pa")
            m0 = (p0 + p_atm) * (volume(l_start, L, nt) + rig.get("muscle.dead_volume_m3")) / (R_AIR * T_gas)
            c_fill = rig.get("valves.fill_conductance_m3_per_s_pa")
            p_int, l_int = _valve_loop(vf.astype(float), ve.astype(float), dt, m0, y0.astype(float), radii.astype(float),
                                       weights.astype(float), p_grid, l_grid, L, nt, rig.get("muscle.dead_volume_m3"),
                                       rig.get("valves.supply_pressure_pa") + p_atm, p_atm, c_fill,
                                       c_fill * rig.get("valves.exhaust_conductance_ratio"),
                                       rig.get("valves.critical_pressure_ratio"),
                                       _or_default(rig, "valves.exhaust_critical_pressure_ratio",
                                                   rig.get("valves.critical_pressure_ratio")),
                                       p_atm + rig.get("valves.exhaust_back_pressure_pa"), T_gas, LAWS[rig.valve_law],
                                       LAWS[rig.exhaust_law], rig.get("valves.fill_max_flow_kg_per_s"),
                                       _or_default(rig, "valves.exhaust_max_flow_kg_per_s",
                                                   rig.get("valves.fill_max_flow_kg_per_s")
                                                   * rig.get("valves.exhaust_conductance_ratio")),
                                       rig.get("valves.flow_exponent"),
                                       _or_default(rig, "valves.exhaust_flow_exponent", rig.get("valves.flow_exponent")),
                                       rig.get("valves.supply_pressure_pa"),
                                       _or_default(rig, "valves.exhaust_reference_pa", rig.get("valves.supply_pressure_pa")),
                                       rig.get("creep.up_fraction"), rig.get("creep.up_tau_s"),
                                       rig.get("creep.down_fraction"), rig.get("creep.down_tau_s"))
            tt = np.concatenate([[t[0]], tau + dt])
            p_pred = np.interp(t, tt, np.concatenate([[p0], p_int]))
            l_traj = np.interp(t, tt, np.concatenate([[l_start], l_int]))
        if p_pred is not None and "pressure" in want:
            out["pressure"][a:b] = p_pred
        if need_pos:
            if l_traj is None:
                drive_p = pm[a:b] if (rig.drive == "pressure" or rig.position_from == "measured_pressure") else p_pred
                hist_p = pm[hist:a] if pm is not None else np.zeros(0)
                y0 = _pi_state(hist_p, float(drive_p[0]), radii)
                p_eff, _ = hy.pi_operator(drive_p, radii, weights, y0)
                l_traj = np.interp(p_eff, p_grid, l_grid)
            s = -l_traj if rig.drive == "valves" else _creep(rig, -l_traj, dts)   # valves: crept in the loop
            s0 = float(sig["position"][a]) if "position" in sig else 0.0
            out["position"][a:b] = s0 + (s - s[0])
    idx = np.nonzero(mask)[0]
    return Replay(idx, {k: v[idx] for k, v in out.items()}, [(a, b) for _, a, b in segs])
