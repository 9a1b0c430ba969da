"""Rig descriptions: how to read a rig's recordings, what drives it, what is known and unknown.

A rig description is a TOML file (``examples/real/*/rig.toml``; format in ``docs/real_rigs.md``)::

    [rig]
    name = "dmsp10-regulator"
    [recording]                    # how to read its files (pamtune.rigs.recording)
    ...
    [plant]
    drive = "pressure"             # measured pressure replayed | "regulator" (command) | "valves" (PWM)
    outputs = ["position"]         # signals the fit matches and validate scores
    [muscle]                       # a static force model of pamtune.models.force_models + geometry
    model = "elastic"
    rest_length_m = 0.25
    rest_diameter_m = 0.010
    braid_angle_deg = 20.0
    [load]                         # hanging load and spring on the muscle
    force_n = 100.0
    [hysteresis]                   # pamtune.models.hysteresis
    kind = "prandtl-ishlinskii"
    [creep]                        # pamtune.models.creep
    [regulator]                    # pamtune.models.regulator
    [valves]                       # pamtune.models.valves (ISO 6358), supply, dead time
    [unknowns]                     # what the fit estimates: dotted name = [lower, upper]
    "load.force_n" = [1.0, 2000.0]
    [per_recording]                # at most two unknowns validate re-estimates on a new recording
    names = ["valves.supply_pressure_pa"]

Every number has its SI unit in its name. The start value of an unknown is its value in its
section. A fitted rig (``pamtune fit dynamic ... --out FITTED.toml``) is the same file with the
estimates in place and a ``[fitted]`` table (estimates, standard errors, correlations, verdicts,
the recording and part it came from).
"""
from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..errors import ConfigError
from ..io import dumps_toml
from ..models.force_models import available_models, model_class
from .recording import RecordingSpec

