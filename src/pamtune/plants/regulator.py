"""A muscle on a proportional pressure regulator with a hanging load (Festo DMSP-10-250 class).

Plant ``regulator-muscle``; parameter set ``regulator-dmsp10`` (the real rig A of
``../shared/data/real/``: dead time 44/96 ms, tau 50/84 ms up/down).

Actuation (:func:`actuate`)
    The controller output ``u`` (clipped to [0, 1]) is the regulator command as a fraction of
    ``regulator.command_full_scale_v`` (10 V). The regulator is :mod:`pamtune.models.regulator`:
    its static characteristic (dead band ``dead_band_v``, slope ``gain_pa_per_v``, saturation
    ``p_max_pa``) gives the set-point of the command delayed by the *fill* dead time and of the
    command delayed by the *vent* dead time; the regulator drives to the first while it is above
    the output pressure, to the second while it is below, and holds otherwise (the rule of
    :mod:`pamtune.rigs.simulate`); :func:`pamtune.models.regulator.regulator_step` advances its
    fast and slow lag states exactly over the step with the up or down time constants. The muscle
    pressure is the regulator output (the measured time constants include the muscle's volume);
    ``rhs`` sees its mean over the step.
Muscle and load
    Gaylord tension with the braid term and a dashpot (:func:`pamtune.models.muscle.tension`) on
    the generalised 1-DoF load of :mod:`pamtune.models.loads` with ``r = 1``: the hanging mass
    ``M``, ``q`` its rise [m] from the initial equilibrium (= the muscle's contraction, the stroke
    of the real rig), ``g = M g``.
Initial state
    At rest at ``initial.pressure_pa`` (gauge): the muscle length where the tension holds the
    weight (bisection on :func:`pamtune.models.muscle.tension` in :func:`equilibrium_length`).
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..models._jit import physics, physics_inline
from ..models.loads import acceleration, muscle_length
from ..models.muscle import tension
from ..models.regulator import regulator_setpoint, regulator_step
from .protocol import Field, Plant, replace_field

DMSP = "Festo DMSP-10-250: 10 mm, 250 mm nominal"


def F(section, name, default, unit, lo=None, hi=None, doc="", reason="", **kw) -> Field:
    return Field(section, name, default, unit, lo, hi, doc=doc, reason=reason, **kw)


MUSCLE_FIELDS = (
    F("muscle", "rest_length_m", 0.25, "m", 1e-3, 10.0, doc="rest length l0 (unpressurised, unloaded)", reason=DMSP),
    F("muscle", "thread_length_m", 0.266, "m", 1e-3, 20.0, doc="braid thread length L (Gaylord geometry)",
      reason="l0 / cos(20 deg): a 20 deg rest braid angle gives the Gaylord force 660 N at 6 bar and zero contraction, "
             "Festo's rated 630 N for the DMSP-10; the ideal model's maximum contraction (38 %) exceeds Festo's 25 %"),
    F("muscle", "turns", 2.9, "-", 1e-3, 1e4, doc="turns n of one braid thread",
      reason="L sin(20 deg) / (pi D0) with D0 = 10 mm"),
    F("muscle", "braid_stiffness_n_per_m", 1.0e6, "N/m", 0.0, 1e9, doc="braid stiffness beyond the rest length (eq. 6.1, sign fixed)",
      reason="holds the 294 N load at zero pressure with 0.3 mm of stretch; with 1e5 N/m a vented muscle dropping the "
             "load overshoots the Gaylord geometry's 6 % stretch limit (l = L)"),
    F("muscle", "damping_n_s_per_m", 100.0, "N s/m", 0.0, 1e6, doc="dashpot in parallel with the muscle",
      reason="the thesis's Table 1 value"),
)

REGULATOR_FIELDS = (
    F("regulator", "command_full_scale_v", 10.0, "V", 1e-3, 1e3, doc="command voltage at controller output u = 1",
      reason="0-10 V command of rig A"),
    F("regulator", "dead_band_v", 0.6, "V", 0.0, 1e3, doc="command below which the output stays at 0",
      reason="rig A: below u ~ 0.6 V the pressure stays at 0 (../shared/data/real/README.md)"),
    F("regulator", "gain_pa_per_v", 6.0e4, "Pa/V", 0.0, 1e8, doc="slope of the static characteristic above the dead band",
      reason="rig A reaches 5.66 bar at 10.1 V: (5.66e5 Pa)/(10.1 - 0.6 V) = 6.0e4 Pa/V"),
    F("regulator", "p_max_pa", 6.0e5, "Pa", 0.0, 1e8, doc="saturation of the output (gauge)",
      reason="6 bar supply; DMSP-10 operating range 0-8 bar"),
    F("regulator", "up_dead_time_s", 0.044, "s", 0.0, 10.0, doc="dead time while filling",
      reason="rig A fit: theta_up = 0.044 s (tbazina open-loop pressure summary)"),
    F("regulator", "up_tau_fast_s", 0.050, "s", 0.0, 100.0, doc="fast time constant while filling", reason="rig A fit: 0.050 s"),
    F("regulator", "up_tau_slow_s", 0.76, "s", 0.0, 100.0, doc="slow time constant while filling", reason="rig A fit: 0.76 s"),
    F("regulator", "up_weight_fast", 0.93, "-", 0.0, 1.0, doc="weight of the fast exponential while filling", reason="rig A fit: 0.93"),
    F("regulator", "down_dead_time_s", 0.096, "s", 0.0, 10.0, doc="dead time while venting", reason="rig A fit: 0.096 s"),
    F("regulator", "down_tau_fast_s", 0.084, "s", 0.0, 100.0, doc="fast time constant while venting", reason="rig A fit: 0.084 s"),
    F("regulator", "down_tau_slow_s", 0.99, "s", 0.0, 100.0, doc="slow time constant while venting", reason="rig A fit: 0.99 s"),
    F("regulator", "down_weight_fast", 0.61, "-", 0.0, 1.0, doc="weight of the fast exponential while venting", reason="rig A fit: 0.61"),
)

LOAD_FIELDS = (
    F("load", "mass_kg", 30.0, "kg", 1e-6, 1e4, doc="hanging mass",
      reason="rig A's load is not stated; 30 kg gives about the measured 40 mm stroke at 5.7 bar with this geometry"),
    F("load", "gravity_m_per_s2", 9.81, "m/s^2", 0.0, 100.0, doc="gravitational acceleration"),
    F("load", "damping_n_s_per_m", 0.0, "N s/m", 0.0, 1e6, doc="viscous friction on the load (the muscle's dashpot is separate)"),
)

INITIAL_FIELDS = (
    F("initial", "pressure_pa", 0.0, "Pa", 0.0, 1e8, doc="initial gauge pressure (at rest, in equilibrium with the load)",
      reason="rig A starts vented"),
)

CONTROLLER_FIELDS = (
    replace_field("controller.kp", default=2.3, doc="proportional gain (command fraction per metre of stroke error)",
                  reason="the best of 2048 log-uniform random gain sets on the IAE (0.014 m s, 82 % overshoot: "
                         "the dead band and the 44/96 ms dead times make this rig hard for a PID)"),
    replace_field("controller.ki", default=95.0, doc="integral gain (per metre second)", reason="as kp"),
    replace_field("controller.kd", default=1.0, doc="derivative gain (per metre per second)", reason="as kp"),
    replace_field("controller.rate_hz", default=1000.0, reason="a 1 kHz real-time loop (rig A ran LabVIEW at 100 Hz)"),
    replace_field("scenario.setpoint", default=0.02, unit="m", doc="stroke set-point (contraction from the initial length)",
                  reason="20 mm, half of the measured stroke range"),
    replace_field("scenario.duration_s", default=3.0, reason="the regulator's slow mode (0.76-0.99 s) has settled"),
    replace_field("simulation.dt_s", default=1.0e-4, reason="resolves the braid-load mode (about 60 rad/s) and the 50 ms regulator lag"),
)


@physics
def regulator_drive(u_up, u_dn, xf, xs, p, cocontraction, sign, full_scale, dead_band, gain, p_max, tf_up, ts_up,
                    w_up, tf_dn, ts_dn, w_dn, dt):
    """One step of a regulator driven by ``cocontraction + sign * u`` (clipped to [0, 1]), with the
    command delayed by the fill dead time (``u_up``) and by the vent dead time (``u_dn``).

    Returns the new fast and slow states, the new output pressure [Pa] and its mean over the step.
    """
    c_up = min(max(cocontraction + sign * u_up, 0.0), 1.0)
    c_dn = min(max(cocontraction + sign * u_dn, 0.0), 1.0)
    t_up = regulator_setpoint(full_scale * c_up, dead_band, gain, p_max)
    t_dn = regulator_setpoint(full_scale * c_dn, dead_band, gain, p_max)
    target = t_up if t_up > p else (t_dn if t_dn < p else p)
    xf2, xs2, p2 = regulator_step(xf, xs, p, target, dt, tf_up, ts_up, w_up, tf_dn, ts_dn, w_dn)
    return xf2, xs2, p2, 0.5 * (p + p2)


@physics_inline
def actuate(u_delayed_0, u_delayed_1, reg_fast, reg_slow, reg_p, regulator_command_full_scale_v, regulator_dead_band_v,
            regulator_gain_pa_per_v, regulator_p_max_pa, regulator_up_tau_fast_s, regulator_up_tau_slow_s,
            regulator_up_weight_fast, regulator_down_tau_fast_s, regulator_down_tau_slow_s,
            regulator_down_weight_fast, dt):
    """The regulator over one step (see the module docstring)."""
    xf, xs, p, pm = regulator_drive(u_delayed_0, u_delayed_1, reg_fast, reg_slow, reg_p, 0.0, 1.0,
                                    regulator_command_full_scale_v, regulator_dead_band_v, regulator_gain_pa_per_v,
                                    regulator_p_max_pa, regulator_up_tau_fast_s, regulator_up_tau_slow_s,
                                    regulator_up_weight_fast, regulator_down_tau_fast_s, regulator_down_tau_slow_s,
                                    regulator_down_weight_fast, dt)
    return xf, xs, p, pm


@physics_inline
def rhs(q, qd, pressure_mean, muscle_thread_length_m, muscle_turns, muscle_rest_length_m,
        muscle_braid_stiffness_n_per_m, muscle_damping_n_s_per_m, load_mass_kg, load_damping_n_s_per_m, l_init,
        weight_n):
    """(dq, dq', tension [N], gauge pressure [Pa]) of the muscle and the hanging load."""
    l = muscle_length(q, l_init, 1.0, 0.0)
    Tn = tension(pressure_mean, l, -qd, muscle_thread_length_m, muscle_turns, muscle_rest_length_m,
                 muscle_braid_stiffness_n_per_m, muscle_damping_n_s_per_m)
    qdd = acceleration(Tn, q, qd, load_mass_kg, 1.0, 0.0, 0.0, load_damping_n_s_per_m, weight_n)
    return qd, qdd, Tn, pressure_mean


@physics_inline
def measure(q):
    """The stroke [m]: contraction from the initial length (the hanging mass's rise)."""
    return q


@physics_inline
def valid(q, muscle_thread_length_m, l_init):
    """Muscle length inside (1e-3 L, L)."""
    l = muscle_length(q, l_init, 1.0, 0.0)
    return (l > 1e-3 * muscle_thread_length_m) & (l < muscle_thread_length_m)


def equilibrium_length(p_gauge, force, L, n, l_rest, k_braid, iterations: int = 80) -> np.ndarray:
    """Muscle length [m] at which :func:`pamtune.models.muscle.tension` at rest equals ``force``
    (bisection on (L/sqrt(3), L), where the tension grows with the length). Arrays broadcast."""
    p_gauge, force, L, n, l_rest, k_braid = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in
                                                                  (p_gauge, force, L, n, l_rest, k_braid)))
    lo = L / np.sqrt(3.0)
    hi = L * (1.0 - 1e-12)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        T = tension(p_gauge, mid, 0.0, L, n, l_rest, k_braid, 0.0)
        below = T < force
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def derive(v: Mapping[str, Any], dt: float) -> dict[str, np.ndarray]:
    """Weight and the initial muscle length (the only derived quantities)."""
    weight = v["load_mass_kg"] * v["load_gravity_m_per_s2"]
    l0 = equilibrium_length(v["initial_pressure_pa"], weight, v["muscle_thread_length_m"], v["muscle_turns"],
                            v["muscle_rest_length_m"], v["muscle_braid_stiffness_n_per_m"])
    return {"weight_n": weight, "l_init": l0}


def initial(v: Mapping[str, Any]) -> dict[str, np.ndarray]:
    p0 = v["initial_pressure_pa"]
    return {"reg_fast": p0, "reg_slow": p0, "reg_p": p0}


PLANT = Plant(
    name="regulator-muscle",
    description="a muscle on a proportional pressure regulator (dead band, dead time, up/down lags, saturation) "
                "lifting a hanging load",
    fields=MUSCLE_FIELDS + REGULATOR_FIELDS + LOAD_FIELDS + INITIAL_FIELDS + CONTROLLER_FIELDS,
    states=("q", "qd"),
    kinematics={"q": "qd"},
    memory=("reg_fast", "reg_slow", "reg_p"),
    inputs=("pressure_mean",),
    outputs=("tension_n", "pressure_gauge_pa"),
    derived=("weight_n", "l_init"),
    derive=derive, initial=initial,
    rhs=rhs, actuate=actuate, measure=measure, valid=valid,
    command_delays=("regulator.up_dead_time_s", "regulator.down_dead_time_s"),
    peak=("pressure_gauge_pa", "max_pressure_pa"),
    unit="m",
)
