"""A fitted rig as a closed-loop plant: the parameter set that ``pamtune tune`` / ``simulate`` run.

``pamtune fit dynamic REC --config RIG.toml --out FITTED.toml`` writes a rig description with the
estimates in place (:mod:`pamtune.rigs.rig`). The rig model is open-loop and quasi-static (it
replays recorded inputs); tuning needs the compiled closed-loop plants of :mod:`pamtune.plants`.
:func:`rig_plant_mapping` maps a fitted rig onto the matching plant and its shipped parameter set:

``[plant] drive = "regulator"`` (rig A)
    plant ``hysteretic-muscle`` (set ``hysteretic-dmsp10``) when the rig has a Prandtl-Ishlinskii
    hysteresis with a positive radius, else ``regulator-muscle`` (set ``regulator-dmsp10``):

    * **copied**: every regulator constant (dead band, slope, saturation, dead times, fast and slow
      time constants and weights, up and down), the hanging load (``load.mass_kg = force_n / g``),
      the rest length, the hysteresis radius and spread (the plant has 4 plays, the rig 8: the same
      two-parameter family of :func:`pamtune.models.hysteresis.pi_radii` on 4 instead of 8 radii);
    * **projected**: the plants' muscle is Gaylord + braid (:func:`pamtune.models.muscle.tension`).
      A rig with that model (``gaylord``) maps exactly (thread length, turns, braid stiffness).
      Any other static model (``elastic``, ``klute-hannaford``: a bladder term, a pressure
      correction) has no field in the plant, so the plant's thread length, turns and braid
      stiffness are fitted (bounded least squares) to the rig's quasi-static stroke against the
      effective pressure on ``[0, p_max]`` with the load fixed at the fitted one; the residual
      (rms and max, in metres) is reported: it is what the plant gets wrong about the rig's statics;
    * **not represented** (listed in ``not_represented``): the stroke creep (the plants have none),
      a load spring; **not identified** by a quasi-static recording and kept at the set's values:
      the muscle's damping, the load's friction (the rig model has no inertia);
    * the controller, set-point, scenario, numerics, ``[labels]`` and ``[tuning]`` bounds are the
      set's; the set-point is checked against the rig's stroke at the regulator's saturation.

``[plant] drive = "valves"`` (rig B)
    plant ``pam-valves`` (classic schema, set ``thesis-table1``) for an ISO 6358 rig with a Gaylord
    muscle: geometry, braid stiffness, supply, the fill valve's conductance and critical ratio
    (pam-valves uses one conductance for both valves), gas constants copied; the hanging load and
    spring become the mass-spring load (the rig's spring is zero at the rest length, pam-valves'
    at the initial length: the weight is the load at the vented equilibrium, which is the initial
    length); the inertia is not identified (mass = weight / g). Not represented: an exhaust ratio
    other than 1, a valve dead time (pam-valves has a first-order lag), a dead volume, hysteresis,
    creep; the PWM frequency is not in the recording (the set's is used). The set's set-point is
    kept when reachable at the supply pressure, else half the reachable stroke.

``"pressure"`` (a replayed measured pressure: nothing to actuate) is not mapped (ConfigError).

>>> m = rig_plant_mapping("fitted_a.toml")
>>> m.params            # a PlantParams of hysteretic-muscle
>>> m.to_dict()["projection"]["rms_m"]
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError
from .rig import Rig, load_rig

__all__ = ["PlantMapping", "rig_plant_mapping", "load_rig_params"]

#: rig field -> plant field, copied as they are (same SI unit)
REGULATOR_COPY = ("dead_band_v", "gain_pa_per_v", "p_max_pa", "up_dead_time_s", "up_tau_fast_s", "up_tau_slow_s",
                  "up_weight_fast", "down_dead_time_s", "down_tau_fast_s", "down_tau_slow_s", "down_weight_fast")


@dataclass
class PlantMapping:
    """A fitted rig mapped onto a plant.

    Attributes
    ----------
    params : PlantParams
        The plant's parameter set (the shipped set with the rig's values in place).
    plant, base : str
        The plant and the shipped set it started from.
    copied : dict
        Plant field -> ``{"value", "from"}`` for values taken over unchanged.
    projection : dict
        Fields fitted to the rig's static stroke curve (``fields``), its ``rms_m``/``max_m``
        residual, the pressure range, the start (direct) mapping's residual; empty for a Gaylord rig.
    not_represented : list of str
        What of the rig the plant leaves out, with the rig's values.
    kept : dict
        Plant fields the rig does not identify, kept at the set's values.
    trusted : bool or None
        The fit's own verdict (None: the file does not say).
    problems : list of str
    """

    params: Any
    plant: str
    base: str
    rig_name: str
    source: str | None
    copied: dict[str, dict[str, Any]] = field(default_factory=dict)
    projection: dict[str, Any] = field(default_factory=dict)
    not_represented: list[str] = field(default_factory=list)
    kept: dict[str, float] = field(default_factory=dict)
    trusted: bool | None = None
    problems: list[str] = field(default_factory=list)
    reachable_stroke_m: float = math.nan
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"rig": self.rig_name, "fitted_rig_file": self.source, "plant": self.plant, "base_set": self.base,
                "copied": self.copied, "projection": self.projection, "not_represented": self.not_represented,
                "kept_from_set": self.kept, "fit_trusted": self.trusted, "fit_problems": self.problems,
                "reachable_stroke_m": self.reachable_stroke_m, "notes": self.notes}

    def lines(self) -> list[str]:
        """Human-readable summary (one item per line)."""
        out = [f"fitted rig {self.rig_name} ({self.source}) as plant {self.plant} (from set {self.base})"]
        if self.projection:
            pr = self.projection
            out.append(f"muscle: {pr['rig_model']} model projected on the plant's Gaylord + braid muscle "
                       f"({', '.join(pr['fields'])}): static stroke error rms {1e3 * pr['rms_m']:.2f} mm, "
                       f"max {1e3 * pr['max_m']:.2f} mm over 0-{pr['p_max_pa'] / 1e5:.2f} bar")
        for s in self.not_represented:
            out.append(f"not represented: {s}")
        if self.trusted is False:
            out.append("the fit was NOT trusted: " + "; ".join(self.problems))
        return out


def _gaylord_stroke(p: np.ndarray, W: float, L: float, n: float, l0: float, kb: float) -> np.ndarray:
    from ..plants.regulator import equilibrium_length

    le = equilibrium_length(p, W, L, n, l0, kb)
    return le[0] - le


def _project_muscle(rig: Rig, W: float, p_max: float) -> tuple[dict[str, float], dict[str, Any]]:
    """Gaylord thread length, turns and braid stiffness whose static stroke (load ``W``) is closest
    to the rig's on ``[0, p_max]`` (bounded least squares from the rig's own geometry)."""
    from scipy.optimize import least_squares

    from .simulate import equilibrium_table

    l0, L, n = rig.geometry()
    kb = rig.get("muscle.braid_stiffness_n_per_m")
    p, l_rig = equilibrium_table(rig, p_max, 121)
    s_rig = l_rig[0] - l_rig
    ang0 = math.degrees(math.acos(l0 / L))

    def unpack(x):
        return l0 / math.cos(math.radians(x[0])), math.exp(x[1]), math.exp(x[2])

    def resid(x):
        Lp, npl, kbp = unpack(x)
        return _gaylord_stroke(p, W, Lp, npl, l0, kbp) - s_rig

    x0 = np.array([min(max(ang0, 5.5), 54.0), math.log(n), math.log(min(max(kb, 1.1e2), 0.9e9))])
    e0 = resid(x0)
    r = least_squares(resid, x0, bounds=([5.0, math.log(1e-2), math.log(1e2)], [54.5, math.log(1e3), math.log(1e9)]),
                      x_scale=[5.0, 0.5, 1.0])
    Lp, npl, kbp = unpack(r.x)
    e = resid(r.x)
    vals = {"muscle.thread_length_m": Lp, "muscle.turns": npl, "muscle.braid_stiffness_n_per_m": kbp}
    info = {"rig_model": rig.model, "fields": list(vals), "values": vals,
            "equivalent_braid_angle_deg": float(r.x[0]),
            "rms_m": float(np.sqrt(np.mean(e ** 2))), "max_m": float(np.max(np.abs(e))),
            "p_max_pa": float(p_max), "rig_stroke_at_p_max_m": float(s_rig[-1]),
            "direct_mapping_rms_m": float(np.sqrt(np.mean(e0 ** 2))),
            "how": "bounded least squares on the quasi-static stroke against the effective pressure, "
                   "121 points on [0, p_max], load fixed at the fitted one"}
    return vals, info


def rig_plant_mapping(rig: Rig | str | Path, base: str | None = None) -> PlantMapping:
    """Map a (fitted) rig onto the matching plant's parameter set (see the module docstring).

    Parameters
    ----------
    rig : Rig or path
        A rig description, usually the ``--out`` file of ``pamtune fit dynamic``.
    base : str, optional
        The shipped set to start from (default ``hysteretic-dmsp10`` for a rig with hysteresis,
        else ``regulator-dmsp10``); it must be a set of a regulator plant.

    Raises
    ------
    ConfigError
        A drive that no plant maps (valves, pressure), a set-point the rig cannot reach.
    """
    from .. import plants as pl

    r = load_rig(rig) if not isinstance(rig, Rig) else rig
    src = r.path
    if r.drive == "valves":
        return _map_valves(r, base or "thesis-table1")
    if r.drive != "regulator":
        raise ConfigError("plant.drive", r.drive, "'regulator' or 'valves' (a rig whose measured pressure is replayed "
                          "has no actuator to tune)", src)
    hyst = r.hysteresis == "prandtl-ishlinskii" and r.get("hysteresis.radius_pa") > 0.0
    if base is None:
        base = "hysteretic-dmsp10" if hyst else "regulator-dmsp10"
    bset = pl.load(base)
    plant = getattr(bset, "plant", None)
    if plant is None or plant.name not in ("regulator-muscle", "hysteretic-muscle"):
        raise ConfigError("base", base, "a set of the regulator-muscle or hysteretic-muscle plant")
    has_hyst_fields = "hysteresis.radius_pa" in plant.field_by_key
    g = float(bset["load.gravity_m_per_s2"])
    W = r.get("load.force_n")
    if not W > 0.0:
        raise ConfigError("load.force_n", W, "a positive hanging load [N] (the regulator plants lift a mass)", src)
    vals: dict[str, Any] = {}
    copied: dict[str, dict[str, Any]] = {}

    def put(key: str, value: float, frm: str) -> None:
        vals[key] = float(value)
        copied[key] = {"value": float(value), "from": frm}

    for k in REGULATOR_COPY:
        put(f"regulator.{k}", r.get(f"regulator.{k}"), f"regulator.{k}")
    put("load.mass_kg", W / g, f"load.force_n / {g:g} m/s^2")
    l0, L, n = r.geometry()
    put("muscle.rest_length_m", l0, "muscle.rest_length_m")
    p_max = r.get("regulator.p_max_pa")
    projection: dict[str, Any] = {}
    if r.model == "gaylord":
        put("muscle.thread_length_m", L, "muscle geometry (thread length)")
        put("muscle.turns", n, "muscle geometry (turns)")
        put("muscle.braid_stiffness_n_per_m", r.get("muscle.braid_stiffness_n_per_m"), "muscle.braid_stiffness_n_per_m")
    else:
        mv, projection = _project_muscle(r, W, p_max)
        vals.update(mv)
    not_rep: list[str] = []
    if hyst:
        if has_hyst_fields:
            put("hysteresis.radius_pa", r.get("hysteresis.radius_pa"), "hysteresis.radius_pa")
            put("hysteresis.spread", r.get("hysteresis.spread"), f"hysteresis.spread (on 4 plays; the rig has "
                f"{int(r.get('hysteresis.plays'))})")
        else:
            not_rep.append(f"hysteresis (radius {r.get('hysteresis.radius_pa'):.4g} Pa): plant {plant.name} has none "
                           "(use base hysteretic-dmsp10)")
    au, ad = r.get("creep.up_fraction"), r.get("creep.down_fraction")
    if au > 0.0 or ad > 0.0:
        not_rep.append(f"stroke creep ({100 * au:.0f} % of a rising step with tau {r.get('creep.up_tau_s'):.2f} s, "
                       f"{100 * ad:.0f} % falling with {r.get('creep.down_tau_s'):.2f} s): the plant has no creep, so "
                       "its step responses settle faster than the rig's")
    if r.get("load.stiffness_n_per_m") != 0.0:
        not_rep.append(f"load spring {r.get('load.stiffness_n_per_m'):.4g} N/m: the plant has a hanging mass only "
                       "(the static projection absorbs what it can)" if projection else
                       f"load spring {r.get('load.stiffness_n_per_m'):.4g} N/m: the plant has a hanging mass only")
    if r.get("muscle.dead_volume_m3") != 0.0:
        not_rep.append("dead volume: the regulator's fitted lags already include the chamber")
    kept = {k: float(bset[k]) for k in ("muscle.damping_n_s_per_m", "load.damping_n_s_per_m")}
    fitted = r.fitted or {}
    trusted, problems = _fit_verdict(r)
    name = Path(src).stem if src else r.name
    extra = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in bset.extra.items()}
    extra.setdefault("labels", {})
    extra["labels"] = {**extra["labels"], "system": f"the fitted rig {r.name} ({name}) as plant {plant.name}",
                       "thesis_gains": False}
    extra["meta"] = {**dict(extra.get("meta", {})),
                     "description": f"fitted rig {r.name} from {fitted.get('recording', '?')} ({fitted.get('part', '?')}) "
                                    f"mapped onto {plant.name} (pamtune.rigs.to_plant)"}
    params = pl.PlantParams(plant, {**{k: bset[k] for k in bset}, **vals}, name=name, extra=extra, source=src)
    m = PlantMapping(params, plant.name, base, r.name, src, copied, projection, not_rep, kept, trusted, problems,
                     notes=_unfitted_note(r))
    # the set-point must be reachable: the stroke at the regulator's saturation (rising branch)
    from ..plants.regulator import equilibrium_length

    p_top = np.array([0.0, p_max - (float(params["hysteresis.radius_pa"]) if has_hyst_fields and hyst else 0.0)])
    le = equilibrium_length(p_top, W, params["muscle.thread_length_m"], params["muscle.turns"], l0,
                            params["muscle.braid_stiffness_n_per_m"])
    m.reachable_stroke_m = float(le[0] - le[1])
    params.extra["fitted_rig"] = m.to_dict()   # (PlantParams copies its extra: set it on the set itself)
    return m


def _unfitted_note(r: Rig) -> list[str]:
    return [] if r.fitted else ["this rig file has no [fitted] table (not the --out of `pamtune fit dynamic`): "
                                "its start values are used as they are"]


def _fit_verdict(r: Rig) -> tuple[bool | None, list[str]]:
    fitted = r.fitted or {}
    problems = list(fitted.get("problems", []) or [])
    trusted = fitted.get("trusted")
    if trusted is None and fitted:
        verd = fitted.get("verdicts", {}) or {}
        problems = [f"{k}: {v}" for k, v in verd.items() if "not identifiable" in str(v)]
        problems += [f"{s} nrmse {100 * e.get('nrmse', 0):.1f} %" for s, e in (fitted.get("signals", {}) or {}).items()
                     if not e.get("nrmse", 0.0) <= 0.10]
        trusted = not problems
    return trusted, problems


def _map_valves(r: Rig, base: str) -> PlantMapping:
    """A valve-pair rig (rig B) onto the ``pam-valves`` plant of the classic schema (set ``base``,
    default ``thesis-table1``: its controller, scenario, numerics and tuning box)."""
    from ..params import ParameterSet, load_params
    from .simulate import equilibrium_table

    src = r.path
    bset = load_params(base)
    if bset["load.type"] != "mass_spring":
        raise ConfigError("base", base, "a set of the pam-valves plant with load.type = 'mass_spring'")
    if r.valve_law != "iso6358":
        raise ConfigError("valves.law", r.valve_law, "'iso6358' (a rig with the empirical valve law is not mapped onto "
                          "pam-valves: its pressure scale differs)", src)
    if r.model != "gaylord":
        raise ConfigError("muscle.model", r.model, "'gaylord' (pam-valves simulates the Gaylord + braid muscle)", src)
    l0, L, n = r.geometry()
    kb = r.get("muscle.braid_stiffness_n_per_m")
    W, kl = r.get("load.force_n"), r.get("load.stiffness_n_per_m")
    g = float(bset["load.gravity_m_per_s2"])
    # at rest (vented) the braid holds the load: l_init - l0 = W / (k_b + k_l)
    l_init = l0 + W / (kb + kl) if kb + kl > 0 else l0
    weight = W + kl * (l0 - l_init)            # the rig's spring is zero at l0, pam-valves' at the initial length
    if not weight > 0.0:
        raise ConfigError("load.force_n", W, "a positive hanging load [N] (pam-valves lifts a mass)", src)
    copied: dict[str, dict[str, Any]] = {}
    vals: dict[str, Any] = {}

    def put(key: str, value: Any, frm: str) -> None:
        vals[key] = value
        copied[key] = {"value": value, "from": frm}

    put("muscle.rest_length_m", l0, "muscle.rest_length_m")
    put("muscle.thread_length_m", L, "muscle geometry (thread length)")
    put("muscle.turns", n, "muscle geometry (turns)")
    put("muscle.braid_stiffness_n_per_m", kb, "muscle.braid_stiffness_n_per_m")
    put("muscle.initial_length_m", l_init, "vented equilibrium: rest length + load / (braid + spring stiffness)")
    put("load.mass_kg", weight / g, f"load at the vented length / {g:g} m/s^2 (inertia not identified)")
    put("load.spring_n_per_m", kl, "load.stiffness_n_per_m")
    put("load.initial_position_m", 0.0, "stroke counted from the vented equilibrium")
    put("supply.gauge_pressure_pa", r.get("valves.supply_pressure_pa"), "valves.supply_pressure_pa")
    put("valve.law", "iso6358", "valves.law")
    put("valve.sonic_conductance_m3_per_s_pa", r.get("valves.fill_conductance_m3_per_s_pa"),
        "valves.fill_conductance_m3_per_s_pa (both valves)")
    put("valve.critical_pressure_ratio", r.get("valves.critical_pressure_ratio"), "valves.critical_pressure_ratio")
    put("gas.temperature_k", r.get("gas.temperature_k"), "gas.temperature_k")
    put("gas.atmospheric_pressure_pa", r.get("gas.atmosphere_pa"), "gas.atmosphere_pa")
    put("gas.initial_pressure_pa", r.get("gas.atmosphere_pa"), "vented at the start")
    not_rep: list[str] = []
    ratio = r.get("valves.exhaust_conductance_ratio")
    if ratio != 1.0:
        not_rep.append(f"exhaust conductance ratio {ratio:.3g}: pam-valves has one conductance for both valves (the fill's)")
    if r.get("valves.dead_time_s") > 1e-3:
        not_rep.append(f"valve dead time {r.get('valves.dead_time_s'):.3g} s: pam-valves has a first-order valve lag "
                       f"(the set's {float(bset['valve.switching_time_s']):g} s) and no dead time")
    if r.exhaust_law != "iso6358":
        not_rep.append(f"exhaust law '{r.exhaust_law}': pam-valves' exhaust is the fill valve's ISO 6358 law")
    d_exh = r.get("valves.exhaust_dead_time_s")
    if not math.isnan(d_exh) and d_exh > 1e-3:
        not_rep.append(f"exhaust dead time {d_exh:.3g} s: pam-valves has one valve lag and no dead time")
    b_exh = r.get("valves.exhaust_critical_pressure_ratio")
    if not math.isnan(b_exh) and b_exh != r.get("valves.critical_pressure_ratio"):
        not_rep.append(f"exhaust critical pressure ratio {b_exh:.3g}: pam-valves has one b for both valves (the fill's)")
    if r.get("valves.exhaust_back_pressure_pa") != 0.0:
        not_rep.append(f"exhaust back pressure {r.get('valves.exhaust_back_pressure_pa'):.4g} Pa: pam-valves vents to "
                       "the atmosphere")
    if r.get("muscle.dead_volume_m3") != 0.0:
        not_rep.append(f"dead volume {r.get('muscle.dead_volume_m3'):.3g} m^3: pam-valves' chamber is the muscle only")
    if r.hysteresis != "none" and r.get("hysteresis.radius_pa") > 0.0:
        not_rep.append(f"hysteresis (radius {r.get('hysteresis.radius_pa'):.4g} Pa): pam-valves has none")
    if r.get("creep.up_fraction") > 0.0 or r.get("creep.down_fraction") > 0.0:
        not_rep.append("stroke creep: pam-valves has none")
    not_rep.append(f"PWM frequency: not in the recording (duty-averaged replay); the set's "
                   f"{float(bset['pwm.frequency_hz']):g} Hz is used")
    kept = {k: float(bset[k]) for k in ("muscle.damping_n_s_per_m", "pwm.frequency_hz", "valve.switching_time_s")}
    trusted, problems = _fit_verdict(r)
    # reachable stroke: the quasi-static equilibrium at the supply pressure (the rig's own equation)
    ps = r.get("valves.supply_pressure_pa")
    pg, lg = equilibrium_table(r, ps, 60)
    reach = float(lg[0] - lg[-1])
    sp = float(bset["scenario.setpoint"])
    notes = []
    if not 0.0 < sp < reach:
        sp = 0.5 * reach
        put("scenario.setpoint", sp, f"half the stroke at the supply pressure ({1e3 * reach:.3g} mm): the set's "
            f"{1e3 * float(bset['scenario.setpoint']):g} mm is out of reach")
        notes.append(copied["scenario.setpoint"]["from"])
    name = Path(src).stem if src else r.name
    extra = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in bset.extra.items()}
    extra["labels"] = {**dict(extra.get("labels", {})), "system": f"the fitted rig {r.name} ({name}) as plant pam-valves",
                       "thesis_gains": False}
    fitted = r.fitted or {}
    extra["meta"] = {**dict(extra.get("meta", {})),
                     "description": f"fitted rig {r.name} from {fitted.get('recording', '?')} ({fitted.get('part', '?')}) "
                                    "mapped onto pam-valves (pamtune.rigs.to_plant)"}
    params = ParameterSet({**{k: bset[k] for k in bset}, **vals}, name=name, extra=extra, source=src)
    m = PlantMapping(params, "pam-valves", base, r.name, src, copied, {}, not_rep, kept, trusted, problems, reach,
                     notes + _unfitted_note(r))
    params.extra["fitted_rig"] = m.to_dict()
    return m


def check_rig_setpoint(m: PlantMapping, setpoint: float | None = None, field_name: str = "scenario.setpoint") -> None:
    """Raise ConfigError unless ``0 < set-point < stroke at the regulator's saturation``."""
    sp = float(m.params["scenario.setpoint"] if setpoint is None else setpoint)
    if not 0.0 < sp < m.reachable_stroke_m:
        raise ConfigError(field_name, sp, f"a stroke the fitted rig reaches below its regulator's saturation: "
                          f"(0, {m.reachable_stroke_m:.4g}) m", m.source)


def load_rig_params(path: str | Path, overrides: Mapping[str, Any] | None = None, base: str | None = None) -> Any:
    """The plant parameter set of a fitted rig file (:func:`rig_plant_mapping`), with ``overrides``
    (``"section.name" -> value`` of the plant) applied and the set-point checked."""
    m = rig_plant_mapping(path, base=base)
    p = m.params.replace(dict(overrides)) if overrides else m.params
    m.params = p
    check_rig_setpoint(m)
    return p
