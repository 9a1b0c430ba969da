"""Objective maps: an in-memory view of a sweep (from a Zarr store or computed directly) and the
heatmap of the thesis's fig. 41 with the grid optimum and an optimiser's points on it."""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError, DataError
from ..params import ParameterSet
from .store import optimum_of

__all__ = ["SweepMap", "open_map", "IncompleteMapWarning", "coarse_map", "coarse_map_figure", "MapFigure", "read_points_csv",
           "parse_assignments", "load_study_points"]


@dataclass
class SweepMap:
    """An objective over a grid.

    Attributes
    ----------
    values : ndarray
        The objective, one dimension per axis (NaN where not computed).
    coords : dict
        ``axis name -> 1-D coordinate array``, in dimension order.
    objective : str
        Objective name.
    status : ndarray or None
        Simulator status per point (2 = capped: ``values`` is a lower bound there).
    constants : dict
        Fixed inputs of the sweep (``{"kd": 1.0}``).
    metrics : dict
        Secondary metric arrays.
    meta : dict
        The store's metadata when read from one.
    notes : list of str
        What :func:`open_map` found incomplete or damaged (empty when complete and intact).
    """

    values: np.ndarray
    coords: dict[str, np.ndarray]
    objective: str = "cost"
    status: np.ndarray | None = None
    constants: dict[str, float] = field(default_factory=dict)
    metrics: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def axes(self) -> list[str]:
        return list(self.coords)

    @property
    def shape(self) -> tuple[int, ...]:
        return self.values.shape

    @property
    def capped(self) -> np.ndarray:
        """True where the value is only a lower bound (early-stopped instance)."""
        if self.status is None:
            return np.zeros(self.values.shape, bool)
        return self.status == 2

    @property
    def computed(self) -> np.ndarray:
        """True where the point was computed."""
        if self.status is None:
            return ~np.isnan(self.values)
        return self.status >= 0

    def optimum(self) -> dict[str, Any]:
        """The grid point of the lowest finite value: ``{"cost", axis: value..., "index"}``."""
        return optimum_of(self.values, self.coords)

    def slice(self, **fixed: float) -> "SweepMap":
        """Fix some axes at (the coordinate nearest to) a value; they become constants."""
        idx: list[Any] = []
        consts = dict(self.constants)
        coords = {}
        for name, c in self.coords.items():
            if name in fixed:
                j = int(np.argmin(np.abs(c - float(fixed[name]))))
                spacing = float(np.min(np.abs(np.diff(c)))) if c.size > 1 else max(1.0, abs(float(c[0])))
                if abs(c[j] - float(fixed[name])) > 1e-6 * spacing:
                    near = ", ".join(f"{v:g}" for v in c[max(0, j - 1):j + 2])
                    raise ConfigError(f"--slice {name}", fixed[name],
                                      f"a value on the axis ({c[0]:g} .. {c[-1]:g}, {c.size} points; nearest: {near})")
                idx.append(j)
                consts[name] = float(c[j])
            else:
                idx.append(slice(None))
                coords[name] = c
        unknown = set(fixed) - set(self.coords)
        if unknown:
            raise ConfigError("--slice", ",".join(sorted(unknown)), "swept axes: " + ", ".join(self.coords))
        t = tuple(idx)
        return SweepMap(self.values[t], coords, self.objective, None if self.status is None else self.status[t],
                        consts, {k: v[t] for k, v in self.metrics.items()}, self.meta, list(self.notes))

    @property
    def unit(self) -> str:
        """The objective's unit, with the output unit of the system filled in (``"m s"`` for IAE
        of a linear muscle, ``"deg s"`` for an arm); empty when unknown."""
        from .. import objectives as _obj
        try:
            u = _obj.get(self.objective).unit
        except Exception:
            return ""
        out = _measurement_unit(self.meta)
        import re
        return re.sub(r"\bunit\b", out, u) if out else u

    def value_label(self) -> str:
        """``"IAE [m s]"``: the colour bar's (or 1-D plot's) label."""
        name = self.objective.upper() if self.objective in ("iae", "itae", "ise") else self.objective
        return f"{name} [{self.unit}]" if self.unit else name

    def axis_label(self, name: str) -> str:
        """``"kp [1/m]"``: an axis's name with the unit of the field it sweeps (as the parameter
        set's spec gives it; units of a per-unit output are those of the set's output)."""
        key = None
        for a in (self.meta.get("grid") or {}).get("axes", []):
            if a.get("name") == name:
                key = a.get("key")
        if key is None:
            from .grid import _resolve
            try:
                key = _resolve(name, name)
            except Exception:
                return name
        from ..params.spec import FIELD_BY_KEY
        f = FIELD_BY_KEY.get(key)
        unit = getattr(f, "unit", "") if f is not None else ("m" if key == "initial_y" else "")
        out = _measurement_unit(self.meta)
        import re
        if unit and out:
            unit = re.sub(r"\bunit\b", out, unit)
            output_relative = key.startswith("controller.") or key in ("initial_y", "scenario.setpoint")
            if out == "deg" and output_relative:   # gains and set-points are per output unit
                unit = re.sub(r"\bm\b", "deg", unit)
        return f"{name} [{unit}]" if unit and unit != "-" else name

    def default_log(self) -> bool:
        """Whether :meth:`plot` uses a logarithmic colour scale by default."""
        from .. import objectives as _obj
        try:
            if _obj.get(self.objective).cap_metric is not None:
                return True
        except Exception:
            pass
        v = np.asarray(self.values)
        pos = v[np.isfinite(v) & (v > 0)]
        return bool(pos.size and (v[np.isfinite(v)] > 0).all() and pos.max() > 100 * pos.min())

    def to_dict(self) -> dict[str, Any]:
        return {"objective": self.objective, "axes": self.axes, "shape": list(self.shape),
                "constants": self.constants, "optimum": self.optimum(),
                "computed": int(self.computed.sum()), "capped": int(self.capped.sum())}

    # ------------------------------------------------------------------ plotting
    def plot(self, path: str | None = None, *, points: Any = None, recommended: Any = None, log: bool | None = None,
             x: str | None = None, y: str | None = None, title: str | None = None, max_panels: int = 12,
             marks: Mapping[str, Any] | None = None):
        """Heatmap of the objective over two axes (fig. 41) with the grid optimum marked.

        Parameters
        ----------
        path : str, optional
            Save the figure there (PNG, PDF, SVG by extension).
        points : array (m, 2+) or mapping or list of mappings, optional
            Evaluated points to overlay (small grey dots). An array's columns are the map's x and
            y axes; mappings are keyed by axis name.
        recommended : same forms, optional
            Recommended points (black triangles, as the SA solutions of fig. 41).
        log : bool, optional
            Logarithmic colour scale. Default (None): logarithmic for integral objectives (iae,
            itae, ise: they span decades, and a linear scale shows a uniformly dark map) and for
            positive values spanning more than two decades; linear otherwise.
        x, y : str, optional
            Axis names for the horizontal and vertical direction (default: the first two axes).
            A third swept axis becomes a grid of panels, one per value (at most ``max_panels``,
            evenly picked); more axes need :meth:`slice` first.
        marks : mapping, optional
            Labelled points, ``{"swoa": (kp, ki), "sa": {"kp": .., "ki": ..}}``: one marker and
            legend entry each (a tuple's first two entries are the x and y axes' values). A
            point outside the map's range is listed in the legend as outside.

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib
        import matplotlib.pyplot as plt
        from matplotlib.colors import LogNorm, Normalize

        axes = self.axes
        if len(axes) == 1:
            return self._plot_1d(path, title)
        x = x or axes[0]
        y = y or [a for a in axes if a != x][0]
        for nm in (x, y):
            if nm not in axes:
                raise ConfigError("axis", nm, "a swept axis: " + ", ".join(axes))
        rest = [a for a in axes if a not in (x, y)]
        if len(rest) > 1:
            raise ConfigError("--slice", None, f"fix all but three axes (this map has {', '.join(axes)})")
        if rest:
            r = rest[0]
            cr = self.coords[r]
            pick = np.unique(np.linspace(0, cr.size - 1, min(cr.size, max_panels)).round().astype(int))
            panels = [(f"{r} = {cr[j]:g}", self.slice(**{r: cr[j]})) for j in pick]
        else:
            panels = [(None, self)]
        fin = np.isfinite(self.values)
        if log is None:
            log = self.default_log()
        vmin = float(np.nanmin(self.values[fin])) if fin.any() else 1.0
        vmax = float(np.nanmax(self.values[fin])) if fin.any() else 1.0
        if log:
            pos = self.values[fin & (self.values > 0)]
            vmin = float(pos.min()) if pos.size else 1e-12
            norm = LogNorm(vmin=vmin, vmax=max(vmax, vmin * 10))
        else:
            norm = Normalize(vmin=vmin, vmax=vmax if vmax > vmin else vmin + 1)
        n = len(panels)
        ncol = min(n, 4 if n > 4 else n)
        nrow = -(-n // ncol)
        fig, axs = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 4.3 * nrow), squeeze=False)
        glob = self.optimum()
        mesh = None
        for k, (label, m) in enumerate(panels):
            ax = axs[k // ncol][k % ncol]
            v = m.values if m.axes.index(x) == 0 else m.values.T
            vv = np.where(np.isfinite(v) & ((v > 0) if log else True), v, np.nan)
            cmap = matplotlib.colormaps["viridis"].with_extremes(bad="lightgrey")
            mesh = ax.pcolormesh(_edges(m.coords[x]), _edges(m.coords[y]), vv.T, norm=norm, cmap=cmap,
                                 shading="flat", rasterized=True)
            opt = m.optimum()
            if opt:
                ax.plot(opt[x], opt[y], "o", ms=11, mfc="none", mec="red", mew=2.2,
                        label=f"grid optimum ({x}={opt[x]:g}, {y}={opt[y]:g}, {self.objective}={opt['cost']:.4g})"
                        if not rest else f"panel optimum ({opt['cost']:.4g})")
            if rest and glob and glob.get(rest[0]) == m.constants.get(rest[0]):
                ax.plot(glob[x], glob[y], "*", ms=14, color="red", label="global optimum")
            if m.capped.any() and min(m.values.shape) > 1:
                cz = m.capped if m.axes.index(x) == 0 else m.capped.T
                ax.contour(m.coords[x], m.coords[y], cz.T.astype(float), levels=[0.5], colors="white",
                           linewidths=0.8)
            pts = _as_points(points, x, y)
            if pts is not None and len(pts):
                ax.plot(pts[:, 0], pts[:, 1], ".", ms=3, color="0.25", alpha=0.6, label=f"evaluated ({len(pts)})")
            rec = _as_points(recommended, x, y)
            if rec is not None and len(rec):
                ax.plot(rec[:, 0], rec[:, 1], "^", ms=9, color="black", mec="white", mew=0.8, label="recommended")
            for j, (lab, pt) in enumerate((marks or {}).items()):
                xy = _as_points(pt if isinstance(pt, Mapping) else np.asarray(pt, float)[:2], x, y)[0]
                xe, ye = _edges(m.coords[x])[[0, -1]], _edges(m.coords[y])[[0, -1]]
                inside = xe[0] <= xy[0] <= xe[1] and ye[0] <= xy[1] <= ye[1]
                ax.plot(xy[0], xy[1], _MARKERS[j % len(_MARKERS)], ms=10, color=f"C{(j + 1) % 10}", mec="white",
                        mew=1.0, label=f"{lab} ({x}={xy[0]:.4g}, {y}={xy[1]:.4g})" + ("" if inside else ": outside"))
            ax.set_xlim(_edges(m.coords[x])[[0, -1]])
            ax.set_ylim(_edges(m.coords[y])[[0, -1]])
            ax.set_xlabel(self.axis_label(x))
            ax.set_ylabel(self.axis_label(y))
            ax.set_title(label or (title or _default_title(self)), fontsize=10)
            ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
        for k in range(n, nrow * ncol):
            axs[k // ncol][k % ncol].axis("off")
        if mesh is not None:
            cb = fig.colorbar(mesh, ax=axs.ravel().tolist(), shrink=0.9)
            cb.set_label(self.value_label() + (", log scale" if log else "") +
                         ("; white contour: capped, lower bound" if self.capped.any() else ""))
        if rest and title:
            fig.suptitle(title)
        if path is not None:
            fig.savefig(path, dpi=130)
            plt.close(fig)
        return fig

    def _plot_1d(self, path, title):
        import matplotlib.pyplot as plt
        (name, c), = self.coords.items()
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(c, self.values, "-")
        opt = self.optimum()
        if opt:
            ax.plot(opt[name], opt["cost"], "o", mfc="none", mec="red", ms=10, label=f"optimum {name}={opt[name]:g}")
            ax.legend()
        if self.default_log() and np.any(np.asarray(self.values) > 0):
            ax.set_yscale("log")
        ax.set_xlabel(self.axis_label(name))
        ax.set_ylabel(self.value_label())
        ax.set_title(title or _default_title(self))
        if path is not None:
            fig.savefig(path, dpi=130)
            plt.close(fig)
        return fig


_MARKERS = ("^", "s", "D", "v", "P", "X", "h", "<", ">")


def _measurement_unit(meta: Mapping[str, Any]) -> str:
    """The output unit (``m`` or ``deg``) of the system a map was computed for, from its metadata."""
    if meta.get("unit"):
        return str(meta["unit"])
    load = None
    cfg = meta.get("sweep_config")
    if isinstance(cfg, Mapping):
        load = cfg.get("params", {}).get("load", {}).get("type")
    if load is None and meta.get("config_toml"):
        import tomllib
        try:
            load = tomllib.loads(meta["config_toml"]).get("load", {}).get("type")
        except Exception:
            load = None
    if load is None:
        return ""
    return "m" if load == "mass_spring" else "deg"


def _default_title(m: SweepMap) -> str:
    c = ", ".join(f"{k} = {v:g}" for k, v in m.constants.items())
    return f"{m.objective} map" + (f" at {c}" if c else "")


def _edges(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, float)
    if c.size == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = (c[1:] + c[:-1]) / 2
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def _as_points(pts: Any, x: str, y: str) -> np.ndarray | None:
    if pts is None:
        return None
    if isinstance(pts, Mapping):
        if x in pts and y in pts:
            return np.column_stack([np.atleast_1d(np.asarray(pts[x], float)), np.atleast_1d(np.asarray(pts[y], float))])
        raise ConfigError("points", sorted(pts), f"columns {x} and {y}")
    if isinstance(pts, (list, tuple)) and pts and isinstance(pts[0], Mapping):
        return np.array([[float(p[x]), float(p[y])] for p in pts if x in p and y in p]).reshape(-1, 2)
    a = np.asarray(pts, dtype=float)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] < 2:
        raise ConfigError("points", f"array of shape {a.shape}", f"an (m, 2+) array with columns {x}, {y}, ...")
    return a[:, :2]


class IncompleteMapWarning(UserWarning):
    """A sweep store read by :func:`open_map` has chunks not computed yet (NaN there)."""


def open_map(path: str | Path, *, damaged: str = "raise", warn: bool = True) -> SweepMap:
    """Read a sweep store written by ``pamtune sweep`` into a :class:`SweepMap`.

    Every chunk flagged done is checked as it is read (it exists, decodes, holds no unset point
    and matches the CRC-32 stored with its flag: :func:`pamtune.sweep.store.verify_store`).

    Parameters
    ----------
    path : str or Path
        The store.
    damaged : {"raise", "warn"}
        What to do about a chunk that is flagged done but missing, unreadable or altered: raise a
        :class:`~pamtune.errors.DataError` naming the chunk, the file and the repair
        (``pamtune sweep --repair --out PATH``), or warn and show it as a hole (NaN, status -1).
    warn : bool
        Issue an :class:`IncompleteMapWarning` when some chunks are not computed yet (a sweep
        stopped early); the reason is in :attr:`SweepMap.notes` either way.

    Returns
    -------
    SweepMap
        ``notes`` lists what is incomplete or damaged (empty for a complete, intact store).
    """
    import warnings

    import zarr
    from .store import ATTR, repair_hint, verify_store
    if damaged not in ("raise", "warn"):
        raise ConfigError("damaged", damaged, "'raise' or 'warn'")
    p = Path(path)
    if not (p / "zarr.json").is_file():
        raise DataError(f"{p}: not a Zarr store (no zarr.json); write one with `pamtune sweep ... --out {p}`")
    try:
        g = zarr.open_group(str(p), mode="r")
        meta = dict(g.attrs.get(ATTR, {}))
    except Exception as exc:
        raise DataError(f"{p}: the store's metadata (zarr.json) does not read ({type(exc).__name__}: {exc}); "
                        "it cannot be repaired in place: compute it again with --overwrite") from None
    if not meta:
        raise DataError(f"{p}: a Zarr group without pamtune sweep metadata (attrs['{ATTR}'])")
    data: dict[str, np.ndarray] = {}
    try:
        problems = verify_store(p, g, meta, data=data)
        coords = {a: np.asarray(g[f"coords/{a}"][...]) for a in meta["axes"]}
    except DataError:
        raise
    except Exception as exc:
        raise DataError(f"{p}: does not read as a pamtune sweep store ({type(exc).__name__}: {exc}); "
                        + repair_hint(p)) from None
    notes: list[str] = []
    values, status = data["cost"], data["status"]
    metrics = {m: data[f"metrics/{m}"] for m in meta.get("metrics", [])}
    if problems:
        shown = "; ".join(str(pr) for pr in problems[:3]) + (f"; and {len(problems) - 3} more" if len(problems) > 3
                                                            else "")
        msg = f"{p}: {len(problems)} damaged chunk(s): {shown}. {repair_hint(p)}"
        if damaged == "raise":
            raise DataError(msg)
        notes.append(msg + " (shown as holes)")
        for pr in problems:
            sl = tuple(slice(i * c, min((i + 1) * c, n)) for i, c, n in
                       zip(pr.index, meta["chunk_shape"], meta["shape"]))
            values[sl] = np.nan
            status[sl] = -1
            for v in metrics.values():
                v[sl] = np.nan
    done = data["done"]
    if not done.all():
        left = int((~done).sum())
        notes.append(f"{p}: {left} of {done.size} chunks not computed yet (NaN on the map); re-run the sweep's "
                     f"command, or `pamtune sweep --repair --out {p}`, to finish it")
    if warn:
        for n in notes:
            warnings.warn(n, IncompleteMapWarning, stacklevel=2)
    return SweepMap(values, coords, meta["objective"], status, dict(meta.get("constants", {})), metrics, meta, notes)


def coarse_map(params: ParameterSet | str, *, kp: Any = "0:1000:50", ki: Any = "0:1000:50", kd: Any = 1.0,
               objective: str = "iae", cap: float | None = None, chunk: int = 4096, threads: int | None = None,
               progress: bool = False, **other: Any) -> SweepMap:
    """Compute a small objective map in memory (no store), e.g. for a demo figure.

    Parameters
    ----------
    params : ParameterSet or str
        The system.
    kp, ki, kd : array-like, str or float
        Axis values: an array/list, a ``"lo:hi:step"`` string, or a scalar (a constant).
    objective : str
        Objective name.
    cap : float, optional
        Early stop (values above the cap become lower bounds, flagged in ``status``).
    chunk : int
        Simulations per batch.
    **other
        Further axes or constants by input name (``setpoint=[0.01, 0.02]``).

    Returns
    -------
    SweepMap
        Call ``.plot(path, points=..., recommended=...)`` to draw it.
    """
    from ..sim import as_params
    from .core import evaluate_chunk, sweep_config
    from .grid import parse_grid
    p = as_params(params)
    spec: dict[str, Any] = {}
    for name, v in {"kp": kp, "ki": ki, "kd": kd, **other}.items():
        if isinstance(v, str):
            spec[name] = v
        elif np.ndim(v) == 0:
            spec[name] = repr(float(v))
        else:
            spec[name] = [float(t) for t in np.asarray(v, float).ravel()]
    grid = parse_grid(spec)
    if not grid.axes:
        raise ConfigError("coarse_map", spec, "at least one swept axis")
    cfg = sweep_config(p, objective, cap=cap, threads=threads)
    cs = grid.chunk_shape(chunk)
    values = np.full(grid.shape, np.nan)
    status = np.full(grid.shape, -1, np.int8)
    from tqdm.auto import tqdm
    for idx, sl in tqdm(list(grid.chunks(cs)), desc="map", unit="chunk", disable=not progress):
        out = evaluate_chunk(cfg, grid.chunk_spec(idx, sl))
        values[sl] = out[0]
        status[sl] = out[1]
    return SweepMap(values, grid.coords(), objective, status, {a.name: a.values[0] for a in grid.constants},
                    meta={"grid_spec": grid.spec, "config_name": p.name, "cap": cap, "unit": p.measurement_unit})


@dataclass
class MapFigure:
    """What :func:`coarse_map_figure` made: the figure's path, the grid optimum, the map, the time."""

    path: str
    optimum: dict[str, Any]
    map: SweepMap
    wall_s: float
    simulations: int


