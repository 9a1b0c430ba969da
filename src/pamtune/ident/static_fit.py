"""Static force-model identification from measured (pressure, length, force) maps.

Workflow: :func:`load_force_map` reads a CSV (clear :class:`~pamtune.errors.DataError` on bad
files), :func:`select` builds a train/held-out split by pressure or length, :func:`fit_static`
estimates a :class:`~pamtune.models.force_models.StaticForceModel`'s parameters with bounded
``scipy.optimize.least_squares`` from several starts, and :func:`error_metrics` scores any model
on any subset. :func:`plot_fit` draws measured against model force.

Slack rows
----------
A measured force of 0 means the muscle could not pull (slack), not "exactly 0 N". Every model
prediction is clamped, ``max(T_model, 0)``, and compared with the measurement on *all* rows. On
a slack row that residual is ``max(T_model, 0)``: zero whenever the model also predicts no
tension, positive only when the model claims a pull that was not there. This is the one-sided
inequality ``T_model <= 0`` written as a least-squares penalty. The error metrics use the same
clamped residual; they are also given separately for the tension rows and the slack rows.
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..errors import ConfigError, DataError
from ..models.force_models import StaticForceModel, model_class

__all__ = [
    "ForceMap", "load_force_map", "packaged_festo_map", "select", "parse_selection",
    "error_metrics", "fit_static", "FitResult", "initial_guess", "plot_fit", "write_params_toml",
]

_UNITS = {
    "pressure": {"pa": 1.0, "kpa": 1e3, "mpa": 1e6, "bar": 1e5, "mbar": 1e2, "psi": 6894.757293168},
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "force": {"n": 1.0, "kn": 1e3},
}
_PREFIXES = {
    "pressure": ("gauge_pressure", "pressure", "p"),
    "length": ("muscle_length", "length", "l"),
    "force": ("force", "pulling_force", "tension", "f"),
}


@dataclass
class ForceMap:
    """A measured static force map, SI units.

    Attributes
    ----------
    pressure_pa, length_m, force_n : ndarray
        Gauge pressure [Pa], muscle length [m], measured tension [N] per row.
    source : str
        Where it came from (file path).
    """

    pressure_pa: np.ndarray
    length_m: np.ndarray
    force_n: np.ndarray
    source: str = ""

    def __len__(self) -> int:
        return int(self.force_n.size)

    @property
    def slack(self) -> np.ndarray:
        """Rows where the muscle did not pull (measured force 0)."""
        return self.force_n <= 0.0

    @property
    def pressures(self) -> np.ndarray:
        """Distinct pressure levels [Pa], ascending."""
        return np.unique(self.pressure_pa)

    @property
    def lengths(self) -> np.ndarray:
        """Distinct lengths [m], ascending."""
        return np.unique(self.length_m)

    @property
    def max_force_n(self) -> float:
        """Largest measured force [N] (the normaliser of the % errors)."""
        return float(self.force_n.max())


def _column_kind(name: str) -> tuple[str, float] | None:
    """Map a header like ``gauge_pressure_bar`` to (kind, factor); None if not recognised."""
    low = name.strip().lower()
    m = re.match(r"^(.*?)[_ \[(]+([a-z%]+)[\])]?$", low)
    base, unit = (m.group(1), m.group(2)) if m else (low, "")
    for kind, prefixes in _PREFIXES.items():
        if base in prefixes:
            units = _UNITS[kind]
            if unit not in units:
                raise DataError(f"column '{name}': unknown {kind} unit '{unit}'; "
                                f"use a suffix among {', '.join('_' + u for u in units)}")
            return kind, units[unit]
    return None


def load_force_map(path: str | Path) -> ForceMap:
    """Read a force-map CSV with columns for gauge pressure, length and force.

    The header names the quantity and its unit, e.g. ``gauge_pressure_pa`` (or ``_kpa``,
    ``_bar``, ``_psi``), ``muscle_length_m`` (or ``_mm``, ``_cm``), ``force_n`` (or ``_kn``).

    Raises
    ------
    DataError
        For a missing file or column, an unknown unit, a non-numeric or NaN cell, a negative
        pressure or force, a non-positive length, or no data rows; the message names the
        column, row (1-based line number in the file) and value.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    with open(path, newline="") as fh:
        rows = [r for r in csv.reader(fh)]
    rows = [r for r in rows if r and not (len(r) == 1 and not r[0].strip()) and not r[0].lstrip().startswith("#")]
    if not rows:
        raise DataError(f"{path}: empty file (expected a header row)")
    header = rows[0]
    cols: dict[str, tuple[int, float, str]] = {}
    for i, h in enumerate(header):
        k = _column_kind(h)
        if k is not None:
            if k[0] in cols:
                raise DataError(f"{path}: two {k[0]} columns ('{cols[k[0]][2]}' and '{h}')")
            cols[k[0]] = (i, k[1], h)
    missing = [k for k in ("pressure", "length", "force") if k not in cols]
    if missing:
        want = {"pressure": "gauge_pressure_pa", "length": "muscle_length_m", "force": "force_n"}
        raise DataError(f"{path}: missing column(s) {', '.join(want[m] for m in missing)} "
                        f"(header has: {', '.join(header)})")
    data = {k: [] for k in cols}
    for lineno, r in enumerate(rows[1:], start=2):
        for kind, (i, factor, name) in cols.items():
            if i >= len(r) or not r[i].strip():
                raise DataError(f"{path}: row {lineno}, column '{name}': missing value")
            try:
                v = float(r[i])
            except ValueError:
                raise DataError(f"{path}: row {lineno}, column '{name}': "
                                f"non-numeric value {r[i]!r}") from None
            if not math.isfinite(v):
                raise DataError(f"{path}: row {lineno}, column '{name}': value {r[i]!r} is not finite")
            if kind in ("pressure", "force") and v < 0:
                raise DataError(f"{path}: row {lineno}, column '{name}': negative {kind} {v:g} "
                                f"({'gauge pressure must be >= 0' if kind == 'pressure' else 'tension must be >= 0; 0 means slack'})")
            if kind == "length" and v <= 0:
                raise DataError(f"{path}: row {lineno}, column '{name}': length {v:g} must be > 0")
            data[kind].append(v * factor)
    if not data["force"]:
        raise DataError(f"{path}: no data rows after the header")
    return ForceMap(np.array(data["pressure"]), np.array(data["length"]), np.array(data["force"]),
                    source=str(path))


