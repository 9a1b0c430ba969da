"""The thesis's rig on the harness: one muscle, an on/off fill/exhaust valve pair driven by PWM, a
1-DoF load (mass-spring of Table 1, or the arm of ``thesis-arm``).

Plant ``pam-valves``; parameter sets ``thesis-table1`` and ``thesis-arm``. It is the same model as
the classic kernel (:mod:`pamtune.sim.kernel`), composed from the same :mod:`pamtune.models`
functions, and its per-instance packing *is* the classic :func:`pamtune.sim.pack.pack` (the one
place the load constants, the initial gas mass and the ``initial_y`` equilibrium are derived), so
the two agree to rounding (tested to 1e-9 relative against the classic reference backend).

Actuation (:func:`actuate`): the PID output ``u > 0`` is the fill valve's PWM duty, ``u < 0`` the
exhaust valve's; each valve's PWM capacitor advances with its toggle located inside the step
(:func:`pamtune.models.pwm.pwm_step`), and each valve's opening follows the PWM output with the
exact first-order lag of :func:`pamtune.models.pwm.valve_opening_step`; ``rhs`` sees the openings'
step means.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..models._jit import physics_inline
from ..models.gas import pressure_rt
from ..models.geometry import volume_k
from ..models.loads import acceleration_r, muscle_length
from ..models.muscle import tension_k
from ..models.pwm import pwm_step, pwm_step_r, valve_filter, valve_opening_step
from ..models.valves import LAWS, flow_r
from ..params.spec import FIELDS, KERNEL_FIELDS, KERNEL_INDEX
from .protocol import Plant, ident

#: Names of the classic kernel's derived columns (pamtune.sim.kernel.DERIVED) on the harness.
DERIVED_NAMES = ["load_M", "load_r", "load_k", "load_q_s", "load_c_q", "load_g", "load_q_ref", "load_scale",
                 "q0", "m0"]


#: Per-instance constants of the step, computed once per instance (those of the classic packing,
#: :data:`pamtune.sim.kernel.CONSTANTS`, then the PWM's ``f dt`` and ``1/(f dt)``), so that no step
#: divides by a per-instance constant or takes its square root.
CONSTANT_NAMES = ("k_n", "rt", "inv_M", "valve_gain", "valve_inv_1mb", "valve_exponent", "p_supply", "inv_p_supply",
                  "inv_patm", "inv_dp_ref", "pwm_fdt", "pwm_inv_fdt")


#: pwm.start_phase as the compile-time constant of :func:`actuate` (1.0 = on-phase first)
START_PHASES = {"on": 1, "off": 0}


@physics_inline
def _actuate_phase(u, pwm_q_fill, pwm_on_fill, pwm_q_exh, pwm_on_exh, a_fill, a_exh, pwm_fdt, pwm_inv_fdt, valve_k,
                   valve_kbar, pwm_idle_q, pwm_idle_on, pwm_start_phase):
    """PWM of both valves and their openings over one step (see the module docstring).

    Only the valve on the side of ``sign(u)`` modulates; the other one's duty is 0, and
    :func:`pamtune.models.pwm.pwm_step` at duty 0 returns a state that does not depend on its
    input state (checked per instance in :func:`pack`: ``pwm_idle_q``, ``pwm_idle_on``, mean 0).
    So one PWM step per lane is computed instead of two, with identical results.
    """
    fill = u > 0.0
    duty = u if fill else (-u if u < 0.0 else 0.0)
    on_idle = 1.0 * pwm_start_phase
    q1, on1, mean1 = pwm_step_r(pwm_q_fill if fill else pwm_q_exh, pwm_on_fill if fill else pwm_on_exh, duty,
                                pwm_fdt, pwm_inv_fdt, on_idle)
    qf = q1 if fill else pwm_idle_q
    onf = on1 if fill else pwm_idle_on
    mean_f = mean1 if fill else 0.0
    qe = pwm_idle_q if fill else q1
    one = pwm_idle_on if fill else on1
    mean_e = 0.0 if fill else mean1
    af_end, af = valve_opening_step(a_fill, mean_f, valve_k, valve_kbar)
    ae_end, ae = valve_opening_step(a_exh, mean_e, valve_k, valve_kbar)
    return qf, onf, qe, one, af_end, ae_end, af, ae


actuate = _actuate_phase


@physics_inline
def rhs(q, qd, m, fill_opening, exhaust_opening, muscle_thread_length_m, muscle_initial_length_m,
        muscle_rest_length_m, muscle_braid_stiffness_n_per_m, muscle_damping_n_s_per_m, gas_atmospheric_pressure_pa,
        valve_critical_pressure_ratio, valve_empirical_m_max_kg_per_s, load_r, load_k, load_q_s, load_c_q, load_g,
        load_q_ref, k_n, rt, inv_M, valve_gain, valve_inv_1mb, valve_exponent, p_supply, inv_p_supply, inv_patm,
        inv_dp_ref, valve_law):
    """(dq, dq', dm, tension [N], gauge pressure [Pa]) of the muscle, chamber, valves and load
    (the per-instance constants ``k_n`` ... ``inv_dp_ref``: :data:`CONSTANT_NAMES`; at most 30
    arguments: CPython passes more as ``*args``, which numba cannot inline)."""
    L = muscle_thread_length_m
    l = muscle_length(q, muscle_initial_length_m, load_r, load_q_ref)
    V = volume_k(l, L, k_n)
    P = pressure_rt(m, V, rt)
    inv_P = 1.0 / P
    patm = gas_atmospheric_pressure_pa
    Tn = tension_k(P - patm, l, -load_r * qd, L, k_n, muscle_rest_length_m, muscle_braid_stiffness_n_per_m,
                   muscle_damping_n_s_per_m)
    qdd = acceleration_r(Tn, q, qd, inv_M, load_r, load_k, load_q_s, load_c_q, load_g)
    b = valve_critical_pressure_ratio
    # 1/max(p1, p2) of each valve from the chamber's 1/P and the ports' constant reciprocals
    inv_hi_in = inv_P if P > p_supply else inv_p_supply
    inv_hi_out = inv_P if P > patm else inv_patm
    mdot_in = flow_r(valve_law, p_supply, P, inv_hi_in, valve_gain, b, valve_inv_1mb, valve_empirical_m_max_kg_per_s,
                     valve_exponent, inv_dp_ref)
    mdot_out = flow_r(valve_law, P, patm, inv_hi_out, valve_gain, b, valve_inv_1mb, valve_empirical_m_max_kg_per_s,
                      valve_exponent, inv_dp_ref)
    return qd, qdd, fill_opening * mdot_in - exhaust_opening * mdot_out, Tn, P - patm


@physics_inline
def measure(q, load_scale):
    """The controlled output: mass height [m] or arm angle [deg]."""
    return q * load_scale


@physics_inline
def valid(q, m, muscle_thread_length_m, muscle_initial_length_m, load_r, load_q_ref):
    """Muscle length inside (1e-3 L, L) and a positive gas mass."""
    L = muscle_thread_length_m
    l = muscle_length(q, muscle_initial_length_m, load_r, load_q_ref)
    return (l > 1e-3 * L) & (l < L) & (m > 0.0)


def pack(params: Mapping[str, Any], inputs: Mapping[str, Any] | None, n: int | None, dt: float,
         initial_y: Any = None) -> tuple[dict[str, Any], int]:
    """Per-instance values from :func:`pamtune.sim.pack.pack` (the classic kernel's packing: the
    one derivation of the load constants, the initial gas mass and the ``initial_y`` equilibrium)."""
    from ..sim.pack import pack as classic_pack

    P = classic_pack(params, inputs, n=n, initial_y=initial_y)
    vals = values_from_matrix(P, dt)
    for f in FIELDS:
        if not f.kernel:
            vals[ident(f.key)] = params[f.key]
    return vals, P.shape[0]


def values_from_matrix(P: np.ndarray, dt: float) -> dict[str, Any]:
    """Per-instance values of this plant from the classic kernel's parameter matrix ``P``
    (:data:`pamtune.sim.kernel.KERNEL_FIELDS` columns, then :data:`pamtune.sim.kernel.DERIVED`)."""
    from ..sim import kernel as K

    n = P.shape[0]
    vals: dict[str, Any] = {ident(f.key): P[:, KERNEL_INDEX[f.key]] for f in KERNEL_FIELDS}
    for j, name in enumerate(DERIVED_NAMES):
        vals[name] = P[:, K.N_PARAMS - len(K.DERIVED) + j]
    vals["cap"] = P[:, K.I_CAP]
    tau = P[:, KERNEL_INDEX["valve.switching_time_s"]]
    k = np.empty(n)
    kbar = np.empty(n)
    for t in np.unique(tau):  # usually one value: the model's own function, not a copy of it
        sel = tau == t
        k[sel], kbar[sel] = valve_filter(float(t), dt)
    vals["valve_k"] = k
    vals["valve_kbar"] = kbar
    vals["init_q"] = vals["q0"]
    vals["init_m"] = vals["m0"]
    for s in ("qd", "pwm_q_fill", "pwm_q_exh", "a_fill", "a_exh"):
        vals["init_" + s] = np.zeros(n)
    # the capacitors wait, empty, in the start phase (the classic kernel's I_PWM0 column)
    on0 = P[:, K.I_PWM0]
    vals["init_pwm_on_fill"] = on0
    vals["init_pwm_on_exh"] = on0
    # the state of a PWM capacitor at duty 0, from the model itself (see _actuate_phase)
    f = P[:, KERNEL_INDEX["pwm.frequency_hz"]]
    iq = np.empty(n)
    ion = np.empty(n)
    for fv, ov in np.unique(np.stack([f, on0], axis=1), axis=0) if n else []:
        a = pwm_step(0.0, ov, 0.0, float(fv), dt, ov)
        b = pwm_step(0.5, 1.0 - ov, 0.0, float(fv), dt, ov)
        if a != b or a[2] != 0.0:  # pragma: no cover - the PWM model changed: the shortcut is invalid
            raise RuntimeError("pamtune.models.pwm.pwm_step at duty 0 now depends on its state; "
                               "pamtune.plants.valves._actuate_phase must compute both valves")
        sel = (f == fv) & (on0 == ov)
        iq[sel], ion[sel] = a[0], a[1]
    vals["pwm_idle_q"] = iq
    vals["pwm_idle_on"] = ion
    # the per-instance constants of rhs: the classic packing's (pamtune.sim.pack.derive), and the
    # PWM's, which depend on the step
    for name in K.CONSTANTS:
        vals[name] = P[:, K.N_PARAMS - len(K.DERIVED) + K.DERIVED.index(name)]
    fdt = f * dt
    vals["pwm_fdt"] = fdt
    vals["pwm_inv_fdt"] = 1.0 / fdt
    return vals


PLANT = Plant(
    name="pam-valves",
    description="one muscle on an on/off fill/exhaust valve pair with PWM, 1-DoF load (thesis Table 1 / arm)",
    fields=tuple(FIELDS),
    states=("q", "qd", "m"),
    kinematics={"q": "qd"},
    memory=("pwm_q_fill", "pwm_on_fill", "pwm_q_exh", "pwm_on_exh", "a_fill", "a_exh"),
    inputs=("fill_opening", "exhaust_opening"),
    outputs=("tension_n", "pressure_gauge_pa"),
    derived=tuple(DERIVED_NAMES) + ("valve_k", "valve_kbar", "pwm_idle_q", "pwm_idle_on") + CONSTANT_NAMES,
    rhs=rhs, actuate=actuate, measure=measure, valid=valid,
    switches={"valve.law": LAWS, "pwm.start_phase": START_PHASES},
    peak=("pressure_gauge_pa", "max_pressure_pa"),
    unit="m or deg",
    pack=pack,
)