def _axis_values(name: str, v: Any) -> Any:
    """A tuple is ``(lo, hi, n)`` -> ``n`` evenly spaced values; strings, arrays, lists, scalars unchanged."""
    if isinstance(v, tuple):
        try:
            lo, hi, n = (float(t) for t in v)
        except (TypeError, ValueError):
            raise ConfigError(name, v, "(lo, hi, n) as a tuple; a list or array of values; 'lo:hi:step'; "
                                       "or a number") from None
        if not (n >= 1 and n == int(n) and hi >= lo):
            raise ConfigError(name, v, "(lo, hi, n) with hi >= lo and a whole number n >= 1 of points")
        return np.linspace(lo, hi, int(n))
    return v


def coarse_map_figure(params: ParameterSet | str, *, objective: str = "iae", kp: Any = (0.0, 4000.0, 41),
                      ki: Any = (0.0, 4000.0, 41), kd: Any = 1.0, out_dir: str | Path = ".",
                      name: str | None = None, mark: Mapping[str, Any] | None = None, log: bool = True,
                      cap: float | None = None, threads: int | None = None, title: str | None = None,
                      **other: Any) -> MapFigure:
    """Compute a coarse map, draw it with labelled gains marked, save it; for the demo and reports.

    Parameters
    ----------
    params : ParameterSet or str
        The system.
    objective : str
        Objective name.
    kp, ki, kd : tuple (lo, hi, n), str, list/array or float
        A tuple is always ``(lo, hi, n)``: ``n`` evenly spaced values from lo to hi (both
        included); ``"lo:hi:step"``; a list/array of values; or a scalar (a constant). Default: 41 x 41
        points on 0-4000 for kp and ki, kd = 1.
    out_dir : str or Path
        Folder of the figure (created).
    name : str, optional
        File name (default ``map_<objective>.png``).
    mark : mapping, optional
        Labelled gains to mark, ``{"swoa": (kp, ki), "sa": {"kp": .., "ki": ..}}``.
    log : bool
        Logarithmic colour scale.
    cap, threads
        As in :func:`coarse_map`.
    title : str, optional
        Figure title (default names the objective, the constants and the grid size).
    **other
        Further axes or constants (``setpoint=0.02``).

    Returns
    -------
    MapFigure
        ``path`` of the PNG, ``optimum`` (``{"cost", "kp", "ki", ...}`` without the index), the
        :class:`SweepMap`, the wall time and the number of simulations.
    """
    import time
    t0 = time.perf_counter()
    axes = {"kp": _axis_values("kp", kp), "ki": _axis_values("ki", ki), "kd": _axis_values("kd", kd)}
    axes.update({k: _axis_values(k, v) for k, v in other.items()})
    m = coarse_map(params, objective=objective, cap=cap, threads=threads, **axes)
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    path = d / (name or f"map_{objective}.png")
    size = "x".join(str(n) for n in m.shape)
    m.plot(str(path), marks=mark, log=log, title=title or f"{_default_title(m)} ({size} grid)")
    opt = {k: v for k, v in m.optimum().items() if k != "index"}
    return MapFigure(str(path), opt, m, time.perf_counter() - t0, int(m.values.size))