def packaged_festo_map() -> ForceMap:
    """The Festo DMSP-20-300 map shipped with pamtune (Martens & Boblan 2017, table A1)."""
    return load_force_map(Path(__file__).resolve().parents[1] / "data" / "festo_dmsp20_300_force_map.csv")


# ---------------------------------------------------------------------------------------------
def _match_levels(values: Iterable[float], levels: np.ndarray, field_name: str, unit: str) -> list[float]:
    out = []
    for v in values:
        hit = np.isclose(levels, v, rtol=1e-6, atol=1e-12)
        if not hit.any():
            raise ConfigError(field_name, v, f"one of the data's levels: "
                              f"{', '.join(f'{x:g}' for x in levels)} {unit}")
        out.append(float(levels[hit][0]))
    return out


def _quantity(text: str, kind: str, field_name: str) -> float:
    """``parse_quantity`` that also takes a bare number string as SI."""
    from ..units import parse_quantity

    try:
        return float(text)
    except ValueError:
        return parse_quantity(text, kind, field_name)


def parse_selection(text: str, data: ForceMap, by: str) -> np.ndarray:
    """Rows to train on from a CLI selection string.

    Parameters
    ----------
    text : str
        Comma-separated items, each a level (``"1.1bar"``, ``"110000"``), a closed range
        ``"LO..HI"`` (``"0..3.75bar"``, the unit of HI applies to LO if LO has none), or the
        keywords ``every-other`` / ``every-other:1`` (levels 0, 2, 4, ... or 1, 3, 5, ...).
    data : ForceMap
    by : {"pressure", "length"}

    Returns
    -------
    ndarray of bool
        Training mask over the rows.
    """
    col = data.pressure_pa if by == "pressure" else data.length_m
    levels = np.unique(col)
    field_name = f"--train-{by}s"
    unit = "Pa" if by == "pressure" else "m"
    chosen: list[float] = []
    for item in [s.strip() for s in text.split(",") if s.strip()]:
        if item.startswith("every-other"):
            off = 0
            if ":" in item:
                try:
                    off = int(item.split(":", 1)[1])
                except ValueError:
                    raise ConfigError(field_name, item, "every-other or every-other:OFFSET") from None
            chosen.extend(levels[off::2].tolist())
        elif ".." in item:
            lo_s, hi_s = item.split("..", 1)
            hi_m = re.match(r"^\s*[-+.\deE]+\s*([a-zA-Z%]*)\s*$", hi_s)
            u = hi_m.group(1) if hi_m else ""
            if lo_s.strip() and not re.search(r"[a-zA-Z]", lo_s):
                lo_s = lo_s + u
            lo = _quantity(lo_s, by, field_name) if lo_s.strip() else -np.inf
            hi = _quantity(hi_s, by, field_name)
            sel = levels[(levels >= lo * (1 - 1e-9)) & (levels <= hi * (1 + 1e-9))]
            if sel.size == 0:
                raise ConfigError(field_name, item, f"a range containing some of the data's levels "
                                  f"({levels.min():g}..{levels.max():g} {unit})")
            chosen.extend(sel.tolist())
        else:
            chosen.extend(_match_levels([_quantity(item, by, field_name)], levels, field_name, unit))
    if not chosen:
        raise ConfigError(field_name, text, "at least one level")
    return np.isin(col, np.array(chosen))


