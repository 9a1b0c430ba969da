"""The plant protocol: what a plant declares so that the compiled harness can simulate it.

A plant is *data plus a few small functions* (python-control's ``nlsys`` and PyBaMM's model /
solver split are the models of this design):

fields
    Its parameters, as :class:`pamtune.params.spec.Field` objects (section, name, default, SI
    unit, bounds, doc, reason). ``kernel=True`` fields are per-instance (any of them may be an
    array in a batch); text fields with ``choices`` are batch-wide *switches*, compiled as
    constants (see ``switches``). The harness adds its own fields (:data:`HARNESS_KEYS`: gains,
    set-point, step time, sensor, controller rate, duration, step, method) unless the plant
    declares them itself.
states
    Names of the continuous states the harness integrates (Euler or RK4), in the order of the
    derivatives that ``rhs`` returns. ``kinematics`` maps a position state to its velocity state:
    the Euler step is then semi-implicit (velocity first, the position with the new velocity).
memory, inputs
    Discrete per-instance states advanced once per step by ``actuate`` (PWM capacitors, valve
    openings, a regulator's output pressure) and the inputs it hands to ``rhs``, held over the step.
outputs
    Algebraic outputs that ``rhs`` returns after the derivatives (tension, pressure, ...):
    recorded, and ``peak`` names one whose maximum is reported.
derive
    ``derive(values, dt) -> {name: array}``: the ONE place where per-instance parameters become
    derived quantities (reciprocals, load constants, filter coefficients, initial gas mass). It
    runs on NumPy arrays, one entry per instance, so every per-instance field is honoured.
initial
    ``initial(values) -> {state or memory name: array}`` (missing names start at 0).
rhs, actuate, measure, valid
    Numba-compilable functions (plain Python on scalars; decorate with
    :func:`pamtune.models._jit.physics_inline` or let :class:`Plant` do it). Their *argument
    names* say what they read: a state, memory, input or output name, a field as
    ``section_name`` (``load.mass_kg`` -> ``load_mass_kg``), a derived name, ``u`` (controller
    output), ``dt`` or ``t``, a switch (``valve_law``: an integer constant), or ``u_delayed_J``
    (the controller output delayed by the J-th entry of ``command_delays``). The harness binds
    them by name at compile time: there are no hand-numbered indices anywhere.

    * ``rhs(...) -> (d state_1/dt, ..., d state_n/dt, output_1, ..., output_k)``
    * ``actuate(...) -> (memory_1', ..., memory_m', input_1, ..., input_j)``: one step ``dt``
      of the actuation from controller output ``u``
    * ``measure(...) -> y``: the controlled output in measurement units (``unit``)
    * ``valid(...) -> bool``: the state is inside the plant's domain (else status 4)

Write them without short-circuit ``and`` / ``or`` and without ``if`` statements on per-instance
values (use ``a if c else b`` on already computed values, ``min``/``max``, ``&``/``|`` on
booleans): the harness's lane loops then vectorise (see docs/plants.md).
"""
from __future__ import annotations

import dataclasses
import inspect
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np

from ..errors import ConfigError
from ..io import toml_key, toml_value
from ..params.scenario_table import split_scenario
from ..models._jit import physics_inline
from ..params.spec import FIELD_BY_KEY, Field

#: Harness fields every plant has (taken from :mod:`pamtune.params.spec`, same meaning and units;
#: a plant may redeclare one to change its default, unit or doc).
HARNESS_KEYS = ("controller.kp", "controller.ki", "controller.kd", "controller.rate_hz",
                "controller.output_limit", "controller.anti_windup", "controller.derivative",
                "controller.correction", "scenario.setpoint", "scenario.duration_s", "scenario.step_time_s",
                "sensor.delay_s", "sensor.noise_std", "sensor.quantisation", "sensor.seed",
                "simulation.dt_s", "simulation.method")
#: Per-instance harness fields by the identifier the generated code uses.
HARNESS_LANE = {"kp": "controller.kp", "ki": "controller.ki", "kd": "controller.kd",
                "ulim": "controller.output_limit", "sp": "scenario.setpoint", "tstep": "scenario.step_time_s",
                "noise": "sensor.noise_std", "quant": "sensor.quantisation"}
