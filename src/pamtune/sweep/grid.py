"""Grid specifications of brute-force sweeps and their chunking.

A grid is given as comma-separated ``name=SPEC`` items (the CLI's ``--grid``)::

    kp=0:1000:1,ki=0:1000:1,kd=1          # two swept axes (1001 x 1001), kd constant
    kp=0:500:50,setpoint=0.01;0.02;0.03   # a range and a list

``lo:hi:step``
    ``lo, lo + step, ...`` up to ``hi``, inclusive of ``hi`` when it lies on the grid.
``v``
    A constant (not an axis of the result).
``v1;v2;v3``
    A list of values (an axis, in the given order; a single value is a constant).

Names are the simulator's per-instance inputs (``kp``, ``ki``, ``kd``, ``setpoint``, ``supply``,
or ``section.name`` of any field of :data:`pamtune.params.spec.KERNEL_FIELDS`) or ``initial_y``
(start at rest at that output). The result's array has one dimension per swept axis, in the order
given, and is split into rectangular chunks of about ``chunk`` grid points each
(:meth:`Grid.chunk_shape`): the last axis is kept whole when it fits, so a chunk is a block of
rows.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any, Iterator, Mapping

import numpy as np

from ..errors import ConfigError
from ..params.spec import FIELD_BY_KEY

__all__ = ["Axis", "Grid", "parse_grid", "MAX_POINTS", "EXTRA_AXES"]

#: Largest grid accepted without ``force=True`` (``--force``): a little over the thesis's
#: 1001 x 1001 map.
MAX_POINTS = 2_000_000

#: Axis names that are not kernel fields but options of :func:`pamtune.simulate_batch`.
EXTRA_AXES = ("initial_y",)

_FLOAT_TOL = 1e-9


@dataclass(frozen=True)
class Axis:
    """One named grid dimension or constant.

    Attributes
    ----------
    name : str
        The name as given (``kp``, ``muscle.damping_n_s_per_m``, ...).
    key : str
        The resolved kernel field ``section.name`` (or ``initial_y``).
    values : tuple of float
        The grid values (one value for a constant).
    spec : str
        The specification text, normalised.
    """

    name: str
    key: str
    values: tuple[float, ...]
    spec: str

    @property
    def size(self) -> int:
        return len(self.values)

    @property
    def is_constant(self) -> bool:
        return len(self.values) == 1

    def array(self) -> np.ndarray:
        return np.asarray(self.values, dtype=float)


def _num(field: str, text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ConfigError(field, text, f"{what}: a number") from None
    if not math.isfinite(v):
        raise ConfigError(field, text, f"{what}: a finite number")
    return v


def _resolve(name: str, field: str) -> str:
    if name in EXTRA_AXES:
        return name
    from ..sim.pack import resolve_key
    try:
        return resolve_key(name)
    except ConfigError as exc:
        raise ConfigError(field, name, f"a per-instance input name ({exc.allowed}; or initial_y)") from None


def _range(field: str, text: str, max_points: int | None) -> tuple[float, ...]:
    parts = text.split(":")
    if len(parts) != 3:
        raise ConfigError(field, text, "lo:hi:step (three numbers), a number, or v1;v2;...")
    lo, hi, step = (_num(field, t, w) for t, w in zip(parts, ("lo", "hi", "step")))
    if step <= 0:
        raise ConfigError(field, text, "a step > 0 in lo:hi:step")
    if hi < lo:
        raise ConfigError(field, text, f"hi >= lo in lo:hi:step (got hi = {hi:g} < lo = {lo:g})")
    span = (hi - lo) / step
    n = int(math.floor(span + _FLOAT_TOL * max(1.0, abs(span)))) + 1
    if max_points is not None and n > max_points:
        raise ConfigError(field, text, f"at most {max_points} points on one axis (this gives {n}); use --force")
    vals = lo + step * np.arange(n, dtype=float)
    if abs(vals[-1] - hi) <= _FLOAT_TOL * max(1.0, abs(hi), abs(step)):
        vals[-1] = hi
    # remove float noise such as 0.30000000000000004 where the step is decimal
    vals = np.array([float(f"{v:.12g}") for v in vals])
    return tuple(float(v) for v in vals)


def _parse_axis(item: str, max_points: int | None) -> Axis:
    if "=" not in item:
        raise ConfigError("--grid", item, "items name=lo:hi:step, name=v or name=v1;v2;... separated by commas")
    name, spec = (s.strip() for s in item.split("=", 1))
    field = f"--grid {name}" if name else "--grid"
    if not name:
        raise ConfigError("--grid", item, "a name before '='")
    if not spec:
        raise ConfigError(field, spec, "lo:hi:step, a number, or v1;v2;...")
    key = _resolve(name, field)
    if ":" in spec:
        vals = _range(field, spec, max_points)
    elif ";" in spec:
        vals = tuple(_num(field, t.strip(), "list value") for t in spec.split(";") if t.strip())
        if not vals:
            raise ConfigError(field, spec, "at least one value in v1;v2;...")
        if len(set(vals)) != len(vals):
            raise ConfigError(field, spec, "distinct values in a list")
    else:
        vals = (_num(field, spec, "constant"),)
    f = FIELD_BY_KEY.get(key)
    if f is not None:
        a = np.asarray(vals)
        bad = ((a < f.lo) if f.lo is not None else np.zeros(a.shape, bool)) | \
              ((a > f.hi) if f.hi is not None else np.zeros(a.shape, bool))
        if bad.any():
            raise ConfigError(field, float(a[bad][0]), f"values in [{f.lo:g}, {f.hi:g}] {f.unit} ({key})")
    return Axis(name, key, vals, spec)


@dataclass(frozen=True)
class Grid:
    """A sweep grid: swept axes (in array order) and constants.

    Build it with :func:`parse_grid`.
    """

    axes: tuple[Axis, ...]
    constants: tuple[Axis, ...]

    @property
    def names(self) -> list[str]:
        """Names of the swept axes (the array's dimensions)."""
        return [a.name for a in self.axes]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(a.size for a in self.axes)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64)) if self.axes else 1

    @property
    def spec(self) -> str:
        """The normalised specification text (swept axes then constants, as given)."""
        return ",".join(f"{a.name}={a.spec}" for a in self.axes + self.constants)

    def coords(self) -> dict[str, np.ndarray]:
        """One 1-D coordinate array per swept axis."""
        return {a.name: a.array() for a in self.axes}

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (used for the store's fingerprint)."""
        return {"axes": [{"name": a.name, "key": a.key, "values": list(a.values)} for a in self.axes],
                "constants": {a.name: a.values[0] for a in self.constants}}

    # ------------------------------------------------------------------ chunking
    def chunk_shape(self, chunk: int) -> tuple[int, ...]:
        """Rectangular chunk of at most ``max(chunk, last-axis part)`` points.

        The trailing axes are kept whole while they fit in ``chunk`` points; the first axis that
        does not fit is cut into the largest whole slab; the leading axes get 1.
        """
        if chunk < 1:
            raise ConfigError("--chunk", chunk, "an integer >= 1 (grid points per chunk)")
        shape = self.shape
        out = [1] * len(shape)
        left = int(chunk)
        for d in range(len(shape) - 1, -1, -1):
            take = min(shape[d], max(1, left))
            out[d] = take
            if take < shape[d]:
                break
            left //= shape[d]
        return tuple(out)

    def chunk_grid(self, chunk_shape: tuple[int, ...]) -> tuple[int, ...]:
        """Number of chunks along each axis."""
        return tuple(-(-n // c) for n, c in zip(self.shape, chunk_shape))

    def chunks(self, chunk_shape: tuple[int, ...]) -> Iterator[tuple[tuple[int, ...], tuple[slice, ...]]]:
        """Yield ``(chunk_index, slices)`` for every chunk in C order (uneven edges clipped)."""
        cg = self.chunk_grid(chunk_shape)
        for idx in itertools.product(*(range(g) for g in cg)):
            yield idx, tuple(slice(i * c, min((i + 1) * c, n)) for i, c, n in zip(idx, chunk_shape, self.shape))

    def chunk_spec(self, index: tuple[int, ...], slices: tuple[slice, ...]) -> dict[str, Any]:
        """The self-contained description of one chunk that :func:`evaluate_chunk` needs."""
        return {"index": [int(i) for i in index],
                "start": [int(s.start) for s in slices], "stop": [int(s.stop) for s in slices],
                "axes": {a.key: list(a.values[s]) for a, s in zip(self.axes, slices)},
                "axis_order": [a.key for a in self.axes],
                "constants": {a.key: a.values[0] for a in self.constants}}


def parse_grid(spec: str | Mapping[str, Any] | Grid, *, force: bool = False,
               max_points: int = MAX_POINTS) -> Grid:
    """Parse a grid specification.

    Parameters
    ----------
    spec : str, mapping or Grid
        ``"kp=0:1000:1,ki=0:1000:1,kd=1"``, or a mapping ``{"kp": "0:1000:1", "kd": 1,
        "setpoint": [0.01, 0.02]}`` (the ``[sweep.grid]`` TOML table form).
    force : bool
        Accept grids of more than ``max_points`` points.
    max_points : int
        The size limit without ``force``.

    Returns
    -------
    Grid

    Raises
    ------
    pamtune.errors.ConfigError
        Naming the axis and the problem: malformed item, unknown or batch-wide name, step <= 0,
        hi < lo, values outside the field's range, repeated axis, too many points.
    """
    if isinstance(spec, Grid):
        return spec
    if isinstance(spec, Mapping):
        items = []
        for k, v in spec.items():
            if isinstance(v, (list, tuple)):
                v = ";".join(repr(float(x)) for x in v)
            items.append(f"{k}={v}")
    elif isinstance(spec, str):
        items = [s.strip() for s in spec.split(",") if s.strip()]
    else:
        raise ConfigError("--grid", spec, "a string 'name=lo:hi:step,...' or a table")
    if not items:
        raise ConfigError("--grid", spec, "at least one item name=lo:hi:step")
    lim = None if force else max_points
    parsed = [_parse_axis(it, lim) for it in items]
    seen: dict[str, str] = {}
    for a in parsed:
        if a.key in seen:
            raise ConfigError(f"--grid {a.name}", a.spec, f"each input once ('{seen[a.key]}' already sets {a.key})")
        seen[a.key] = a.name
    axes = tuple(a for a in parsed if not a.is_constant)
    consts = tuple(a for a in parsed if a.is_constant)
    g = Grid(axes, consts)
    if not force and g.size > max_points:
        raise ConfigError("--grid", g.spec if len(g.spec) < 200 else f"{g.shape}",
                          f"at most {max_points} grid points without --force (this grid has {g.size})")
    return g
