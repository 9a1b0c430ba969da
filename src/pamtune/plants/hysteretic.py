"""The regulator-driven DMSP-10-250 with braid-friction hysteresis.

Plant ``hysteretic-muscle``; parameter set ``hysteretic-dmsp10``. Everything of
:mod:`pamtune.plants.regulator`, plus a generalised Prandtl-Ishlinskii operator on the pressure
(:mod:`pamtune.models.hysteresis`, which says why this model: dry braid friction is rate
independent, has closing minor loops and wipes out; a weighted sum of play operators on the
pressure gives rounded reversals and keeps the equilibrium explicit): the muscle's tension is
computed at the effective pressure ``p_eff = sum_j w_j play(p, y_j, r_j)`` of four plays whose
radii and weights are :func:`pamtune.models.hysteresis.pi_radii` of the per-instance mean radius
and spread. The plays advance once per step on the regulator's step-mean pressure (the operator is
rate independent, so the input's sampling is all it sees); they start virgin at the initial
pressure.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..models._jit import physics_inline
from ..models.hysteresis import pi_initial_state, pi_radii, play
from . import regulator as R
from .protocol import Field, Plant

__all__ = ["PLANT", "N_PLAYS"]

N_PLAYS = 4

HYSTERESIS_FIELDS = (
    Field("hysteresis", "radius_pa", 5.0e4, "Pa", 0.0, 1e7,
          doc="mean play radius of the PI operator (pressure equivalent of the braid friction)",
          reason="rig A's loop is about 7 mm wide at 3 bar and its stroke moves about 7 mm per bar: the branches are "
                 "about 1 bar apart, i.e. 2 r = 1e5 Pa"),
    Field("hysteresis", "spread", 0.5, "-", 0.0, 1.0, doc="relative spread of the play radii (0: one sharp play)",
          reason="rounded reversals over about half a bar, as rig A's staircases show"),
)


@physics_inline
def actuate(u_delayed_0, u_delayed_1, reg_fast, reg_slow, reg_p, play_0, play_1, play_2, play_3, hyst_r0, hyst_r1,
            hyst_r2, hyst_r3, hyst_w0, hyst_w1, hyst_w2, hyst_w3, regulator_command_full_scale_v, regulator_dead_band_v,
            regulator_gain_pa_per_v, regulator_p_max_pa, regulator_up_tau_fast_s, regulator_up_tau_slow_s,
            regulator_up_weight_fast, regulator_down_tau_fast_s, regulator_down_tau_slow_s,
            regulator_down_weight_fast, dt):
    """The regulator over one step, then the four plays on its step-mean pressure."""
    xf, xs, p, pm = R.regulator_drive(u_delayed_0, u_delayed_1, reg_fast, reg_slow, reg_p, 0.0, 1.0,
                                      regulator_command_full_scale_v, regulator_dead_band_v, regulator_gain_pa_per_v,
                                      regulator_p_max_pa, regulator_up_tau_fast_s, regulator_up_tau_slow_s,
                                      regulator_up_weight_fast, regulator_down_tau_fast_s, regulator_down_tau_slow_s,
                                      regulator_down_weight_fast, dt)
    y0 = play(pm, play_0, hyst_r0)
    y1 = play(pm, play_1, hyst_r1)
    y2 = play(pm, play_2, hyst_r2)
    y3 = play(pm, play_3, hyst_r3)
    p_eff = hyst_w0 * y0 + hyst_w1 * y1 + hyst_w2 * y2 + hyst_w3 * y3
    return xf, xs, p, y0, y1, y2, y3, p_eff, pm


@physics_inline
def rhs(q, qd, pressure_effective, pressure_mean, muscle_thread_length_m, muscle_turns, muscle_rest_length_m,
        muscle_braid_stiffness_n_per_m, muscle_damping_n_s_per_m, load_mass_kg, load_damping_n_s_per_m, l_init,
        weight_n):
    """(dq, dq', tension [N], gauge pressure [Pa], effective pressure [Pa])."""
    qd_, qdd, Tn, _p = R.rhs(q, qd, pressure_effective, muscle_thread_length_m, muscle_turns, muscle_rest_length_m,
                             muscle_braid_stiffness_n_per_m, muscle_damping_n_s_per_m, load_mass_kg,
                             load_damping_n_s_per_m, l_init, weight_n)
    return qd_, qdd, Tn, pressure_mean, pressure_effective


def derive(v: Mapping[str, Any], dt: float) -> dict[str, np.ndarray]:
    """The regulator plant's derived quantities, and the play radii and weights per instance."""
    out = R.derive(v, dt)
    rad = np.asarray(v["hysteresis_radius_pa"], float)
    spr = np.asarray(v["hysteresis_spread"], float)
    n = rad.shape[0]
    r = np.empty((N_PLAYS, n))
    w = np.empty((N_PLAYS, n))
    pairs = np.stack([rad, spr], axis=1)
    for a, s in np.unique(pairs, axis=0):
        sel = (rad == a) & (spr == s)
        rr, ww = pi_radii(float(a), float(s), N_PLAYS)
        if rr.size == 1:   # one play: the others get zero weight
            rr, ww = np.full(N_PLAYS, rr[0]), np.array([1.0] + [0.0] * (N_PLAYS - 1))
        r[:, sel] = rr[:, None]
        w[:, sel] = ww[:, None]
    for j in range(N_PLAYS):
        out[f"hyst_r{j}"] = r[j]
        out[f"hyst_w{j}"] = w[j]
    return out


def initial(v: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The regulator at rest at the initial pressure; the plays virgin there
    (:func:`pamtune.models.hysteresis.pi_initial_state`: every play output at the input)."""
    out = R.initial(v)
    p0 = np.asarray(v["initial_pressure_pa"], float)
    for j in range(N_PLAYS):
        out[f"play_{j}"] = pi_initial_state(p0, np.zeros_like(p0), "virgin") if p0.ndim == 0 else \
            np.array([pi_initial_state(float(x), np.zeros(1), "virgin")[0] for x in p0])
    return out


PLANT = Plant(
    name="hysteretic-muscle",
    description="the regulator-driven DMSP-10 with braid-friction hysteresis (Prandtl-Ishlinskii on the pressure)",
    fields=R.MUSCLE_FIELDS + R.REGULATOR_FIELDS + R.LOAD_FIELDS + R.INITIAL_FIELDS + HYSTERESIS_FIELDS
    + R.CONTROLLER_FIELDS,
    states=("q", "qd"),
    kinematics={"q": "qd"},
    memory=("reg_fast", "reg_slow", "reg_p", "play_0", "play_1", "play_2", "play_3"),
    inputs=("pressure_effective", "pressure_mean"),
    outputs=("tension_n", "pressure_gauge_pa", "pressure_effective_pa"),
    derived=("weight_n", "l_init") + tuple(f"hyst_r{j}" for j in range(N_PLAYS)) + tuple(f"hyst_w{j}" for j in range(N_PLAYS)),
    derive=derive, initial=initial,
    rhs=rhs, actuate=actuate, measure=R.measure, valid=R.valid,
    command_delays=("regulator.up_dead_time_s", "regulator.down_dead_time_s"),
    peak=("pressure_gauge_pa", "max_pressure_pa"),
    unit="m",
)
