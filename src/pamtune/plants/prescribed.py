"""A muscle driven by a prescribed (measured) gauge-pressure trace, with a choice of force model.

Plant ``prescribed-pressure``; parameter sets ``prescribed-dmsp10`` (Gaylord + braid) and
``prescribed-tondu`` (Tondu-Lopez); any set with ``muscle.force_model = "klute-hannaford"`` or
``"elastic"``.

Actuation (:func:`actuate`)
    The pressure is *given*: the harness's replayed input (``scenario=Scenario.replay_input(table)``,
    a table of ``(t, gauge pressure [Pa])``, interpolated linearly and read at the middle of each
    step) is the muscle's gauge pressure (negative values clipped to 0). The controller output is
    not used: an open-loop replay of a recorded pressure, for identification of the muscle and load
    from a measured pressure (the real rigs of ``../shared/data/real/`` record it). Without a
    replayed trace the plant cannot be compiled (an error says so).
Muscle force (compile-time switch ``muscle.force_model``)
    ``gaylord``: :func:`pamtune.models.muscle.tension` (Gaylord + braid + dashpot), the muscle of
    ``regulator-muscle``; ``tondu-lopez``, ``klute-hannaford`` and ``elastic``: the static models
    that ``pamtune fit static`` fits, compiled from their one definition in
    :mod:`pamtune.models.force_models` (:func:`~pamtune.models.force_models.tondu_lopez_tension`,
    :func:`~pamtune.models.force_models.klute_hannaford_tension` with its 6-point Gauss-Legendre
    wall integral, :func:`~pamtune.models.force_models.elastic_model_tension`); the ``force.*``
    fields are their parameters with the same names (Klute-Hannaford and elastic take ``L``, ``n``
    and ``l0`` from ``[muscle]``), plus the braid beyond the rest length and the dashpot:
    ``T = max(F_model(p, l) + k_braid max(l - l0, 0), 0) + c l'``. So a fitted static muscle can be
    simulated: copy its parameters into ``[force]`` and ``muscle.rest_length_m`` (and
    ``thread_length_m``/``turns``).
Load
    The hanging load of ``regulator-muscle`` (``q`` the rise [m] from the initial equilibrium).
Initial state
    At rest at ``initial.pressure_pa`` with the chosen force model (bisection in :func:`derive`);
    the replayed trace should start at that pressure.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..models._jit import physics, physics_inline
from ..models.force_models import elastic_model_tension, klute_hannaford_tension, tondu_lopez_tension
from ..models.loads import acceleration, muscle_length
from ..models.muscle import braid_tension, dashpot_tension, tension
from .protocol import Field, Plant, replace_field
# the output (stroke) and the valid domain are the regulator plant's: same muscle, same hanging load
from .regulator import INITIAL_FIELDS, LOAD_FIELDS, MUSCLE_FIELDS, measure, valid

FORCE_MODELS = {"gaylord": 0, "tondu-lopez": 1, "elastic": 2, "klute-hannaford": 3}


def F(section, name, default, unit, lo=None, hi=None, doc="", reason="", **kw) -> Field:
    return Field(section, name, default, unit, lo, hi, doc=doc, reason=reason, **kw)


FORCE_FIELDS = (
    F("muscle", "force_model", "gaylord", "", choices=tuple(FORCE_MODELS), doc="muscle force model (compile-time)",
      reason="gaylord: the simulator's own; tondu-lopez / klute-hannaford / elastic: the static models of "
             "pamtune fit static"),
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
    F("force", "wall_thickness_m", 1.5e-3, "m", 1e-4, 1e-2, doc="klute-hannaford: bladder wall thickness t0",
      reason="the klute-hannaford model's default (pamtune fit static)"),
    F("force", "c10_pa", 1.5e5, "Pa", 0.0, 2e7, doc="klute-hannaford: Mooney-Rivlin C10",
      reason="the klute-hannaford model's default (pamtune fit static)"),
    F("force", "c01_pa", 1.0e4, "Pa", 0.0, 2e7, doc="klute-hannaford: Mooney-Rivlin C01",
      reason="the klute-hannaford model's default (pamtune fit static)"),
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
def static_model_tension(model, p, l, L, n, l0, r0, alpha0, k0, k_a, k_p, beta, fs, delta, ks, t0, c10, c01):
    """Unclamped static tension [N] of force model ``model`` (1 tondu-lopez, 2 elastic,
    3 klute-hannaford: :data:`FORCE_MODELS`), from :mod:`pamtune.models.force_models`."""
    if model == 1:
        return tondu_lopez_tension(p, l, l0, r0, alpha0, k0, k_a, k_p)
    if model == 2:
        return elastic_model_tension(p, l, L, n, l0, beta, fs, delta, ks)
    return klute_hannaford_tension(p, l, L, n, l0, t0, c10, c01)


@physics
def model_tension(model, p, l, l_dot, L, n, l0, k_braid, c, r0, alpha0, k0, k_a, k_p, beta, fs, delta, ks,
                  t0, c10, c01):
    """Muscle tension [N] of force model ``model`` (:data:`FORCE_MODELS`; a compile-time constant in
    the harness), clamped at zero, plus the dashpot."""
    if model == 0:
        return tension(p, l, l_dot, L, n, l0, k_braid, c)
    st = static_model_tension(model, p, l, L, n, l0, r0, alpha0, k0, k_a, k_p, beta, fs, delta, ks, t0, c10, c01)
    return max(st + braid_tension(l, l0, k_braid), 0.0) + dashpot_tension(l_dot, c)


@physics_inline
def actuate(replay):
    """The prescribed gauge pressure over this step (the replayed trace at mid-step, >= 0)."""
    return (max(replay, 0.0),)


@physics_inline
def rhs(q, qd, pressure_mean, muscle_force_model, muscle_thread_length_m, muscle_turns, muscle_rest_length_m,
        muscle_braid_stiffness_n_per_m, muscle_damping_n_s_per_m, force_rest_radius_m, force_rest_braid_angle_deg,
        force_k0, force_k_a, force_k_p_pa, force_beta_per_pa, force_bladder_force_n, force_bladder_length_m,
        force_bladder_stiffness_n_per_m, force_wall_thickness_m, force_c10_pa, force_c01_pa, load_mass_kg,
        load_damping_n_s_per_m, l_init, weight_n):
    """(dq, dq', tension [N], gauge pressure [Pa]) of the muscle and the hanging load."""
    l = muscle_length(q, l_init, 1.0, 0.0)
    Tn = model_tension(muscle_force_model, pressure_mean, l, -qd, muscle_thread_length_m, muscle_turns,
                       muscle_rest_length_m, muscle_braid_stiffness_n_per_m, muscle_damping_n_s_per_m,
                       force_rest_radius_m, force_rest_braid_angle_deg, force_k0, force_k_a, force_k_p_pa,
                       force_beta_per_pa, force_bladder_force_n, force_bladder_length_m,
                       force_bladder_stiffness_n_per_m, force_wall_thickness_m, force_c10_pa, force_c01_pa)
    qdd = acceleration(Tn, q, qd, load_mass_kg, 1.0, 0.0, 0.0, load_damping_n_s_per_m, weight_n)
    return qd, qdd, Tn, pressure_mean




def static_tension(v: Mapping[str, Any], p, l) -> np.ndarray:
    """The muscle's static tension at rest [N] (NumPy, per instance; the formula of
    :func:`model_tension` with no velocity), for the initial equilibrium."""
    g = {k: np.asarray(v[k], dtype=float) for k in v if not isinstance(v[k], str)}
    p = np.asarray(p, dtype=float)
    l = np.asarray(l, dtype=float)
    L, n, l0, kb = g["muscle_thread_length_m"], g["muscle_turns"], g["muscle_rest_length_m"], g["muscle_braid_stiffness_n_per_m"]
    model = FORCE_MODELS[str(v["muscle_force_model"])]
    if model == 0:
        return tension(p, l, 0.0 * l, L, n, l0, kb, 0.0)
    st = static_model_tension(model, p, l, L, n, l0, g["force_rest_radius_m"], g["force_rest_braid_angle_deg"],
                              g["force_k0"], g["force_k_a"], g["force_k_p_pa"], g["force_beta_per_pa"],
                              g["force_bladder_force_n"], g["force_bladder_length_m"],
                              g["force_bladder_stiffness_n_per_m"], g["force_wall_thickness_m"], g["force_c10_pa"],
                              g["force_c01_pa"])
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
                "force model gaylord, tondu-lopez, klute-hannaford or elastic",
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