def select(data: ForceMap, train_pressures: Sequence[float] | None = None,
           train_lengths: Sequence[float] | None = None) -> np.ndarray:
    """Training mask from explicit pressure levels [Pa] or length levels [m] (None: all rows)."""
    if train_pressures is not None and train_lengths is not None:
        raise ConfigError("train selection", "both", "pressures or lengths, not both")
    if train_pressures is not None:
        lv = _match_levels(train_pressures, data.pressures, "train_pressures", "Pa")
        return np.isin(data.pressure_pa, lv)
    if train_lengths is not None:
        lv = _match_levels(train_lengths, data.lengths, "train_lengths", "m")
        return np.isin(data.length_m, lv)
    return np.ones(len(data), dtype=bool)


# ---------------------------------------------------------------------------------------------
def error_metrics(model: StaticForceModel, data: ForceMap, mask: np.ndarray | None = None,
                  f_norm: float | None = None) -> dict[str, float]:
    """Errors of ``model`` on the rows ``mask`` of ``data``.

    Parameters
    ----------
    f_norm : float, optional
        Force [N] the percentages refer to; default the largest measured force of the whole
        map (the convention of Martens & Boblan 2017).

    Returns
    -------
    dict
        ``n`` rows, ``max_abs_n``, ``rms_n``, ``max_pct``, ``rms_pct`` (all rows, clamped
        residual), ``tension_max_pct``/``tension_rms_pct`` (rows with a measured pull only) and
        ``slack_rows``, ``slack_violation_max_n`` (largest tension the model predicts where the
        muscle was slack).
    """
    m = np.ones(len(data), bool) if mask is None else np.asarray(mask, bool)
    fn = data.max_force_n if f_norm is None else float(f_norm)
    pred = model.force(data.pressure_pa[m], data.length_m[m])
    meas = data.force_n[m]
    r = pred - meas
    t = meas > 0
    out: dict[str, float] = {"n": int(m.sum())}
    if r.size == 0:
        return {**out, "max_abs_n": math.nan, "rms_n": math.nan, "max_pct": math.nan, "rms_pct": math.nan}
    out["max_abs_n"] = float(np.max(np.abs(r)))
    out["rms_n"] = float(np.sqrt(np.mean(r * r)))
    out["max_pct"] = 100.0 * out["max_abs_n"] / fn
    out["rms_pct"] = 100.0 * out["rms_n"] / fn
    if t.any():
        out["tension_max_pct"] = 100.0 * float(np.max(np.abs(r[t]))) / fn
        out["tension_rms_pct"] = 100.0 * float(np.sqrt(np.mean(r[t] ** 2))) / fn
    out["slack_rows"] = int((~t).sum())
    out["slack_violation_max_n"] = float(pred[~t].max()) if (~t).any() else 0.0
    return out