#: Defaults of every numeric rig parameter: dotted name -> (value, unit, meaning).
DEFAULTS: dict[str, tuple[float, str, str]] = {
    "muscle.rest_length_m": (0.25, "m", "rest length l0 (unpressurised, unloaded)"),
    "muscle.rest_diameter_m": (math.nan, "m", "rest diameter D0 (with the braid angle or thread length: the turns)"),
    "muscle.turns": (math.nan, "-", "turns n of a braid thread (instead of the rest diameter)"),
    "muscle.braid_angle_deg": (math.nan, "deg", "rest braid angle (thread length L = l0 / cos)"),
    "muscle.thread_length_m": (math.nan, "m", "braid thread length L"),
    "muscle.min_length_m": (math.nan, "m", "ideal minimum length L/sqrt(3) (gives L)"),
    "muscle.braid_stiffness_n_per_m": (1e5, "N/m", "braid stiffness beyond the rest length (eq. 6.1)"),
    "muscle.dead_volume_m3": (0.0, "m^3", "tubing and fitting volume added to the chamber"),
    "load.force_n": (0.0, "N", "constant load (hanging weight)"),
    "load.stiffness_n_per_m": (0.0, "N/m", "return spring, zero at the rest length"),
    "hysteresis.radius_pa": (0.0, "Pa", "mean play radius of the PI operator"),
    "hysteresis.spread": (0.5, "-", "relative spread of the play radii"),
    "hysteresis.plays": (8, "-", "number of play operators"),
    "creep.up_fraction": (0.0, "-", "share of a rising stroke step that creeps"),
    "creep.up_tau_s": (1.0, "s", "creep time constant, rising"),
    "creep.down_fraction": (0.0, "-", "share of a falling stroke step that creeps"),
    "creep.down_tau_s": (1.0, "s", "creep time constant, falling"),
    "regulator.dead_band_v": (0.0, "V", "command below which the output stays at 0"),
    "regulator.gain_pa_per_v": (1e5, "Pa/V", "slope of the static characteristic"),
    "regulator.p_max_pa": (1e6, "Pa", "saturation of the output (gauge)"),
    "regulator.up_dead_time_s": (0.0, "s", "dead time while filling"),
    "regulator.up_tau_fast_s": (0.05, "s", "fast time constant while filling"),
    "regulator.up_tau_slow_s": (0.5, "s", "slow time constant while filling"),
    "regulator.up_weight_fast": (1.0, "-", "weight of the fast exponential while filling"),
    "regulator.down_dead_time_s": (0.0, "s", "dead time while venting"),
    "regulator.down_tau_fast_s": (0.05, "s", "fast time constant while venting"),
    "regulator.down_tau_slow_s": (0.5, "s", "slow time constant while venting"),
    "regulator.down_weight_fast": (1.0, "-", "weight of the fast exponential while venting"),
    "valves.supply_pressure_pa": (6e5, "Pa", "supply gauge pressure"),
    "valves.fill_conductance_m3_per_s_pa": (4e-9, "m^3/(s Pa)", "ISO 6358 sonic conductance C of the fill valve"),
    "valves.exhaust_conductance_ratio": (1.0, "-", "exhaust valve C / fill valve C"),
    "valves.critical_pressure_ratio": (0.38, "-", "ISO 6358 b of both valves"),
    "valves.fill_max_flow_kg_per_s": (1e-3, "kg/s", "flow scale m_max of the empirical law (eq. 6.6, pamtune's reading)"),
    "valves.flow_exponent": (1.0, "-", "exponent s + f of the empirical law"),
    "valves.dead_time_s": (0.0, "s", "delay from a PWM value in the file to the valve's flow"),
    "valves.exhaust_dead_time_s": (math.nan, "s", "delay of the exhaust valve (unset: valves.dead_time_s)"),
    "valves.exhaust_critical_pressure_ratio": (math.nan, "-", "ISO 6358 b of the exhaust valve (unset: "
                                               "valves.critical_pressure_ratio)"),
    "valves.exhaust_max_flow_kg_per_s": (math.nan, "kg/s", "m_max of an empirical-law exhaust (unset: "
                                         "valves.exhaust_conductance_ratio x valves.fill_max_flow_kg_per_s)"),
    "valves.exhaust_flow_exponent": (math.nan, "-", "exponent s + f of an empirical-law exhaust (unset: "
                                     "valves.flow_exponent)"),
    "valves.exhaust_reference_pa": (math.nan, "Pa", "reference difference dP_ref of an empirical-law exhaust (unset: "
                                    "the supply gauge pressure; set it where the supply changes between recordings)"),
    "valves.exhaust_back_pressure_pa": (0.0, "Pa", "gauge pressure the exhaust flows against (a silencer, check "
                                        "valve or a pilot valve's minimum differential); no reverse flow"),
    "gas.temperature_k": (293.15, "K", "gas temperature (isothermal)"),
    "gas.atmosphere_pa": (101325.0, "Pa", "atmospheric pressure"),
    "sim.step_s": (5e-4, "s", "integration step of valve-driven replays"),
}

DRIVES = ("pressure", "regulator", "valves")
HYSTERESIS = ("none", "prandtl-ishlinskii")
OUTPUTS = ("position", "pressure")
_STR_FIELDS = {"muscle.model", "hysteresis.kind", "plant.drive", "plant.position_from"}


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