# the PID's derivative filter and set-point weight (pamtune.control.pid)
HARNESS_LANE.update(tf="controller.derivative_filter_s", b="controller.setpoint_weight")
HARNESS_KEYS = HARNESS_KEYS + ("controller.derivative_filter_s", "controller.setpoint_weight")
#: Short names accepted for per-instance inputs of every plant.
ALIASES = {"kp": "controller.kp", "ki": "controller.ki", "kd": "controller.kd", "setpoint": "scenario.setpoint"}


def ident(key: str) -> str:
    """The identifier of field ``section.name`` in plant functions: ``section_name``."""
    return key.replace(".", "_")


def _jit(fn: Callable | None) -> Callable | None:
    if fn is None:
        return None
    try:
        from numba.extending import is_jitted
    except ImportError:  # pragma: no cover
        return fn
    if not is_jitted(fn) and not hasattr(fn, "_pamtune_inline"):
        physics_inline(fn)
        fn._pamtune_inline = True
    return fn


@dataclass(frozen=True, eq=False)
class Plant:
    """A plant for the compiled harness (see the module docstring for the protocol).

    Parameters
    ----------
    name : str
        Registry name (``pamtune.plants.get(name)``).
    description : str
        One line.
    fields : sequence of Field
        Parameter fields (harness fields are added unless redeclared).
    states : sequence of str
        Continuous states, in the order of ``rhs``'s derivatives.
    rhs, measure : callable
        See the protocol.
    actuate, valid : callable, optional
        See the protocol (without ``actuate`` the controller output ``u`` is the only input; without
        ``valid`` every finite state is valid).
    memory, inputs, outputs : sequence of str
        Discrete states, actuation inputs, algebraic outputs.
    kinematics : mapping
        Position state -> velocity state (semi-implicit Euler).
    derive : callable, optional
        ``derive(values, dt) -> dict`` (NumPy, per instance).
    derived : sequence of str
        Names ``derive`` returns.
    initial : callable, optional
        ``initial(values) -> dict`` of state and memory start values.
    command_delays : sequence of str
        Per-instance fields [s]: the controller output delayed by each is available to ``actuate``
        as ``u_delayed_0``, ``u_delayed_1``, ... (rounded to controller samples).
    switches : mapping
        Batch-wide text field -> ``{choice: integer}``; the integer is a compile-time constant.
    peak : (str, str), optional
        ``(output name, metric name)``: the output whose maximum is reported as that metric.
    unit : str
        Measurement unit of ``measure``.
    signals : mapping, optional
        Extra recorded signals ``{name: state/memory/output name}`` (defaults: all of them).
    pack : callable, optional
        Replaces the generic parameter packing (see :func:`pamtune.sim.harness.pack`); the Table 1
        plant uses it to share :func:`pamtune.sim.pack.pack` with the classic kernel.
    """

    name: str
    description: str
    fields: tuple[Field, ...]
    states: tuple[str, ...]
    rhs: Callable
    measure: Callable
    actuate: Callable | None = None
    valid: Callable | None = None
    memory: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    kinematics: Mapping[str, str] = field(default_factory=dict)
    derive: Callable | None = None
    derived: tuple[str, ...] = ()
    initial: Callable | None = None
    command_delays: tuple[str, ...] = ()
    switches: Mapping[str, Mapping[str, int]] = field(default_factory=dict)
    peak: tuple[str, str] | None = None
    unit: str = "m"
    pack: Callable | None = None

    def __post_init__(self) -> None:
        own = {f.key for f in self.fields}
        allf = tuple(self.fields) + tuple(FIELD_BY_KEY[k] for k in HARNESS_KEYS if k not in own)
        object.__setattr__(self, "fields", allf)
        for attr in ("states", "memory", "inputs", "outputs", "derived", "command_delays"):
            object.__setattr__(self, attr, tuple(getattr(self, attr)))
        for fn in (self.rhs, self.measure, self.actuate, self.valid):
            _jit(fn)
        names = [*self.states, *self.memory, *self.inputs, *self.outputs, *self.derived]
        if len(set(names)) != len(names):
            raise ConfigError(f"plant {self.name}", names, "distinct state, memory, input, output and derived names")
        for pos, vel in self.kinematics.items():
            if pos not in self.states or vel not in self.states:
                raise ConfigError(f"plant {self.name}.kinematics", (pos, vel), "pairs of state names")
        for key in self.command_delays:
            if key not in self.field_by_key:
                raise ConfigError(f"plant {self.name}.command_delays", key, "per-instance fields of the plant")

    # ---- schema
    @property
    def field_by_key(self) -> dict[str, Field]:
        return {f.key: f for f in self.fields}

    @property
    def lane_fields(self) -> list[Field]:
        """Per-instance (batchable) fields."""
        return [f for f in self.fields if f.kernel and f.choices is None and not f.integer]

    def resolve(self, key: str) -> str:
        """An alias, ``section__name`` or ``section.name`` -> the per-instance field key, or raise."""
        k = ALIASES.get(key, key.replace("__", "."))
        fk = self.field_by_key
        if k not in fk or not (fk[k].kernel and fk[k].choices is None and not fk[k].integer):
            if k in fk:
                raise ConfigError(key, "(per-instance array)", f"a per-instance field; '{k}' is batch-wide")
            raise ConfigError(key, "(input)", f"a per-instance field of plant {self.name!r}: "
                              + ", ".join(list(ALIASES) + [f.key for f in self.lane_fields]))
        return k

    def defaults(self) -> dict[str, Any]:
        return {f.key: f.default for f in self.fields}

    def function_args(self) -> dict[str, list[str]]:
        """Argument names of each compiled plant function."""
        out = {}
        for nm in ("rhs", "actuate", "measure", "valid"):
            fn = getattr(self, nm)
            if fn is not None:
                py = getattr(fn, "py_func", fn)
                out[nm] = list(inspect.signature(py).parameters)
        return out

    def source_files(self) -> list[Path]:
        """Files whose text is compiled into this plant's harness (for the cache key)."""
        files = set()
        for fn in (self.rhs, self.actuate, self.measure, self.valid, self.derive, self.initial, self.pack):
            if fn is None:
                continue
            try:
                files.add(Path(inspect.getsourcefile(getattr(fn, "py_func", fn))).resolve())
            except (TypeError, OSError):  # pragma: no cover - built-in
                pass
        return sorted(files)

    def __repr__(self) -> str:
        return f"Plant({self.name!r}, states={self.states}, memory={self.memory}, outputs={self.outputs})"