def initial_guess(model_name: str, data: ForceMap, mask: np.ndarray | None = None) -> dict[str, float]:
    """Data-driven starting point: the ideal cylinder's two coefficients by linear least squares.

    ``T = p (3 l^2 - L^2)/(4 pi n^2) = c1 p l^2 - c2 p`` on the rows with a measured pull gives
    ``n = sqrt(3/(4 pi c1))`` and ``L = sqrt(3 c2 / c1)``; the other parameters start at values
    derived from these (rest length = longest measured length) or their defaults.
    """
    cls = model_class(model_name)
    m = np.ones(len(data), bool) if mask is None else np.asarray(mask, bool)
    t = m & (data.force_n > 0)
    if t.sum() < 2:
        t = data.force_n > 0
    p, l, F = data.pressure_pa[t], data.length_m[t], data.force_n[t]
    A = np.column_stack([p * l * l, -p])
    (c1, c2), *_ = np.linalg.lstsq(A, F, rcond=None)
    guess: dict[str, float] = {}
    names = cls.param_names()
    l_long = float(data.length_m.max())
    if c1 > 0 and c2 > 0:
        n = math.sqrt(3.0 / (4 * math.pi * c1))
        L = math.sqrt(3.0 * c2 / c1)
        L = max(L, 1.05 * l_long)
        guess.update(thread_length_m=L, turns=n)
    if "rest_length_m" in names:
        guess["rest_length_m"] = l_long
    if model_name == "tondu-lopez" and "thread_length_m" in guess:
        l0 = l_long
        a0 = math.acos(min(l0 / guess["thread_length_m"], 0.99))
        guess["rest_braid_angle_deg"] = math.degrees(a0)
        guess["rest_radius_m"] = guess["thread_length_m"] * math.sin(a0) / (2 * math.pi * guess["turns"])
        guess.pop("thread_length_m")
        guess.pop("turns")
    if model_name == "elastic":
        guess["bladder_force_n"] = 0.1 * float(data.force_n.max())
        guess["bladder_length_m"] = 0.02 * l_long
    out = {}
    for k, v in guess.items():
        if k in names:
            spec = cls.param_spec(k)
            out[k] = float(np.clip(v, spec.lower, spec.upper))
    return out