@dataclass
class Rig:
    """A validated rig description.

    Attributes
    ----------
    name : str
    recording : RecordingSpec
    drive : str
        ``pressure``, ``regulator`` or ``valves``.
    outputs : list of str
    position_from : str
        ``simulated`` or ``measured_pressure`` (position from the recorded pressure even when the
        pressure itself is predicted from the command).
    model : str
        Static force model name.
    hysteresis : str
    values : dict of str to float
        Every numeric parameter (dotted names).
    model_params : dict of str to float
        Extra parameters of the static force model (``muscle.<param>``).
    unknowns : dict of str to (float, float)
        Estimated parameters and their bounds.
    per_recording : list of str
    fitted : dict
        The ``[fitted]`` table of a fitted rig (empty otherwise).
    path : str or None
    """

    name: str
    recording: RecordingSpec
    drive: str
    outputs: list[str]
    position_from: str
    model: str
    hysteresis: str
    values: dict[str, float]
    model_params: dict[str, float]
    unknowns: dict[str, tuple[float, float]]
    per_recording: list[str]
    fitted: dict[str, Any] = field(default_factory=dict)
    path: str | None = None
    raw: dict[str, Any] = field(default_factory=dict)
    valve_law: str = "iso6358"
    exhaust_law: str = "iso6358"

    # ------------------------------------------------------------------------------------------
    def get(self, key: str) -> float:
        """Value of a numeric parameter (dotted name)."""
        if key in self.values:
            return self.values[key]
        if key.startswith("muscle.") and key[7:] in self.model_params:
            return self.model_params[key[7:]]
        raise ConfigError("parameter", key, "a rig parameter: " + ", ".join(self.parameter_names()))

    def parameter_names(self) -> list[str]:
        """Every numeric parameter name a rig knows."""
        return list(self.values) + [f"muscle.{k}" for k in model_class(self.model).param_names()
                                    if k not in ("thread_length_m", "turns", "rest_length_m")]

    def with_values(self, changes: Mapping[str, float]) -> "Rig":
        """A copy with some parameters changed."""
        r = copy.copy(self)
        r.values = dict(self.values)
        r.model_params = dict(self.model_params)
        for k, v in changes.items():
            if k in r.values:
                r.values[k] = float(v)
            elif k.startswith("muscle."):
                r.model_params[k[7:]] = float(v)
            else:
                raise ConfigError("parameter", k, "a rig parameter")
        return r

    # -- geometry -------------------------------------------------------------------------------
    def geometry(self) -> tuple[float, float, float]:
        """``(l0, L, n)``: rest length, thread length and turns from whichever pair is given."""
        v = self.values
        l0 = v["muscle.rest_length_m"]
        if not math.isnan(v["muscle.thread_length_m"]):
            L = v["muscle.thread_length_m"]
        elif not math.isnan(v["muscle.braid_angle_deg"]):
            L = l0 / math.cos(math.radians(v["muscle.braid_angle_deg"]))
        elif not math.isnan(v["muscle.min_length_m"]):
            L = math.sqrt(3.0) * v["muscle.min_length_m"]
        else:
            raise ConfigError("muscle", None, "one of thread_length_m, braid_angle_deg, min_length_m", self.path)
        if L <= l0:
            raise ConfigError("muscle.thread_length_m", L, f"more than the rest length {l0:g} m", self.path)
        if not math.isnan(v["muscle.turns"]):
            n = v["muscle.turns"]
        elif not math.isnan(v["muscle.rest_diameter_m"]):
            n = math.sqrt(L * L - l0 * l0) / (math.pi * v["muscle.rest_diameter_m"])
        else:
            raise ConfigError("muscle", None, "one of turns, rest_diameter_m", self.path)
        return l0, L, n

    def force_model(self):
        """The static force model instance (pamtune.models.force_models) with this geometry."""
        l0, L, n = self.geometry()
        cls = model_class(self.model)
        kw = dict(self.model_params)
        names = cls.param_names()
        for k, val in (("thread_length_m", L), ("turns", n), ("rest_length_m", l0)):
            if k in names:
                kw[k] = val
        if self.model == "tondu-lopez":
            raise ConfigError("muscle.model", self.model, "gaylord, klute-hannaford or elastic (models with a braid "
                              "thread geometry)", self.path)
        return cls(**kw)

    # -- output ---------------------------------------------------------------------------------
    def to_toml(self, fitted: Mapping[str, Any] | None = None) -> str:
        """The rig as TOML, with the current values and an optional ``[fitted]`` table."""
        d: dict[str, Any] = {"rig": {"name": self.name}, "recording": self.recording.to_dict(),
                             "plant": {"drive": self.drive, "outputs": list(self.outputs),
                                       "position_from": self.position_from}}
        for key, val in self.values.items():
            sec, name = key.split(".", 1)
            if isinstance(val, float) and math.isnan(val):
                continue
            if val == DEFAULTS[key][0] and key not in self.unknowns:
                continue
            d.setdefault(sec, {})[name] = val
        d.setdefault("muscle", {})["model"] = self.model
        for k, val in self.model_params.items():
            d["muscle"][k] = val
        d.setdefault("hysteresis", {})["kind"] = self.hysteresis
        if self.drive == "valves":
            d.setdefault("valves", {})["law"] = self.valve_law
            d["valves"]["exhaust_law"] = self.exhaust_law
        d["unknowns"] = {k: [lo, hi] for k, (lo, hi) in self.unknowns.items()}
        d["per_recording"] = {"names": list(self.per_recording)}
        if fitted:
            d["fitted"] = dict(fitted)
        return dumps_toml(d)  # pamtune.io: the one TOML writer