def _check(f: Field, value: Any, source: str | None) -> Any:
    if f.choices is not None:
        if not isinstance(value, str) or value not in f.choices:
            raise ConfigError(f.key, value, "one of " + ", ".join(repr(c) for c in f.choices), source)
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f.key, value, f"a number [{f.unit}]", source)
    v = int(value) if f.integer else float(value)
    if not math.isfinite(v):
        raise ConfigError(f.key, value, "a finite number", source)
    if (f.lo is not None and v < f.lo) or (f.hi is not None and v > f.hi):
        raise ConfigError(f.key, value, f"a number in [{f.lo:g}, {f.hi:g}] {f.unit}", source)
    return v


class PlantParams(Mapping[str, Any]):
    """A validated, immutable parameter set of a plant: ``"section.name" -> value``.

    It has the interface of :class:`pamtune.params.ParameterSet` that the CLI, reports and studies
    use (``name``, ``source``, ``extra``, ``replace``, ``table``, ``to_toml``, ``section``).
    """

    def __init__(self, plant: Plant, values: Mapping[str, Any] | None = None, *, name: str | None = None,
                 extra: dict[str, Any] | None = None, source: str | None = None):
        fk = plant.field_by_key
        data = plant.defaults()
        for key, value in (values or {}).items():
            if key not in fk:
                section = key.split(".")[0]
                allowed = [f.name for f in plant.fields if f.section == section]
                hint = (f"a field of [{section}]: " + ", ".join(allowed)) if allowed else \
                    "a field 'section.name' with section in " + ", ".join(self._sections(plant))
                raise ConfigError(key, value, hint, source)
            data[key] = _check(fk[key], value, source)
        self.plant = plant
        self._data = data
        self.name = name or plant.name
        self.extra = dict(extra or {})
        self.source = source

    @staticmethod
    def _sections(plant: Plant) -> list[str]:
        return list(dict.fromkeys(f.section for f in plant.fields))

    def __getitem__(self, key: str) -> Any:
        try:
            return self._data[key]
        except KeyError:
            raise ConfigError(key, None, f"a parameter of plant {self.plant.name!r}: "
                              + ", ".join(self._data)) from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def replace(self, values: Mapping[str, Any] | None = None, **kw: Any) -> "PlantParams":
        """A copy with some fields changed (keyword form: ``section__name=``)."""
        new = dict(self._data)
        new.update(values or {})
        new.update({k.replace("__", "."): v for k, v in kw.items()})
        return PlantParams(self.plant, new, name=self.name, extra=self.extra, source=self.source)

    def section(self, name: str) -> dict[str, Any]:
        return {f.name: self._data[f.key] for f in self.plant.fields if f.section == name}

    def table(self) -> list[dict[str, Any]]:
        """Rows ``{key, value, unit, doc, reason}`` for display."""
        return [{"key": f.key, "value": self._data[f.key], "unit": f.unit, "doc": f.doc, "reason": f.reason}
                for f in self.plant.fields]

    def to_toml(self) -> str:
        """The full set as TOML (``plant = NAME`` and every field)."""
        out = [f"# pamtune parameter set '{self.name}'", f'plant = "{self.plant.name}"']
        for s in self._sections(self.plant):
            out.append(f"\n[{s}]")
            for f in self.plant.fields:
                if f.section == s:
                    v = self._data[f.key]
                    txt = toml_value(v if isinstance(v, (str, int)) else float(v))
                    out.append(f"{f.name} = {txt}" + (f"  # {f.unit}" if f.unit else ""))
            if s == "scenario":   # the set's own profile (pamtune.params.scenario_table)
                out += [f"{toml_key(k)} = {toml_value(v)}" for k, v in (self.extra.get("scenario") or {}).items()]
        return "\n".join(out) + "\n"

    @property
    def unit_scale(self) -> float:
        return 1.0

    @property
    def measurement_unit(self) -> str:
        return self.plant.unit

    def __repr__(self) -> str:
        return f"PlantParams({self.name!r}, plant={self.plant.name!r})"