@dataclass
class FitResult:
    """Outcome of :func:`fit_static`.

    Attributes
    ----------
    model : StaticForceModel
        The fitted model.
    free : list of str
        Names of the fitted parameters.
    stderr : dict
        Standard error of each free parameter (``sqrt(diag(s^2 (J^T J)^+))``, ``s^2`` the
        residual variance ``2 cost / (m - p)``); NaN when not determined.
    cov : ndarray
        Covariance of the free parameters, in ``free`` order.
    train, test : dict
        :func:`error_metrics` on the training and held-out rows (``test`` empty if none).
    cost : float
        Half the sum of squared residuals [N^2] at the solution.
    n_starts, best_start : int
        Starts tried and the one that won.
    rank_deficient : bool
        ``J^T J`` (columns scaled to unit norm) numerically singular: some parameter
        combination is not identified.
    at_bound : list of str
        Free parameters that ended on a bound (their standard error is not meaningful).
    problems : list of str
        Why the fit cannot be trusted (empty: nothing found): fewer training rows than free
        parameters, a rank-deficient Jacobian, unphysical values (:data:`PHYSICAL_SIGNS`).
        ``pamtune fit static`` prints them and exits with status 3.
    """

    model: StaticForceModel
    free: list[str]
    stderr: dict[str, float]
    cov: np.ndarray
    train: dict[str, float]
    test: dict[str, float]
    cost: float
    n_starts: int
    best_start: int
    rank_deficient: bool
    starts_cost: list[float] = field(default_factory=list)
    at_bound: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def trusted(self) -> bool:
        """No :attr:`problems` found."""
        return not self.problems

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        p = self.model.params
        return {
            "model": self.model.name,
            "params": p,
            "free": self.free,
            "stderr": self.stderr,
            "rel_stderr": {k: (self.stderr[k] / abs(p[k]) if p[k] else math.nan) for k in self.free},
            "train": self.train,
            "test": self.test,
            "cost_n2": self.cost,
            "n_starts": self.n_starts,
            "best_start": self.best_start,
            "rank_deficient": self.rank_deficient,
            "at_bound": self.at_bound,
            "problems": list(self.problems),
            "trusted": self.trusted,
            "muscle": self.model.muscle_fragment(),
        }


#: Parameters whose sign physics fixes although the model's bounds allow both (for a flexible
#: optimiser): ``name -> (+1 for >= 0, reason)``. A fit that ends on the wrong side is flagged.
PHYSICAL_SIGNS: dict[str, tuple[int, str]] = {
    "bladder_stiffness_n_per_m": (+1, "a rubber bladder resists contraction (stiffness >= 0); a negative "
                                      "stiffness would push the muscle shorter, it fits noise or too few rows"),
}


