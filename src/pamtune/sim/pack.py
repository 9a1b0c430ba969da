"""Packing a parameter set and per-instance overrides into the kernel's arrays.

Any kernel field (see :data:`pamtune.params.spec.KERNEL_FIELDS`) may be given per instance as an
array; scalars broadcast. This is how gains, set-points and plant parameters become batch
dimensions.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from ..control.pid import CORRECTIONS
from ..errors import ConfigError
from ..models import gas, geometry, valves
from ..models.valves import LAWS
from ..params import ParameterSet
from ..params.spec import FIELD_BY_KEY, KERNEL_FIELDS, KERNEL_INDEX
from . import kernel as K

#: Short names accepted for the most used per-instance inputs.
ALIASES = {"kp": "controller.kp", "ki": "controller.ki", "kd": "controller.kd",
           "tf": "controller.derivative_filter_s", "setpoint_weight": "controller.setpoint_weight",
           "setpoint": "scenario.setpoint", "supply": "supply.gauge_pressure_pa"}


def resolve_key(key: str) -> str:
    """Map an alias or ``section__name`` to a ``section.name`` kernel field, or raise."""
    k = ALIASES.get(key, key.replace("__", "."))
    if k not in KERNEL_INDEX:
        if k in FIELD_BY_KEY:
            raise ConfigError(key, "(per-instance array)", f"a per-instance field; '{k}' is batch-wide")
        raise ConfigError(key, "(input)", "a per-instance field: " + ", ".join(list(ALIASES) + list(KERNEL_INDEX)))
    return k


def batch_size(inputs: Mapping[str, Any]) -> int:
    """The common length of the array inputs (1 if all are scalars)."""
    n = 1
    for key, v in inputs.items():
        a = np.asarray(v, dtype=float)
        if a.ndim > 1:
            raise ConfigError(key, f"array of shape {a.shape}", "a scalar or a 1-D array")
        if a.ndim == 1:
            if n not in (1, a.size) and a.size != 1:
                raise ConfigError(key, f"array of length {a.size}", f"length {n}, matching the other inputs, or a scalar")
            n = max(n, a.size)
    return n


#: Per-instance load fields by load type: the kernel reads only those of the configured load, so
#: an input of another load's field would be ignored and is rejected instead.
LOAD_FIELDS: dict[str, tuple[str, ...]] = {
    "mass_spring": ("load.mass_kg", "load.gravity_m_per_s2", "load.spring_n_per_m", "load.initial_position_m"),
    "arm": ("load.inertia_kg_m2", "load.pulley_radius_m", "load.spring_n_m_per_rad", "load.spring_rest_angle_deg",
            "load.joint_damping_n_m_s_per_rad", "load.initial_angle_deg"),
}


def pack(params: ParameterSet, inputs: Mapping[str, Any] | None = None, n: int | None = None,
         initial_y: Any = None, cap: Any = np.inf) -> np.ndarray:
    """Build the ``(n, N_PARAMS)`` parameter matrix.

    Parameters
    ----------
    params : ParameterSet
        Base values.
    inputs : mapping
        Per-instance overrides (scalars or arrays of length n), keys as in :func:`resolve_key`.
        Every per-instance field takes effect: the derived rows are computed from each row's own
        values by :func:`derive`.
    n : int, optional
        Batch size (default: from the inputs).
    cap : float or array
        Early-stop threshold of the capped objective (see :func:`options`).
    initial_y : float or array, optional
        Start each instance at rest at this output (measurement units) instead of the parameter
        set's initial coordinate; the muscle's initial gas mass is then the one that holds the
        load there (see :func:`pamtune.sim.equilibrium.holding_gas_mass`). A NaN entry keeps that
        instance's own initial state (vented muscle at its initial length).

    Raises
    ------
    ConfigError
        An input is out of its field's range, belongs to a load the parameter set does not use,
        or breaks a cross-field constraint of :class:`~pamtune.params.ParameterSet` in some row.
    """
    inputs = dict(inputs or {})
    resolved = {resolve_key(k): v for k, v in inputs.items()}
    if n is None:
        n = batch_size(resolved)
    load = params["load.type"]
    P = np.empty((n, K.N_PARAMS))
    for f in KERNEL_FIELDS:
        P[:, KERNEL_INDEX[f.key]] = params[f.key]
    for key, v in resolved.items():
        if key.startswith("load.") and key not in LOAD_FIELDS[load]:
            raise ConfigError(key, "(per-instance input)",
                              f"a field of the configured '{load}' load: " + ", ".join(LOAD_FIELDS[load]))
        a = np.asarray(v, dtype=float)
        f = FIELD_BY_KEY[key]
        bad = ~np.isfinite(a) | ((a < f.lo) if f.lo is not None else False) | ((a > f.hi) if f.hi is not None else False)
        if np.any(bad):
            val = a.flat[int(np.argmax(bad))] if a.ndim else float(a)
            raise ConfigError(key, float(val), f"finite numbers in [{f.lo:g}, {f.hi:g}] {f.unit}")
        P[:, KERNEL_INDEX[key]] = a
    derive(P, params)
    P[:, K.I_CAP] = cap
    if initial_y is not None:
        from .equilibrium import holding_gas_mass
        y = np.broadcast_to(np.asarray(initial_y, dtype=float), (n,))
        for i in np.nonzero(np.isfinite(y))[0]:
            q = y[i] / P[i, K.I_SCALE]
            P[i, K.I_Q0] = q
            P[i, K.I_M0] = holding_gas_mass(P[i], float(q))
    return P


def _column(P: np.ndarray, key: str) -> np.ndarray:
    return P[:, KERNEL_INDEX[key]]


def check_rows(P: np.ndarray) -> None:
    """The cross-field constraints of :class:`~pamtune.params.ParameterSet`, row by row: the rest
    and initial lengths below the thread length, the initial length above ``L/sqrt(3)``.

    Raises
    ------
    ConfigError
        Naming the field and the first row's value that breaks a constraint.
    """
    L = _column(P, "muscle.thread_length_m")
    for key in ("muscle.rest_length_m", "muscle.initial_length_m"):
        bad = ~(_column(P, key) < L)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ConfigError(key, float(_column(P, key)[i]),
                              f"a length below muscle.thread_length_m = {L[i]:g} m (the braid thread; instance {i})")
    lz = L / math.sqrt(3.0)
    l0 = _column(P, "muscle.initial_length_m")
    bad = ~(l0 > lz)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ConfigError("muscle.initial_length_m", float(l0[i]),
                          f"a length above the zero-force length L/sqrt(3) = {lz[i]:.5f} m (instance {i})")


def derive(P: np.ndarray, params: ParameterSet, initial_state: bool = True) -> None:
    """Fill the derived rows of ``P`` (:data:`pamtune.sim.kernel.DERIVED`) from its per-instance
    columns: the one derivation from per-instance parameters to what the kernel integrates, used
    by every path (:func:`pack`, the virtual bench, the dynamic fit).

    Parameters
    ----------
    P : ndarray
        ``(n, N_PARAMS)`` (or ``(N_PARAMS,)``) matrix whose kernel-field columns are set; changed
        in place.
    params : ParameterSet
        Only its batch-wide fields are read (``load.type``, ``pwm.start_phase``); every number comes
        from ``P``'s own row.
    initial_state : bool
        Also set the initial coordinate and gas mass (eq. 6.5: the gas mass at the initial length
        and ``gas.initial_pressure_pa``). False keeps them (a state already placed elsewhere).
    """
    if P.ndim == 1:
        derive(P[None, :], params, initial_state)  # a view: fills P
        return
    check_rows(P)
    c = lambda key: _column(P, key)  # noqa: E731
    if params["load.type"] == "mass_spring":
        P[:, K.I_M] = c("load.mass_kg")
        P[:, K.I_RQ] = 1.0
        P[:, K.I_KQ] = c("load.spring_n_per_m")
        P[:, K.I_QS] = 0.0
        P[:, K.I_CQ] = 0.0
        P[:, K.I_G] = c("load.mass_kg") * c("load.gravity_m_per_s2")
        P[:, K.I_QREF] = c("load.initial_position_m")
        P[:, K.I_SCALE] = 1.0
    else:
        deg = math.pi / 180.0
        P[:, K.I_M] = c("load.inertia_kg_m2")
        P[:, K.I_RQ] = c("load.pulley_radius_m")
        P[:, K.I_KQ] = c("load.spring_n_m_per_rad")
        P[:, K.I_QS] = c("load.spring_rest_angle_deg") * deg
        P[:, K.I_CQ] = c("load.joint_damping_n_m_s_per_rad")
        P[:, K.I_G] = 0.0
        P[:, K.I_QREF] = c("load.initial_angle_deg") * deg
        P[:, K.I_SCALE] = 1.0 / deg
    P[:, K.I_PWM0] = 1.0 if params["pwm.start_phase"] == "on" else 0.0
    # the per-instance constants of the step (kernel.CONSTANTS), each from the model function or
    # factor it stands for: the step then multiplies by them instead of dividing
    T = c("gas.temperature_k")
    b = c("valve.critical_pressure_ratio")
    patm = c("gas.atmospheric_pressure_pa")
    psup = c("supply.gauge_pressure_pa")
    P[:, K.I_KN] = geometry.turns_factor(c("muscle.turns"))
    P[:, K.I_RT] = c("gas.gas_constant_j_per_kg_k") * T
    P[:, K.I_INVM] = 1.0 / P[:, K.I_M]
    P[:, K.I_VGAIN] = valves.iso6358_gain(c("valve.sonic_conductance_m3_per_s_pa"), T)
    P[:, K.I_VINV1MB] = 1.0 / (1.0 - b)
    P[:, K.I_VEXP] = c("valve.empirical_s") + c("valve.empirical_f")
    P[:, K.I_PSA] = patm + psup
    P[:, K.I_INVPSA] = 1.0 / (patm + psup)
    P[:, K.I_INVPATM] = 1.0 / patm
    P[:, K.I_INVDPREF] = 1.0 / np.maximum(psup, 1.0)   # eq 6.6 reference difference (guarded for a zero supply)
    if initial_state:
        P[:, K.I_Q0] = P[:, K.I_QREF]
        # eq. 6.5: initial gas mass at the initial length and pressure
        V0 = geometry.volume(P[:, K.I_L_INIT], P[:, K.I_THREAD], P[:, K.I_TURNS])
        P[:, K.I_M0] = gas.gas_mass(c("gas.initial_pressure_pa"), V0, P[:, K.I_R], P[:, K.I_T])


def timing(params: Any, *, duration_s: float | None = None, dt_s: float | None = None) -> tuple[float, int, int, int]:
    """The run's step ``dt`` [s], number of steps, controller decimation (steps per controller
    sample) and sensor dead time in controller samples, checked; shared by every backend."""
    dt = float(dt_s if dt_s is not None else params["simulation.dt_s"])
    dur = float(duration_s if duration_s is not None else params["scenario.duration_s"])
    if not (dt > 0 and math.isfinite(dt)):
        raise ConfigError("dt_s", dt_s, "a positive step in seconds")
    if not (dur > 0 and math.isfinite(dur)):
        raise ConfigError("duration_s", duration_s, "a positive duration in seconds")
    n_steps = int(round(dur / dt))
    rate = params["controller.rate_hz"]
    ctrl_every = 1 if rate <= 0 else max(1, int(round(1.0 / (rate * dt))))
    delay = int(round(params["sensor.delay_s"] / (ctrl_every * dt)))
    return dt, n_steps, ctrl_every, delay


def options(params: ParameterSet, *, record_every: int = 0, stop_on_cross: bool = False,
            cap_metric: str | None = None, duration_s: float | None = None, dt_s: float | None = None,
            method: str | None = None) -> tuple[np.ndarray, float]:
    """Batch-wide integer options and the step ``dt``.

    Returns
    -------
    (ndarray, float)
        ``opts`` (int64, :data:`pamtune.sim.kernel.OPT_NAMES`) and ``dt`` [s].
    """
    dt, n_steps, ctrl_every, delay = timing(params, duration_s=duration_s, dt_s=dt_s)
    meth = method or params["simulation.method"]
    if meth not in ("euler", "rk4"):
        raise ConfigError("simulation.method", meth, "'euler' or 'rk4'")
    caps = {None: -1, "iae": 0, "itae": 1, "ise": 2}
    if cap_metric not in caps:
        raise ConfigError("cap_metric", cap_metric, "one of iae, itae, ise")
    n_rec = 0 if record_every <= 0 else (n_steps + record_every - 1) // record_every
    opts = np.zeros(len(K.OPT_NAMES), dtype=np.int64)
    opts[K.OPT_N_STEPS] = n_steps
    opts[K.OPT_CTRL_EVERY] = ctrl_every
    opts[K.OPT_DELAY] = delay
    opts[K.OPT_REC_EVERY] = max(record_every, 1)
    opts[K.OPT_N_REC] = n_rec
    opts[K.OPT_METHOD] = K.METHOD_RK4 if meth == "rk4" else K.METHOD_EULER
    opts[K.OPT_LAW] = LAWS[params["valve.law"]]
    opts[K.OPT_AW] = params["controller.anti_windup"] == "clamp"
    opts[K.OPT_DMEAS] = params["controller.derivative"] == "measurement"
    opts[K.OPT_CORR] = CORRECTIONS[params["controller.correction"]]
    opts[K.OPT_STOP_CROSS] = bool(stop_on_cross)
    opts[K.OPT_CAP_METRIC] = caps[cap_metric]
    return opts, dt
