"""What a parameter set says about itself: the output's name, unit and axis label, the units of
the gains and objectives, its default tuning bounds, and per-set reasons for its values.

Every report and command resolves these from the set (:func:`labels_for`) instead of assuming the
thesis's Table 1 mass-spring system. A set file may carry two tables for it::

    [labels]
    system = "the thesis's angular bench (fig. 30)"   # what the system is, for report titles
    output = "angle"                                  # name of the controlled output
    thesis_gains = false      # the thesis's Table 2/3 gains were tuned for another system
    [labels.reasons]          # why this set's values are what they are (override the schema's)
    "controller.kp" = "best of 2048 random gain sets on the IAE"

    [tuning]
    bounds = {kp = [0, 0.01], ki = [0, 0.002], kd = [0, 0.004]}   # default tuning box

The output's *unit* is not a label: it follows from ``load.type`` (metres for the mass-spring,
degrees for the arm; :attr:`ParameterSet.measurement_unit`). Without the tables, the defaults
depend on ``load.type`` (:data:`LOAD_DEFAULTS`), so a set written out in full keeps them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..errors import ConfigError

#: Defaults per ``load.type`` (used where a set's ``[labels]``/``[tuning]`` tables are silent).
LOAD_DEFAULTS: dict[str, dict[str, Any]] = {
    "mass_spring": {"system": "the thesis's Table 1 muscle-mass-spring system", "output": "position",
                    "thesis_gains": True,
                    "bounds": {"kp": (0.0, 5000.0), "ki": (0.0, 4000.0), "kd": (0.0, 20.0)},
                    "bounds_reason": "the thesis's SA search area for Table 1 (6.8.1.2)"},
    "arm": {"system": "a 1-DoF arm driven by the Table 1 muscle (fig. 30 bench, geometry chosen by pamtune)",
            "output": "angle", "thesis_gains": False,
            "bounds": {"kp": (0.0, 0.01), "ki": (0.0, 0.002), "kd": (0.0, 0.004)},
            "bounds_reason": "a box around the arm's random-search optimum (duty per degree)"},
}

LABEL_KEYS = ("system", "output", "thesis_gains", "reasons")
TUNING_KEYS = ("bounds", "bounds_reason")


@dataclass(frozen=True)
class Labels:
    """Units, labels and default tuning bounds of one parameter set.

    Attributes
    ----------
    system : str
        What the system is (report titles).
    output : str
        Name of the controlled output (``"position"``, ``"angle"``).
    unit : str
        Its unit (``"m"``, ``"deg"``).
    thesis_gains : bool
        Whether the thesis's Table 2/3 gains were tuned for this system (compare with them only then).
    bounds : dict
        Default tuning box ``{"kp": (lo, hi), ...}``.
    bounds_reason : str
        Where the box comes from.
    reasons : dict
        Per-set reasons ``{"section.name": reason}`` that replace the schema's.
    """

    system: str
    output: str
    unit: str
    thesis_gains: bool
    bounds: dict[str, tuple[float, float]]
    bounds_reason: str = ""
    reasons: dict[str, str] = field(default_factory=dict)

    @property
    def output_label(self) -> str:
        """Axis label of the output, ``"position [m]"`` or ``"angle [deg]"``."""
        return f"{self.output} [{self.unit}]"

    def objective_unit(self, objective: str) -> str:
        """Unit of an objective's value: IAE ``m s``, ITAE ``m s^2``, ISE ``m^2 s``, the direct
        score and times ``s``, overshoot ``%``, the steady-state error the output's unit."""
        u = self.unit
        return {"iae": f"{u} s", "itae": f"{u} s^2", "ise": f"{u}^2 s", "direct": "s", "rise_time": "s",
                "settling_time": "s", "overshoot": "%", "steady_state_error": u}.get(objective, "")

    def objective_label(self, objective: str) -> str:
        """``"IAE [m s]"`` and the like."""
        unit = self.objective_unit(objective)
        name = objective.upper() if objective in ("iae", "itae", "ise") else objective.replace("_", " ")
        return f"{name} [{unit}]" if unit else name

    def gain_unit(self, gain: str) -> str:
        """PID gain units: the controller output is a PWM duty (dimensionless), the error is in
        the output's unit: kp ``1/m``, ki ``1/(m s)``, kd ``s/m`` (``1/deg``... for the arm)."""
        u = self.unit
        return {"kp": f"1/{u}", "ki": f"1/({u} s)", "kd": f"s/{u}"}.get(gain, "")

    def unit_of(self, key: str, schema_unit: str) -> str:
        """A field's unit with the schema's placeholders (``unit``, ``m or deg``) resolved."""
        name = key.split(".", 1)[-1]
        if key.startswith("controller.") and name in ("kp", "ki", "kd"):
            return self.gain_unit(name)
        if schema_unit == "m or deg":
            return self.unit
        return schema_unit.replace("unit", self.unit) if "unit" in schema_unit else schema_unit

    def bounds_text(self) -> str:
        """``"kp=0:5000,ki=0:4000,kd=0:20"``."""
        return ",".join(f"{k}={lo:g}:{hi:g}" for k, (lo, hi) in self.bounds.items())

    def to_dict(self) -> dict[str, Any]:
        return {"system": self.system, "output": self.output, "unit": self.unit, "output_label": self.output_label,
                "thesis_gains": self.thesis_gains, "bounds": {k: list(v) for k, v in self.bounds.items()},
                "bounds_reason": self.bounds_reason, "gain_units": {g: self.gain_unit(g) for g in ("kp", "ki", "kd")}}