def fit_static(model_name: str, data: ForceMap, train: np.ndarray | None = None, *,
               fixed: Mapping[str, float] | None = None, free: Iterable[str] = (),
               bounds: Mapping[str, tuple[float, float]] | None = None,
               init: Mapping[str, float] | None = None, n_starts: int = 8,
               seed: int = 0) -> FitResult:
    """Fit a static force model to a force map by bounded nonlinear least squares.

    Parameters
    ----------
    model_name : str
        A registered model (:func:`pamtune.models.force_models.available_models`).
    data : ForceMap
    train : ndarray of bool, optional
        Rows to fit (default all); the rest are the held-out set.
    fixed : mapping, optional
        Parameters held at the given values.
    free : iterable of str
        Parameters to fit although their :attr:`Param.fit` is False.
    bounds : mapping, optional
        Tighter ``(lower, upper)`` for some parameters.
    init : mapping, optional
        Starting values (default :func:`initial_guess`).
    n_starts : int
        Number of starts: the first from ``init``, the rest uniform in the bounds around it
        (half within +/-30 % of the start, half anywhere in the bounds).
    seed : int
        Seed of the random starts.

    Returns
    -------
    FitResult
    """
    from scipy.optimize import least_squares

    cls = model_class(model_name)
    fixed = dict(fixed or {})
    free_extra = set(free)
    for k in list(fixed) + list(free_extra) + list((bounds or {}).keys()) + list((init or {}).keys()):
        cls.param_spec(k)
    train = np.ones(len(data), bool) if train is None else np.asarray(train, bool)
    if train.sum() == 0:
        raise ConfigError("train selection", 0, "at least one training row")
    names = [p.name for p in cls.PARAMS if p.name not in fixed and (p.fit or p.name in free_extra)]
    if not names:
        raise ConfigError("free parameters", [], "at least one parameter to fit")
    start = {**{p.name: p.default for p in cls.PARAMS}, **initial_guess(model_name, data, train),
             **dict(init or {}), **fixed}
    lo = np.array([cls.param_spec(k).lower for k in names], float)
    hi = np.array([cls.param_spec(k).upper for k in names], float)
    for k, (a, b) in (bounds or {}).items():
        if k in names:
            i = names.index(k)
            lo[i], hi[i] = max(lo[i], a), min(hi[i], b)
            if lo[i] >= hi[i]:
                raise ConfigError(f"--bound {k}", (a, b), f"a range inside [{cls.param_spec(k).lower:g}, {cls.param_spec(k).upper:g}]")
    base = {k: v for k, v in start.items() if k not in names}
    p_tr, l_tr, f_tr = data.pressure_pa[train], data.length_m[train], data.force_n[train]
    penalty = 10.0 * max(data.max_force_n, 1.0)

    def build(x: np.ndarray) -> StaticForceModel | None:
        try:
            return cls(**base, **dict(zip(names, (float(v) for v in x))))
        except ConfigError:
            return None

    def resid(x: np.ndarray) -> np.ndarray:
        mdl = build(x)
        if mdl is None:
            return np.full(f_tr.shape, penalty)
        r = mdl.force(p_tr, l_tr) - f_tr
        return np.where(np.isfinite(r), r, penalty)

    rng = np.random.default_rng(seed)
    x0 = np.clip(np.array([start[k] for k in names], float), lo, hi)
    starts = [x0]
    for i in range(1, max(1, n_starts)):
        if i % 2:
            x = x0 * (1 + 0.3 * rng.uniform(-1, 1, x0.size))
        else:
            x = lo + rng.uniform(0, 1, x0.size) * (hi - lo)
        starts.append(np.clip(x, lo, hi))
    best = None
    costs = []
    for i, xs in enumerate(starts):
        # keep the start strictly inside the bounds
        xs = np.minimum(np.maximum(xs, lo + 1e-9 * (hi - lo)), hi - 1e-9 * (hi - lo))
        try:
            res = least_squares(resid, xs, bounds=(lo, hi), x_scale="jac", method="trf",
                                xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
        except (ValueError, FloatingPointError):
            costs.append(math.inf)
            continue
        ok = build(res.x) is not None
        costs.append(float(res.cost) if ok else math.inf)
        if ok and (best is None or res.cost < best[0].cost):
            best = (res, i)
    if best is None:
        raise ConfigError("fit", model_name, "a model whose fit converged from at least one start")
    res, ibest = best
    model = build(res.x)
    assert model is not None
    J = res.jac
    m_rows, n_par = J.shape
    dof = max(m_rows - n_par, 1)
    s2 = 2.0 * res.cost / dof
    # Scale the columns before inverting: parameters differ by 20 orders of magnitude.
    dcol = np.linalg.norm(J, axis=0)
    dcol = np.where(dcol > 0, dcol, 1.0)
    Js = J / dcol
    sv = np.linalg.svd(Js, compute_uv=False)
    # fewer singular values than parameters (fewer rows than parameters) is rank deficiency too
    rank_def = bool(sv.size < n_par or sv.min() <= sv.max() * 1e-8)
    cov = s2 * np.linalg.pinv(Js.T @ Js, rcond=1e-12) / np.outer(dcol, dcol)
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    at_bound = [k for i, k in enumerate(names)
                if min(res.x[i] - lo[i], hi[i] - res.x[i]) <= 1e-6 * (hi[i] - lo[i])]
    stderr = {k: (float(se[i]) if (se[i] > 0 and np.linalg.norm(J[:, i]) > 0) else math.nan)
              for i, k in enumerate(names)}
    test_mask = ~train
    n_train = int(np.count_nonzero(train))
    problems = []
    if n_train <= n_par:  # no residual degrees of freedom: no standard errors either
        stderr = {k: math.nan for k in names}
        problems.append(f"underdetermined: {n_train} training rows for {n_par} free parameters ({', '.join(names)}); "
                        "the model passes through every row, so its 0 % error and its standard errors mean nothing "
                        "(give more rows than free parameters, or hold some with --fix)")
    elif rank_def:
        problems.append("rank-deficient Jacobian: some combination of the free parameters is not identified by "
                        "these rows (hold one with --fix or add rows at other pressures and lengths)")
    for k, (sign, why) in PHYSICAL_SIGNS.items():
        if k in names and sign * model.params[k] < 0:
            problems.append(f"unphysical {k} = {model.params[k]:.6g}: {why}")
    return FitResult(
        model=model, free=names, stderr=stderr, cov=cov,
        train=error_metrics(model, data, train),
        test=error_metrics(model, data, test_mask) if test_mask.any() else {},
        cost=float(res.cost), n_starts=len(starts), best_start=ibest, rank_deficient=rank_def,
        starts_cost=costs, at_bound=at_bound, problems=problems,
    )


# ---------------------------------------------------------------------------------------------
def plot_fit(model: StaticForceModel, data: ForceMap, train: np.ndarray | None, path: str | Path,
             title: str | None = None) -> Path:
    """Force against length per pressure: measured (filled = training, open = held out, x =
    slack) and the model (lines)."""
    import matplotlib
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    train = np.ones(len(data), bool) if train is None else np.asarray(train, bool)
    fig = Figure(figsize=(8, 5.5))
    ax = fig.subplots()
    cmap = matplotlib.colormaps["viridis"]
    ps = data.pressures
    lg = np.linspace(data.length_m.min() * 0.98, data.length_m.max() * 1.005, 200)
    for j, p in enumerate(ps):
        c = cmap(j / max(len(ps) - 1, 1))
        m = data.pressure_pa == p
        ax.plot(lg, model.force(p, lg), color=c, lw=1.0)
        for sel, mk, fc in ((m & train & ~data.slack, "o", c), (m & ~train & ~data.slack, "o", "none"),
                            (m & data.slack, "x", c)):
            if sel.any():
                ax.scatter(data.length_m[sel], data.force_n[sel], marker=mk, facecolors=fc,
                           edgecolors=c if mk == "o" else None, color=c if mk == "x" else None, s=22)
    sm = ScalarMappable(cmap=cmap, norm=Normalize(ps.min() / 1e5, ps.max() / 1e5))
    fig.colorbar(sm, ax=ax, label="gauge pressure [bar]")
    ax.set_xlabel("muscle length [m]")
    ax.set_ylabel("tension [N]")
    ax.set_title(title or f"{model.name}: filled = train, open = held out, x = slack")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path


def write_params_toml(fit: FitResult, path: str | Path, source: str = "") -> Path:
    """Write the fitted parameters as a TOML fragment.

    ``[fit]`` (``kind = "static"``) holds the model name, ``params``, ``stderr`` and the
    errors; models with a braid geometry also get a ``[muscle]`` table (``rest_length_m``,
    ``initial_length_m`` = the rest length, ``thread_length_m``, ``turns``) in the simulator's
    field names, so :func:`pamtune.load_params` reads the file as a parameter set (fields it
    does not set come from the default set) and ``ParameterSet.extra["fit"]`` keeps the record.
    """
    tables: dict[str, dict[str, Any]] = {
        "fit": {
            "kind": "static",
            "model": fit.model.name,
            "source": source,
            "params": fit.model.params,
            "stderr": {k: v for k, v in fit.stderr.items()},
            "errors": {**{f"train_{k}": v for k, v in fit.train.items()},
                       **{f"test_{k}": v for k, v in fit.test.items()}},
            "trusted": fit.trusted,
            "problems": list(fit.problems),
        }
    }
    frag = fit.model.muscle_fragment()
    if frag:
        frag = dict(frag)
        if "rest_length_m" in frag:
            frag["initial_length_m"] = frag["rest_length_m"]
        tables = {"muscle": frag, **tables}
    from ..io import write_toml

    return write_toml(tables, path, header=f"pamtune fit static ({fit.model.name})")