def params_from_toml(plant: Plant, doc: Mapping[str, Any], *, name: str, source: str | None = None) -> PlantParams:
    """Build a :class:`PlantParams` from a parsed TOML document (``plant``, ``[meta]``, sections)."""
    values: dict[str, Any] = {}
    extra: dict[str, Any] = {}
    sections = set(PlantParams._sections(plant))
    for key, val in doc.items():
        if key in ("plant", "base"):
            continue
        if key in sections and isinstance(val, dict):
            if key == "scenario":   # profile keys (a Scenario), not schema fields
                val, prof = split_scenario(val, source)
                if prof:
                    extra["scenario"] = prof
            values.update({f"{key}.{k}": v for k, v in val.items()})
        elif key in ("meta", "tune", "tuning", "labels", "sweep", "objective", "robust"):
            extra[key] = val
        else:
            raise ConfigError(key, val, "a table among " + ", ".join(sorted(sections) + ["meta", "tune"]), source)
    return PlantParams(plant, values, name=name, extra=extra, source=source)


def replace_field(key: str, **changes: Any) -> Field:
    """A copy of the spec field ``key`` with some attributes changed (e.g. another default)."""
    return dataclasses.replace(FIELD_BY_KEY[key], **changes)


def as_array(values: Mapping[str, Any], key: str, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(values[key], dtype=float), (n,))


__all__ = ["Plant", "PlantParams", "Field", "HARNESS_KEYS", "ident", "params_from_toml", "replace_field",
           "tomllib", "resources"]
