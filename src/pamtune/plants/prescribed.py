"""A muscle driven by a prescribed (measured) gauge-pressure trace, with a choice of force model.

Plant ``prescribed-pressure``; parameter sets ``prescribed-dmsp10`` (Gaylord + braid) and
``prescribed-tondu`` (Tondu-Lopez).

Actuation (:func:`actuate`)
    The pressure is *given*: the harness's replayed input (``scenario=Scenario.replay_input(table)``,
    a table of ``(t, gauge pressure [Pa])``, interpolated linearly and read at the middle of each
    step) is the muscle's gauge pressure (negative values clipped to 0). The controller output is
    not used: an open-loop replay of a recorded pressure, for identification of the muscle and load
    from a measured pressure (the real rigs of ``../shared/data/real/`` record it). Without a
    replayed trace the plant cannot be compiled (an error says so).
Muscle force (compile-time switch ``muscle.force_model``)
    ``gaylord``: :func:`pamtune.models.muscle.tension` (Gaylord + braid + dashpot), the muscle of
    ``regulator-muscle``; ``tondu-lopez`` and ``elastic``: the static models that
    ``pamtune fit static`` fits (:mod:`pamtune.models.force_models`, the ``force.*`` fields are
    their parameters with the same names), plus the braid beyond the rest length and the dashpot:
    ``T = max(F_model(p, l) + k_braid max(l - l0, 0), 0) + c l'``. So a fitted static muscle can be
    simulated: copy its parameters into ``[force]`` and ``muscle.rest_length_m``.
    ``klute-hannaford`` is not offered (its Mooney-Rivlin wall integral is NumPy quadrature, not
    yet a compiled function).
Load
    The hanging load of ``regulator-muscle`` (``q`` the rise [m] from the initial equilibrium).
Initial state
    At rest at ``initial.pressure_pa`` with the chosen force model (bisection in :func:`derive`);
    the replayed trace should start at that pressure.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from ..models._jit import physics, physics_inline
from ..models.loads import acceleration, muscle_length
from ..models.muscle import braid_tension, dashpot_tension, pressure_tension, tension
from .protocol import Field, Plant, replace_field
# the output (stroke) and the valid domain are the regulator plant's: same muscle, same hanging load
from .regulator import INITIAL_FIELDS, LOAD_FIELDS, MUSCLE_FIELDS, measure, valid

FORCE_MODELS = {"gaylord": 0, "tondu-lopez": 1, "elastic": 2}


def F(section, name, default, unit, lo=None, hi=None, doc="", reason="", **kw) -> Field:
    return Field(section, name, default, unit, lo, hi, doc=doc, reason=reason, **kw)


FORCE_FIELDS = (
    F("muscle", "force_model", "gaylord", "", choices=tuple(FORCE_MODELS), doc="muscle force model (compile-time)",
      reason="gaylord: the simulator's own; tondu-lopez / elastic: the static models of pamtune fit static"),
    F("force", "rest_radius_m", 0.005, "m", 1e-4, 0.1, doc="tondu-lopez: rest radius r0", reason="DMSP-10: 10 mm bore"),
    F("force", "rest_braid_angle_deg", 20.0, "deg", 5.0, 54.0, doc="tondu-lopez: rest braid angle alpha0",
      reason="the 20 deg of regulator-muscle's geometry"),
    F("force", "k0", 1.0, "-", 0.3, 5.0, doc="tondu-lopez: end-effect correction at high pressure",
      reason="1: the ideal cylinder"),
    F("force", "k_a", 0.0, "-", 0.0, 20.0, doc="tondu-lopez: extra correction at low pressure"),
    F("force", "k_p_pa", 1.0e5, "Pa", 1e3, 1e7, doc="tondu-lopez: pressure scale of the correction's decay"),
    F("force", "beta_per_pa", 0.0, "1/Pa", -1e-6, 1e-6, doc="elastic: pressure correction of the effective area"),
    F("force", "bladder_force_n", 0.0, "N", 0.0, 1e5, doc="elastic: saturating bladder resistance F_s"),
    F("force", "bladder_length_m", 0.005, "m", 1e-4, 0.5, doc="elastic: contraction over which it builds up"),
    F("force", "bladder_stiffness_n_per_m", 0.0, "N/m", -1e6, 1e6, doc="elastic: residual linear stiffness k_s"),
)

CONTROLLER_FIELDS = (
    replace_field("controller.kp", default=0.0, doc="unused: the pressure is prescribed (open loop)"),
    replace_field("controller.ki", default=0.0, doc="unused: the pressure is prescribed (open loop)"),
    replace_field("controller.kd", default=0.0, doc="unused: the pressure is prescribed (open loop)"),
    replace_field("scenario.setpoint", default=0.02, unit="m", doc="stroke reference for the IAE (open loop)"),
    replace_field("scenario.duration_s", default=2.0),
    replace_field("simulation.dt_s", default=1.0e-4, reason="resolves the braid-load mode (about 60 rad/s)"),
)


@physics
def tondu_lopez_force(p, l, l0, r0, alpha0_deg, k0, k_a, k_p):
    """Tondu-Lopez tension [N] (:class:`pamtune.models.force_models.TonduLopezModel`, unclamped)."""
    a0 = alpha0_deg * (math.pi / 180.0)
    ta = math.tan(a0)
    sa = math.sin(a0)
    a = 3.0 / (ta * ta)
    b = 1.0 / (sa * sa)
    k = k0 + k_a * np.exp(-p / k_p)
    eps = (l0 - l) / l0
    w = 1.0 - k * eps
    return math.pi * r0 * r0 * p * (a * w * w - b)


@physics
def elastic_force(p, l, L, n, l0, beta, fs, delta, ks):
    """pamtune's elastic model's tension [N] (:class:`pamtune.models.force_models.ElasticModel`, unclamped)."""
    dl = l0 - l
    return pressure_tension(p, l, L, n) * (1.0 - beta * p) - fs * np.tanh(dl / delta) - ks * dl


@physics
def model_tension(model, p, l, l_dot, L, n, l0, k_braid, c, r0, alpha0, k0, k_a, k_p, beta, fs, delta, ks):
    """Muscle tension [N] of force model ``model`` (0 gaylord, 1 tondu-lopez, 2 elastic; a
    compile-time constant in the harness), clamped at zero, plus the dashpot."""
    if model == 0:
        return tension(p, l, l_dot, L, n, l0, k_braid, c)
    if model == 1:
        st = tondu_lopez_force(p, l, l0, r0, alpha0, k0, k_a, k_p)
    else:
        st = elastic_force(p, l, L, n, l0, beta, fs, delta, ks)
    return max(st + braid_tension(l, l0, k_braid), 0.0) + dashpot_tension(l_dot, c)


@physics_inline
def actuate(replay):
    """The prescribed gauge pressure over this step (the replayed trace at mid-step, >= 0)."""
    return (max(replay, 0.0),)


@physics_inline
def rhs(q, qd, pressure_mean, muscle_force_model, muscle_thread_length_m, muscle_turns, muscle_rest_length_m,
        muscle_braid_stiffness_n_per_m, muscle_damping_n_s_per_m, force_rest_radius_m, force_rest_braid_angle_deg,
        force_k0, force_k_a, force_k_p_pa, force_beta_per_pa, force_bladder_force_n, force_bladder_length_m,
        force_bladder_stiffness_n_per_m, load_mass_kg, load_damping_n_s_per_m, l_init, weight_n):
    """(dq, dq', tension [N], gauge pressure [Pa]) of the muscle and the hanging load."""
    l = muscle_length(q, l_init, 1.0, 0.0)
    Tn = model_tension(muscle_force_model, pressure_mean, l, -qd, muscle_thread_length_m, muscle_turns,
                       muscle_rest_length_m, muscle_braid_stiffness_n_per_m, muscle_damping_n_s_per_m,
                       force_rest_radius_m, force_rest_braid_angle_deg, force_k0, force_k_a, force_k_p_pa,
                       force_beta_per_pa, force_bladder_force_n, force_bladder_length_m,
                       force_bladder_stiffness_n_per_m)
    qdd = acceleration(Tn, q, qd, load_mass_kg, 1.0, 0.0, 0.0, load_damping_n_s_per_m, weight_n)
    return qd, qdd, Tn, pressure_mean




def static_tension(v: Mapping[str, Any], p, l) -> np.ndarray:
    """The muscle's static tension at rest [N] (NumPy, per instance; the formula of
    :func:`model_tension` with no velocity), for the initial equilibrium."""
    g = {k: np.asarray(v[k], dtype=float) for k in v if not isinstance(v[k], str)}
    p = np.asarray(p, dtype=float)
    l = np.asarray(l, dtype=float)
    L, n, l0, kb = g["muscle_thread_length_m"], g["muscle_turns"], g["muscle_rest_length_m"], g["muscle_braid_stiffness_n_per_m"]
    model = str(v["muscle_force_model"])
    if model == "gaylord":
        return tension(p, l, 0.0 * l, L, n, l0, kb, 0.0)
    if model == "tondu-lopez":
        a0 = np.radians(g["force_rest_braid_angle_deg"])
        k = g["force_k0"] + g["force_k_a"] * np.exp(-p / g["force_k_p_pa"])
        st = np.pi * g["force_rest_radius_m"] ** 2 * p * (3.0 / np.tan(a0) ** 2 * (1.0 - k * (l0 - l) / l0) ** 2
                                                           - 1.0 / np.sin(a0) ** 2)
    else:
        dl = l0 - l
        st = (pressure_tension(p, l, L, n) * (1.0 - g["force_beta_per_pa"] * p)
              - g["force_bladder_force_n"] * np.tanh(dl / g["force_bladder_length_m"]) - g["force_bladder_stiffness_n_per_m"] * dl)
    return np.maximum(st + kb * np.maximum(l - l0, 0.0), 0.0)


def derive(v: Mapping[str, Any], dt: float) -> dict[str, np.ndarray]:
    """Weight and the initial muscle length (rest under the load at ``initial.pressure_pa``)."""
    weight = np.asarray(v["load_mass_kg"] * v["load_gravity_m_per_s2"], dtype=float)
    L = np.asarray(v["muscle_thread_length_m"], dtype=float)
    l0 = np.asarray(v["muscle_rest_length_m"], dtype=float)
    gaylord = str(v["muscle_force_model"]) == "gaylord"
    lo = L / np.sqrt(3.0) if gaylord else 0.3 * l0 + 0 * L
    hi = L * (1.0 - 1e-12) if gaylord else np.minimum(1.5 * l0, L * (1.0 - 1e-12))
    p0 = np.asarray(v["initial_pressure_pa"], dtype=float)
    for _ in range(60):   # the static tension grows with the length on the bracket
        mid = 0.5 * (lo + hi)
        below = static_tension(v, p0, mid) < weight
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return {"weight_n": weight, "l_init": 0.5 * (lo + hi)}


PLANT = Plant(
    name="prescribed-pressure",
    description="a muscle driven by a prescribed (replayed, measured) gauge-pressure trace, lifting a hanging load; "
                "force model gaylord, tondu-lopez or elastic",
    fields=MUSCLE_FIELDS + FORCE_FIELDS + LOAD_FIELDS + INITIAL_FIELDS + CONTROLLER_FIELDS,
    states=("q", "qd"),
    kinematics={"q": "qd"},
    memory=(),
    inputs=("pressure_mean",),
    outputs=("tension_n", "pressure_gauge_pa"),
    derived=("weight_n", "l_init"),
    derive=derive,
    rhs=rhs, actuate=actuate, measure=measure, valid=valid,
    switches={"muscle.force_model": FORCE_MODELS},
    peak=("pressure_gauge_pa", "max_pressure_pa"),
    unit="m",
)