def _bounds(v: Any, source: str | None) -> dict[str, tuple[float, float]]:
    if not isinstance(v, Mapping) or not v:
        raise ConfigError("tuning.bounds", v, "a table {kp = [LO, HI], ...}", source)
    out = {}
    for k, pair in v.items():
        ok = isinstance(pair, (list, tuple)) and len(pair) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in pair)
        if not ok or not pair[0] < pair[1]:
            raise ConfigError(f"tuning.bounds.{k}", pair, "[LO, HI] with finite LO < HI", source)
        out[str(k)] = (float(pair[0]), float(pair[1]))
    return out


def set_gain_bounds(params: Any) -> dict[str, tuple[float, float]]:
    """Gain bounds of a loaded set: its ``[tuning]`` (or ``[tune]``) ``bounds`` table if it has one,
    else 0 .. 10x its gains (0 .. 1 for a zero gain).

    Parameters
    ----------
    params : ParameterSet or PlantParams
        A loaded parameter set (``extra`` and ``controller.kp/ki/kd``).
    """
    extra = getattr(params, "extra", {}) or {}
    tb = (extra.get("tuning", {}) or {}).get("bounds") or (extra.get("tune", {}) or {}).get("bounds")
    if isinstance(tb, Mapping):
        return {k: (float(v[0]), float(v[1])) for k, v in tb.items()}
    out = {}
    for k in ("kp", "ki", "kd"):
        v = float(params[f"controller.{k}"])
        out[k] = (0.0, 10.0 * v if v > 0 else 1.0)
    return out


def labels_for(params: Any) -> Labels:
    """Resolve the labels, units and tuning bounds of a parameter set.

    Parameters
    ----------
    params : ParameterSet
        The set (its ``extra["labels"]`` and ``extra["tuning"]`` tables, then ``load.type``).

    Returns
    -------
    Labels

    Raises
    ------
    pamtune.errors.ConfigError
        For an unknown key or a bad value in ``[labels]`` or ``[tuning]``.
    """
    extra = getattr(params, "extra", {}) or {}
    source = getattr(params, "source", None)
    if hasattr(params, "plant"):   # a set of a harness plant (pamtune.plants): no load.type
        d = {"system": params.plant.description, "output": "output", "thesis_gains": False,
             "bounds": set_gain_bounds(params), "bounds_reason": "the set's [tuning] bounds, else 0-10x its gains"}
    else:
        d = dict(LOAD_DEFAULTS[params["load.type"]])
    lab = extra.get("labels", {}) or {}
    tun = extra.get("tuning", {}) or {}
    for name, tab, keys in (("labels", lab, LABEL_KEYS), ("tuning", tun, TUNING_KEYS)):
        if not isinstance(tab, Mapping):
            raise ConfigError(name, tab, f"a table [{name}]", source)
        for k in tab:
            if k not in keys:
                raise ConfigError(f"{name}.{k}", tab[k], f"keys of [{name}]: " + ", ".join(keys), source)
    for k in ("system", "output"):
        if k in lab and not (isinstance(lab[k], str) and lab[k].strip()):
            raise ConfigError(f"labels.{k}", lab[k], "a non-empty string", source)
    if "thesis_gains" in lab and not isinstance(lab["thesis_gains"], bool):
        raise ConfigError("labels.thesis_gains", lab["thesis_gains"], "true or false", source)
    reasons = lab.get("reasons", {}) or {}
    if not isinstance(reasons, Mapping) or not all(isinstance(v, str) for v in reasons.values()):
        raise ConfigError("labels.reasons", reasons, 'a table {"section.name" = "reason"}', source)
    for k in reasons:
        if k not in (getattr(params, "_data", None) or params):
            raise ConfigError(f"labels.reasons.{k}", reasons[k], "a field 'section.name' of the set", source)
    bounds = _bounds(tun["bounds"], source) if "bounds" in tun else d["bounds"]
    reason = str(tun.get("bounds_reason", "" if "bounds" in tun else d["bounds_reason"]))
    return Labels(system=lab.get("system", d["system"]), output=lab.get("output", d["output"]),
                  unit=params.measurement_unit, thesis_gains=lab.get("thesis_gains", d["thesis_gains"]),
                  bounds=bounds, bounds_reason=reason, reasons=dict(reasons))