def load_rig(path: str | Path) -> Rig:
    """Read and validate a rig description (raises ConfigError naming the field)."""
    p = Path(path)
    src = str(p)
    try:
        raw = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError("rig file", src, "an existing TOML rig description") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("rig file", src, f"valid TOML ({exc})") from None
    return rig_from_dict(raw, source=src)


def is_rig_file(path: str | Path) -> bool:
    """Whether ``path`` is a TOML file with a ``[recording]`` table (a rig description)."""
    p = Path(str(path))
    if p.suffix != ".toml" or not p.is_file():
        return False
    try:
        return "recording" in tomllib.loads(p.read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return False


def rig_from_dict(raw: Mapping[str, Any], source: str | None = None) -> Rig:
    """Validate a parsed rig description."""
    known_sections = {"rig", "recording", "plant", "muscle", "load", "hysteresis", "creep", "regulator",
                      "valves", "gas", "sim", "unknowns", "per_recording", "fitted"}
    for k in raw:
        if k not in known_sections:
            raise ConfigError(k, raw[k], f"a section among {', '.join(sorted(known_sections))}", source)
    name = str(raw.get("rig", {}).get("name", Path(source or "rig").stem))
    if "recording" not in raw:
        raise ConfigError("recording", None, "a [recording] table (how to read the rig's files)", source)
    spec = RecordingSpec.from_dict(raw["recording"], source)
    plant = raw.get("plant", {})
    drive = plant.get("drive", "pressure")
    if drive not in DRIVES:
        raise ConfigError("plant.drive", drive, f"one of {', '.join(DRIVES)}", source)
    outputs = plant.get("outputs", ["position"])
    if not isinstance(outputs, list) or not outputs or any(o not in OUTPUTS for o in outputs):
        raise ConfigError("plant.outputs", outputs, f"a non-empty list among {', '.join(OUTPUTS)}", source)
    for o in outputs:
        if o not in spec.columns:
            raise ConfigError("plant.outputs", o, f"signals mapped in [recording.columns] ({', '.join(spec.columns)})", source)
    if drive == "pressure" and "pressure" in outputs:
        raise ConfigError("plant.outputs", outputs, "not 'pressure' when the measured pressure drives the plant", source)
    need = {"pressure": ["pressure"], "regulator": ["command"], "valves": ["valve_fill", "valve_exhaust"]}[drive]
    for s in need:
        if s not in spec.columns:
            raise ConfigError("plant.drive", drive, f"a recording with a '{s}' column mapped (drive '{drive}' needs it)", source)
    pos_from = plant.get("position_from", "simulated")
    if pos_from not in ("simulated", "measured_pressure"):
        raise ConfigError("plant.position_from", pos_from, "'simulated' or 'measured_pressure'", source)
    if pos_from == "measured_pressure" and "pressure" not in spec.columns:
        raise ConfigError("plant.position_from", pos_from, "'simulated' (no pressure column is mapped)", source)
    muscle = dict(raw.get("muscle", {}))
    model = muscle.pop("model", "gaylord")
    if model not in available_models():
        raise ConfigError("muscle.model", model, f"one of {', '.join(available_models())}", source)
    hyst = dict(raw.get("hysteresis", {}))
    hkind = hyst.pop("kind", "none")
    if hkind not in HYSTERESIS:
        raise ConfigError("hysteresis.kind", hkind, f"one of {', '.join(HYSTERESIS)}", source)
    values = {k: v[0] for k, v in DEFAULTS.items()}
    model_params: dict[str, float] = {}
    mparams = set(model_class(model).param_names())
    valves = dict(raw.get("valves", {}))
    law = valves.pop("law", "iso6358")
    if law not in ("iso6358", "empirical"):
        raise ConfigError("valves.law", law, "'iso6358' or 'empirical' (pamtune.models.valves)", source)
    exhaust_law = valves.pop("exhaust_law", law)
    if exhaust_law not in ("iso6358", "empirical"):
        raise ConfigError("valves.exhaust_law", exhaust_law, "'iso6358' or 'empirical' (pamtune.models.valves; "
                          "default: valves.law)", source)
    for sec in ("load", "creep", "regulator", "valves", "gas", "sim"):
        for k, v in (valves if sec == "valves" else raw.get(sec, {})).items():
            key = f"{sec}.{k}"
            if key not in DEFAULTS:
                allowed = [d for d in DEFAULTS if d.startswith(sec + ".")]
                raise ConfigError(key, v, f"a field of [{sec}]: {', '.join(x.split('.', 1)[1] for x in allowed)}", source)
            values[key] = _num(key, v, source)
    for k, v in hyst.items():
        key = f"hysteresis.{k}"
        if key not in DEFAULTS:
            raise ConfigError(key, v, "kind, radius_pa, spread, plays", source)
        values[key] = _num(key, v, source)
    for k, v in muscle.items():
        key = f"muscle.{k}"
        if key in DEFAULTS:
            values[key] = _num(key, v, source)
        elif k in mparams:
            model_params[k] = _num(key, v, source)
        else:
            raise ConfigError(key, v, f"a muscle field ({', '.join(d.split('.', 1)[1] for d in DEFAULTS if d.startswith('muscle.'))}) "
                              f"or a parameter of model {model} ({', '.join(sorted(mparams))})", source)
    if hkind == "prandtl-ishlinskii":
        pl = values["hysteresis.plays"]
        if pl != int(pl) or not 1 <= pl <= 64:
            raise ConfigError("hysteresis.plays", pl, "an integer in [1, 64]", source)
    unk: dict[str, tuple[float, float]] = {}
    valid = set(DEFAULTS) | {f"muscle.{k}" for k in mparams}
    for k, b in raw.get("unknowns", {}).items():
        if k not in valid or k in ("hysteresis.plays", "sim.step_s"):
            raise ConfigError(f"unknowns.{k}", b, "a numeric rig parameter (dotted name, e.g. load.force_n)", source)
        if (not isinstance(b, list) or len(b) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in b)
                or not b[0] < b[1]):
            raise ConfigError(f"unknowns.{k}", b, "[lower, upper] with lower < upper (SI)", source)
        unk[k] = (float(b[0]), float(b[1]))
    per = raw.get("per_recording", {}).get("names", [])
    if not isinstance(per, list) or len(per) > 2 or any(n not in valid for n in per):
        raise ConfigError("per_recording.names", per, "a list of at most two rig parameters", source)
    for n_ in per:
        if n_ not in unk:
            raise ConfigError("per_recording.names", n_, "parameters also listed in [unknowns] (they need bounds)", source)
    rig = Rig(name, spec, drive, list(outputs), pos_from, model, hkind, values, model_params, unk, list(per),
              dict(raw.get("fitted", {})), source, dict(raw), law, exhaust_law)
    rig.geometry()
    for k, (lo, hi) in unk.items():
        v = rig.get(k)
        if math.isnan(v) or not lo <= v <= hi:
            raise ConfigError(k, v, f"a start value within its bounds [{lo:g}, {hi:g}] (set it in its section)", source)
    rig.force_model()   # validates the model parameters
    return rig


def _num(key: str, v: Any, source: str | None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        unit = DEFAULTS.get(key, (0, "", ""))[1]
        raise ConfigError(key, v, f"a finite number [{unit}]", source)
    return float(v)
