"""An antagonistic pair: two DMSP-10-250 muscles on their own proportional regulators turning a
revolute joint.

Plant ``antagonistic-pair``; parameter set ``antagonistic-pair``.

Mechanics
    A pulley of radius ``r`` on the joint: muscle 1 (flexor) shortens as the angle ``theta``
    grows, muscle 2 (extensor) lengthens: ``l1 = l0 - r theta``, ``l2 = l0 + r theta``
    (:func:`pamtune.models.loads.muscle_length`). The joint is the generalised 1-DoF load of
    :mod:`pamtune.models.loads` driven by the net tension ``T1 - T2`` (inertia, torsion spring,
    viscous friction; horizontal, no gravity). Each tension is
    :func:`pamtune.models.muscle.tension` (Gaylord + braid + dashpot) at its own pressure.
Control law (two outputs from one PID)
    The PID acts on the angle [deg] and its output ``u`` is the *differential* command around a
    co-contraction level ``c0 = pair.cocontraction`` (a fraction of the regulators' full-scale
    command): ``c1 = clip(c0 + u, 0, 1)`` for the flexor's regulator, ``c2 = clip(c0 - u, 0, 1)``
    for the extensor's. ``c0`` sets the joint stiffness (both muscles pressurised, their
    pressure-dependent stiffnesses add) without moving the joint; ``u`` moves it. Each regulator
    is that of :mod:`pamtune.plants.regulator` (same dead band, dead times and lags for both).
Initial state
    At rest at ``theta = 0`` with both regulators settled at the co-contraction pressure
    ``p0 = regulator_setpoint(c0 * full scale)`` and both muscles at the length where their
    tension at ``p0`` equals ``pair.pretension_n`` (the pair is assembled pretensioned).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from ..models._jit import physics_inline
from ..models.loads import acceleration, muscle_length
from ..models.muscle import tension
from ..models.regulator import regulator_setpoint
from . import regulator as R
from .protocol import Field, Plant, replace_field

DEG = 180.0 / math.pi

JOINT_FIELDS = (
    Field("joint", "inertia_kg_m2", 0.05, "kg m^2", 1e-8, 1e3, doc="inertia of the link about the joint",
          reason="a 0.3 m link with a 0.4 kg payload (as thesis-arm)"),
    Field("joint", "pulley_radius_m", 0.02, "m", 1e-4, 1.0, doc="pulley radius both muscles act on",
          reason="20 mm: +-20 deg needs +-7 mm of stroke per muscle, inside the DMSP-10-250's range"),
    Field("joint", "spring_n_m_per_rad", 0.0, "N m/rad", 0.0, 1e5, doc="torsion spring (0: the pair alone sets the stiffness)"),
    Field("joint", "damping_n_m_s_per_rad", 0.5, "N m s/rad", 0.0, 1e3, doc="joint viscous friction",
          reason="a damped rehabilitation-type joint"),
)
PAIR_FIELDS = (
    Field("pair", "cocontraction", 0.4, "-", 0.0, 1.0, doc="co-contraction command c0 (fraction of full scale) of both regulators",
          reason="mid-range: 4 V gives 2 bar in both muscles, so either can pull harder or softer"),
    Field("pair", "pretension_n", 100.0, "N", 0.0, 1e4, doc="tension of each muscle at theta = 0 at the co-contraction pressure",
          reason="assembled pretensioned so neither muscle goes slack over +-20 deg"),
)
CONTROLLER_FIELDS = (
    replace_field("controller.kp", default=0.014, unit="1/deg", doc="proportional gain (differential command per degree)",
                  reason="the best of 1024 uniform random gain sets on the IAE of the 10 deg step (4.8 deg s, 35 % overshoot)"),
    replace_field("controller.ki", default=0.027, unit="1/(deg s)", doc="integral gain", reason="as kp"),
    replace_field("controller.kd", default=0.0028, unit="s/deg", doc="derivative gain", reason="as kp"),
    replace_field("controller.rate_hz", default=1000.0, reason="a 1 kHz real-time loop"),
    replace_field("scenario.setpoint", default=10.0, unit="deg", doc="joint angle set-point", reason="a 10 deg step"),
    replace_field("scenario.duration_s", default=2.0),
    replace_field("sensor.noise_std", unit="deg"),
    replace_field("sensor.quantisation", unit="deg"),
)


@physics_inline
def actuate(u_delayed_0, u_delayed_1, f1, s1, p1, f2, s2, p2, pair_cocontraction, regulator_command_full_scale_v,
            regulator_dead_band_v, regulator_gain_pa_per_v, regulator_p_max_pa, regulator_up_tau_fast_s,
            regulator_up_tau_slow_s, regulator_up_weight_fast, regulator_down_tau_fast_s, regulator_down_tau_slow_s,
            regulator_down_weight_fast, dt):
    """Both regulators over one step: ``c0 + u`` to the flexor's, ``c0 - u`` to the extensor's."""
    f1n, s1n, p1n, pm1 = R.regulator_drive(u_delayed_0, u_delayed_1, f1, s1, p1, pair_cocontraction, 1.0,
                                           regulator_command_full_scale_v, regulator_dead_band_v,
                                           regulator_gain_pa_per_v, regulator_p_max_pa, regulator_up_tau_fast_s,
                                           regulator_up_tau_slow_s, regulator_up_weight_fast,
                                           regulator_down_tau_fast_s, regulator_down_tau_slow_s,
                                           regulator_down_weight_fast, dt)
    f2n, s2n, p2n, pm2 = R.regulator_drive(u_delayed_0, u_delayed_1, f2, s2, p2, pair_cocontraction, -1.0,
                                           regulator_command_full_scale_v, regulator_dead_band_v,
                                           regulator_gain_pa_per_v, regulator_p_max_pa, regulator_up_tau_fast_s,
                                           regulator_up_tau_slow_s, regulator_up_weight_fast,
                                           regulator_down_tau_fast_s, regulator_down_tau_slow_s,
                                           regulator_down_weight_fast, dt)
    return f1n, s1n, p1n, f2n, s2n, p2n, pm1, pm2


@physics_inline
def rhs(theta, omega, pressure_1, pressure_2, muscle_thread_length_m, muscle_turns, muscle_rest_length_m,
        muscle_braid_stiffness_n_per_m, muscle_damping_n_s_per_m, joint_inertia_kg_m2, joint_pulley_radius_m,
        joint_spring_n_m_per_rad, joint_damping_n_m_s_per_rad, l_init):
    """(dtheta, domega, flexor tension, extensor tension [N])."""
    r = joint_pulley_radius_m
    L = muscle_thread_length_m
    n = muscle_turns
    l1 = muscle_length(theta, l_init, r, 0.0)
    l2 = muscle_length(theta, l_init, -r, 0.0)
    T1 = tension(pressure_1, l1, -r * omega, L, n, muscle_rest_length_m, muscle_braid_stiffness_n_per_m,
                 muscle_damping_n_s_per_m)
    T2 = tension(pressure_2, l2, r * omega, L, n, muscle_rest_length_m, muscle_braid_stiffness_n_per_m,
                 muscle_damping_n_s_per_m)
    acc = acceleration(T1 - T2, theta, omega, joint_inertia_kg_m2, r, joint_spring_n_m_per_rad, 0.0,
                       joint_damping_n_m_s_per_rad, 0.0)
    return omega, acc, T1, T2


@physics_inline
def measure(theta):
    """The joint angle [deg]."""
    return theta * 57.29577951308232


@physics_inline
def valid(theta, muscle_thread_length_m, joint_pulley_radius_m, l_init):
    """Both muscle lengths inside (1e-3 L, L)."""
    L = muscle_thread_length_m
    l1 = muscle_length(theta, l_init, joint_pulley_radius_m, 0.0)
    l2 = muscle_length(theta, l_init, -joint_pulley_radius_m, 0.0)
    return (l1 > 1e-3 * L) & (l1 < L) & (l2 > 1e-3 * L) & (l2 < L)


def derive(v: Mapping[str, Any], dt: float) -> dict[str, np.ndarray]:
    """Co-contraction pressure and the pretensioned initial muscle length."""
    p0 = regulator_setpoint(v["regulator_command_full_scale_v"] * v["pair_cocontraction"], v["regulator_dead_band_v"],
                            v["regulator_gain_pa_per_v"], v["regulator_p_max_pa"])
    l0 = R.equilibrium_length(p0, v["pair_pretension_n"], v["muscle_thread_length_m"], v["muscle_turns"],
                              v["muscle_rest_length_m"], v["muscle_braid_stiffness_n_per_m"])
    return {"p_cocontraction": p0, "l_init": l0}


def initial(v: Mapping[str, Any]) -> dict[str, np.ndarray]:
    p0 = v["p_cocontraction"]
    return {"f1": p0, "s1": p0, "p1": p0, "f2": p0, "s2": p0, "p2": p0}


PLANT = Plant(
    name="antagonistic-pair",
    description="two DMSP-10-250 muscles on their own proportional regulators turning a revolute joint "
                "(differential command around a co-contraction level)",
    fields=R.MUSCLE_FIELDS + R.REGULATOR_FIELDS + JOINT_FIELDS + PAIR_FIELDS + CONTROLLER_FIELDS,
    states=("theta", "omega"),
    kinematics={"theta": "omega"},
    memory=("f1", "s1", "p1", "f2", "s2", "p2"),
    inputs=("pressure_1", "pressure_2"),
    outputs=("tension_1_n", "tension_2_n"),
    derived=("p_cocontraction", "l_init"),
    derive=derive, initial=initial,
    rhs=rhs, actuate=actuate, measure=measure, valid=valid,
    command_delays=("regulator.up_dead_time_s", "regulator.down_dead_time_s"),
    peak=("tension_1_n", "max_tension_1_n"),
    unit="deg",
)