def output_range(params: Any) -> tuple[float, float]:
    """Outputs the muscle can reach at all, in the output's unit: ``(lo, hi)``.

    Geometry alone (a necessary condition): the load coordinate ``q`` maps to the muscle length
    ``l = l0 - r (q - q0)`` (:func:`pamtune.models.loads.muscle_length`); a McKibben muscle cannot
    shorten below its zero-force length ``L / sqrt(3)`` (full contraction, thesis eq. 3.10) nor
    lengthen to its unrolled thread length ``L``. Forces (supply pressure, spring, gravity) narrow
    the range further.
    """
    L = float(params["muscle.thread_length_m"])
    l0 = float(params["muscle.initial_length_m"])
    if params["load.type"] == "mass_spring":
        r, q0, scale = 1.0, float(params["load.initial_position_m"]), 1.0
    else:
        r, q0, scale = float(params["load.pulley_radius_m"]), float(params["load.initial_angle_deg"]), 180.0 / math.pi
    hi = q0 + scale * (l0 - L / math.sqrt(3.0)) / r
    lo = q0 + scale * (l0 - L) / r
    return lo, hi


def check_setpoint(params: Any, setpoint: float | None = None, field: str = "scenario.setpoint") -> None:
    """Raise :class:`~pamtune.errors.ConfigError` if a set-point lies outside :func:`output_range`
    (sets of the classic schema; a harness plant's set is checked by its own ``valid``)."""
    if hasattr(params, "plant"):
        return
    sp = float(params["scenario.setpoint"] if setpoint is None else setpoint)
    lo, hi = output_range(params)
    if not lo < sp <= hi:
        u = params.measurement_unit
        L = float(params["muscle.thread_length_m"])
        raise ConfigError(field, sp, f"a set-point the muscle can reach, in ({lo:.6g}, {hi:.6g}] {u}: its length "
                          f"must stay between full contraction L/sqrt(3) = {L / math.sqrt(3.0):.5g} m and the "
                          f"thread length L = {L:g} m", getattr(params, "source", None))


def field_rows(params: Any) -> list[dict[str, Any]]:
    """``ParameterSet.table()`` with this set's units (no ``1/unit``) and reasons resolved."""
    lab = labels_for(params)
    docs = {"controller.kp": f"proportional gain (PWM duty per {lab.unit} of error)",
            "controller.ki": f"integral gain (PWM duty per {lab.unit} s of integrated error)",
            "controller.kd": f"derivative gain (PWM duty per {lab.unit}/s of error rate)"}
    rows = []
    for r in params.table():
        rows.append({**r, "unit": lab.unit_of(r["key"], r["unit"]), "doc": docs.get(r["key"], r["doc"]),
                     "reason": lab.reasons.get(r["key"], r["reason"])})
    return rows


def extra_toml(params: Any) -> str:
    """The set's ``[meta]``, ``[labels]`` and ``[tuning]`` tables as TOML (for ``params write``)."""
    from ..io import dumps_toml

    doc = {name: tab for name in ("meta", "labels", "tuning")
           if (tab := (getattr(params, "extra", {}) or {}).get(name))}
    return "\n" + dumps_toml(doc) if doc else ""


__all__ = ["Labels", "labels_for", "set_gain_bounds", "field_rows", "extra_toml", "output_range", "check_setpoint", "LOAD_DEFAULTS"]