def read_points_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read evaluated points from a CSV with a header (columns such as ``kp,ki,kd,value``)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError("--points", str(p), "an existing CSV file with a header kp,ki[,...]")
    with p.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise DataError(f"{p}: no rows")
    cols: dict[str, list[float]] = {k.strip(): [] for k in rows[0] if k is not None}
    for i, r in enumerate(rows):
        for k in cols:
            try:
                cols[k].append(float(r[k]))
            except (TypeError, ValueError):
                cols[k].append(np.nan)
    return {k: np.asarray(v) for k, v in cols.items()}


def parse_assignments(text: str, field: str = "--recommended") -> dict[str, float]:
    """``"kp=120,ki=30"`` -> ``{"kp": 120.0, "ki": 30.0}``."""
    out: dict[str, float] = {}
    for item in (s.strip() for s in text.split(",") if s.strip()):
        if "=" not in item:
            raise ConfigError(field, item, "name=value items separated by commas")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise ConfigError(field, item, "name=number") from None
    if not out:
        raise ConfigError(field, text, "at least one name=value")
    return out


def load_study_points(storage: str, study_name: str | None) -> tuple[dict[str, np.ndarray], list[dict[str, float]]]:
    """Evaluated and recommended points of an Optuna study.

    ``storage`` is spelled as ``pamtune tune --study`` takes it: a SQLite file (``runs.db``) or an RDB
    URL (``sqlite:///runs.db``). ``study_name`` may be left out when the storage holds one study.

    Evaluated points are the complete trials' params; recommended points come from the study's
    user attribute ``"recommended"`` (``{"gains": {...}, ...}`` as :mod:`pamtune.study` writes it,
    a mapping of gains, a list of them, or a list of values in the trials' parameter order) and
    from trials whose user attribute ``"recommended"`` is true.
    """
    try:
        import optuna
    except ImportError:  # pragma: no cover
        raise ConfigError("--study", storage, "optuna installed (pip install optuna)") from None
    import os

    from ..study.storage import storage_url
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if "://" not in str(storage) and not os.path.isfile(str(storage)):   # never create an empty database
        raise ConfigError("--study", storage, "the SQLite file of a study (`pamtune tune ... --study runs.db`) "
                                              "or an Optuna RDB URL (sqlite:///runs.db)")
    url = storage_url(storage)          # the same spellings as `pamtune tune --study`
    try:
        names = optuna.get_all_study_names(storage=url)
    except Exception as exc:
        raise ConfigError("--study", storage, f"an Optuna storage ({type(exc).__name__}: {exc})") from None
    if study_name is None and len(names) != 1:
        raise ConfigError("--study-name", None, ("one of the studies in it: " + ", ".join(names)) if names else
                          f"a storage that holds a study ({storage} holds none)")
    if study_name is not None and study_name not in names:
        raise ConfigError("--study-name", study_name, "one of the studies in " + str(storage) + ": "
                          + (", ".join(names) or "(none)"))
    try:
        st = optuna.load_study(study_name=study_name or names[0], storage=url)
    except Exception as exc:
        raise ConfigError("--study", storage, f"an Optuna storage with study {study_name!r} ({exc})") from None
    trials = [t for t in st.trials if t.state == optuna.trial.TrialState.COMPLETE]
    names = sorted({k for t in trials for k in t.params})
    pts = {k: np.array([float(t.params.get(k, np.nan)) for t in trials]) for k in names}
    rec: list[dict[str, float]] = []
    ra = st.user_attrs.get("recommended")
    order = list(trials[0].params) if trials else names
    for r in (ra if isinstance(ra, list) and ra and not isinstance(ra[0], (int, float)) else [ra]):
        if isinstance(r, Mapping) and isinstance(r.get("gains"), Mapping):   # pamtune.study's form
            r = r["gains"]
        if isinstance(r, Mapping):
            rec.append({k: float(v) for k, v in r.items() if k in names and isinstance(v, (int, float))})
        elif isinstance(r, (list, tuple)) and r:
            rec.append({k: float(v) for k, v in zip(order, r)})
    for t in trials:
        if t.user_attrs.get("recommended") is True:
            rec.append({k: float(v) for k, v in t.params.items()})
    return pts, rec

