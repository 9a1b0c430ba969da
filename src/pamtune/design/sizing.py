"""Muscle sizing: search braid geometries and materials that meet an application's requirements.

A candidate design is a rest length ``l0``, a rest braid angle ``theta0`` and a rest braid
diameter ``D0`` (equivalently thread length ``L = l0 / cos theta0`` and turns
``n = L sin theta0 / (pi D0)``, thesis eq. 3.7), a bladder material and wall thickness, a braid
material and a fitting material. Every candidate of a grid is evaluated at once (NumPy) with a
static force model (:mod:`pamtune.models.force_models`):

force
    ``T(p_max, l0 (1 - eps_F)) >= F`` - the force at the stated contraction at maximum pressure;
stroke
    the contraction reached at ``p_max`` while pulling the load (``load_n``, default ``F``), i.e.
    the root of ``T(p_max, l) = load``, must reach the required stroke (fraction of ``l0``, or an
    absolute length);
length
    ``l0 <= length_max`` (the grid only holds such lengths);
diameter
    the largest diameter the muscle reaches - at free contraction (no load, ``p_max``), the
    envelope it needs - must not exceed ``diameter_max``;
bladder stretch
    that diameter over ``D0`` must stay below the bladder material's ``max_stretch``;
braid strength
    thread tension at rest and ``p_max``, ``t = (p pi D0^2/4 + T) / (N cos theta0)``, must leave
    the safety factor (default 3) against the braid material's tensile strength, for
    ``N = 48`` threads of 0.3 mm diameter (a common 2 x 24-carrier sleeve);
MRI zone IV
    with ``mri_zone4`` no material may be conductive or ferromagnetic (thesis chapter 2).

Feasible designs are ranked by size (envelope diameter, then length) or by force margin. When
nothing fits, :class:`DesignResult.binding` names the requirement(s) that bind and the best
value any candidate reaches for them.

Braid stiffness for the simulator: beyond the rest length the bladder holds the braid angle and
only the threads stretch, ``dl = F L / (N E A)``, so ``k_b = N E A / L`` (an estimate; the
thesis's 3e6 N/m is not derived from materials).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import ConfigError
from ..models.force_models import StaticForceModel, get_model, mooney_rivlin_tube_energy_derivative
from ..models.muscle import pressure_tension
from .materials import Material, catalogue, get_material, zone4_reasons

#: Threads in the braid and their diameter [m] (a 2 x 24-carrier sleeve of 0.3 mm yarn).
BRAID_THREADS = 48
THREAD_DIAMETER_M = 0.3e-3
#: Largest contraction of any ideal McKibben muscle, ``1 - 1/sqrt(3)`` (braid angle -> 0).
IDEAL_LIMIT = 1.0 - 1.0 / math.sqrt(3.0)
DESIGN_MODELS = ("gaylord", "klute-hannaford")


#: Highest supply gauge pressure a design may ask for [Pa]: pamtune sizes *pneumatic* muscles
#: (its valve and gas models are for air); compressed-air networks run at 6-10 bar and standard
#: pneumatic valves and fittings are rated to at most 16 bar (Festo's DMSP muscles: 6-8 bar).
MAX_GAUGE_PRESSURE_PA = 16e5
MAX_GAUGE_PRESSURE_REASON = ("the rating of standard pneumatic valves and fittings (air networks run at "
                             "6-10 bar; a hydraulic muscle is another design)")


@dataclass
class Requirements:
    """What the application needs (SI units, fractions for contractions).

    Attributes
    ----------
    force_n : float
        Force the muscle must exert at contraction ``force_contraction``, at ``pressure_max_pa``.
    force_contraction : float
        Contraction ratio at which ``force_n`` is required.
    pressure_max_pa : float
        Maximum gauge pressure available.
    stroke : float, optional
        Required contraction ratio under the load.
    stroke_m : float, optional
        Required absolute stroke [m] under the load (instead of, or as well as, ``stroke``).
    load_n : float, optional
        Load during the stroke; default ``force_n``.
    length_max_m : float
        Longest rest length allowed.
    diameter_max_m : float, optional
        Largest diameter allowed (envelope at free contraction).
    mri_zone4 : bool
        Reject conductive and ferromagnetic materials.
    safety_factor : float
        On the braid threads' tensile strength.
    """

    force_n: float
    force_contraction: float
    pressure_max_pa: float
    length_max_m: float
    stroke: float | None = None
    stroke_m: float | None = None
    load_n: float | None = None
    diameter_max_m: float | None = None
    mri_zone4: bool = False
    safety_factor: float = 3.0

    def __post_init__(self) -> None:
        checks = [("--force", self.force_n, self.force_n > 0, "a force > 0"),
                  ("--force (contraction)", self.force_contraction, 0 <= self.force_contraction < 1,
                   "a contraction in [0, 100) %"),
                  ("--pressure-max", self.pressure_max_pa, 0 < self.pressure_max_pa <= MAX_GAUGE_PRESSURE_PA,
                   f"a gauge pressure in (0, {MAX_GAUGE_PRESSURE_PA / 1e5:g} bar]: {MAX_GAUGE_PRESSURE_REASON}"),
                  ("--length-max", self.length_max_m, self.length_max_m > 0, "a length > 0")]
        if self.stroke is not None:
            checks.append(("--stroke", self.stroke, 0 < self.stroke < 1, "a contraction in (0, 100) %"))
        if self.stroke_m is not None:
            checks.append(("--stroke", self.stroke_m, 0 < self.stroke_m < self.length_max_m,
                           f"a length in (0, length-max = {self.length_max_m:g} m)"))
        if self.diameter_max_m is not None:
            checks.append(("--diameter-max", self.diameter_max_m, self.diameter_max_m > 0, "a length > 0"))
        if self.load_n is not None:
            checks.append(("--load", self.load_n, self.load_n >= 0, "a force >= 0"))
        checks.append(("--safety-factor", self.safety_factor, self.safety_factor >= 1, "a number >= 1"))
        for f, v, ok, allowed in checks:
            if not ok:
                raise ConfigError(f, v, allowed)

    @property
    def stroke_load_n(self) -> float:
        return self.force_n if self.load_n is None else self.load_n

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class SearchSpace:
    """Grid of candidate geometries (SI; angles in degrees)."""

    braid_angle_deg: Sequence[float] = tuple(np.arange(10.0, 50.5, 1.0))
    diameter_m: Sequence[float] | None = None  # default: 4 mm .. cap in 0.5 mm steps
    rest_length_m: Sequence[float] | None = None  # default: length_max (or a range, absolute stroke)
    wall_thickness_m: Sequence[float] = (0.5e-3, 1.0e-3, 1.5e-3, 2.0e-3)


@dataclass
class DesignResult:
    """Outcome of :func:`design`.

    Attributes
    ----------
    feasible : bool
    designs : list of dict
        The ranked feasible designs (at most ``top``), each with geometry, materials,
        performance and a ``muscle`` fragment for the simulator.
    binding : list of str
        When nothing fits: which requirement binds and by how much.
    n_candidates, n_feasible : int
    rejected_materials : dict
        ``{"fitting:aluminium": "electrically conductive ..."}`` for zone IV.
    requirements : Requirements
    model : str
    """

    feasible: bool
    designs: list[dict[str, Any]]
    binding: list[str]
    n_candidates: int
    n_feasible: int
    rejected_materials: dict[str, str]
    requirements: Requirements
    model: str
    passes: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"feasible": self.feasible, "model": self.model, "designs": self.designs,
                "binding": self.binding, "n_candidates": self.n_candidates,
                "n_feasible": self.n_feasible, "candidates_passing": self.passes,
                "rejected_materials": self.rejected_materials,
                "requirements": self.requirements.to_dict()}


# ---------------------------------------------------------------------------------------------
def _materials(role: str, choice: str | None, zone4: bool, rejected: dict[str, str]) -> list[Material]:
    cands = [get_material(role, choice)] if choice else list(catalogue()[role].values())
    out = []
    for m in cands:
        why = zone4_reasons(m) if zone4 else []
        if why:
            rejected[f"{role}:{m.key}"] = f"{m.name}: {', '.join(why)} ({m.mri_class})"
        else:
            out.append(m)
    return out


def _tension(model: str, p: float, l: np.ndarray, c: dict[str, np.ndarray]) -> np.ndarray:
    """Raw tension of every candidate at length(s) ``l`` (arrays broadcast)."""
    t = pressure_tension(p, l, c["L"], c["n"])
    if model == "klute-hannaford":
        t = t + mooney_rivlin_tube_energy_derivative(l, c["l0"], c["L"], c["n"], c["t0"], c["c10"], c["c01"])
    return t


def _root_length(model: str, p: float, target: float, c: dict[str, np.ndarray],
                 iters: int = 60) -> np.ndarray:
    """Shortest length where the tension still reaches ``target`` (bisection on every candidate).

    NaN where even the rest length cannot reach it.
    """
    hi = c["l0"].copy()
    lo = c["L"] / math.sqrt(3.0) * 0.999  # the ideal tension is <= 0 here; elastic terms lower it
    ok = _tension(model, p, hi, c) >= target
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        above = _tension(model, p, mid, c) >= target
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    return np.where(ok, hi, np.nan)


def candidate_model(d: dict[str, Any], model: str) -> StaticForceModel:
    """The :class:`StaticForceModel` of one design (for re-evaluation and plots)."""
    g = d["muscle"]
    kw = dict(thread_length_m=g["thread_length_m"], turns=g["turns"], rest_length_m=g["rest_length_m"])
    if model == "klute-hannaford":
        b = get_material("bladder", d["bladder"])
        kw.update(wall_thickness_m=d["wall_thickness_m"], c10_pa=b["c10_pa"], c01_pa=b["c01_pa"])
    return get_model(model, **kw)


def design(req: Requirements, model: str = "gaylord", space: SearchSpace | None = None,
           braid: str | None = None, bladder: str | None = None, fitting: str | None = None,
           top: int = 5, rank: str = "size") -> DesignResult:
    """Search the grid for designs that meet ``req``.

    Parameters
    ----------
    req : Requirements
    model : {"gaylord", "klute-hannaford"}
        Force model used to predict each candidate (the other models' corrections are
        identified on a built muscle and have no design meaning).
    space : SearchSpace, optional
    braid, bladder, fitting : str, optional
        Force one catalogue material; default: any allowed one (the first in catalogue order
        that meets the braid-strength requirement, for the braid).
    top : int
        Number of ranked designs returned.
    rank : {"size", "margin"}
        Smallest envelope diameter first, or largest force margin first.

    Returns
    -------
    DesignResult
    """
    if model not in DESIGN_MODELS:
        raise ConfigError("--model", model, f"one of {', '.join(DESIGN_MODELS)} for design (the "
                          "others' corrections are identified on a built muscle)")
    if rank not in ("size", "margin"):
        raise ConfigError("--rank", rank, "size or margin")
    space = space or SearchSpace()
    rejected: dict[str, str] = {}
    braids = _materials("braid", braid, req.mri_zone4, rejected)
    bladders = _materials("bladder", bladder, req.mri_zone4, rejected)
    fittings = _materials("fitting", fitting, req.mri_zone4, rejected)

    dcap = req.diameter_max_m if req.diameter_max_m else 0.06
    dgrid = np.asarray(space.diameter_m if space.diameter_m is not None
                       else np.arange(4e-3, max(dcap, 4e-3) + 1e-9, 0.5e-3), float)
    if space.rest_length_m is not None:
        lgrid = np.asarray(space.rest_length_m, float)
        lgrid = lgrid[lgrid <= req.length_max_m * (1 + 1e-12)]
    elif req.stroke_m is not None:
        lgrid = np.linspace(max(req.stroke_m / IDEAL_LIMIT, 0.2 * req.length_max_m), req.length_max_m, 15)
    else:
        lgrid = np.array([req.length_max_m])
    if lgrid.size == 0:
        raise ConfigError("rest lengths", list(space.rest_length_m or []), f"some <= length-max {req.length_max_m:g} m")
    tgrid = np.asarray(space.wall_thickness_m if model == "klute-hannaford" else [space.wall_thickness_m[1]], float)
    th = np.radians(np.asarray(space.braid_angle_deg, float))
    nb = max(len(bladders), 1)
    TH, D0, L0, T0, BI = (a.ravel() for a in np.meshgrid(th, dgrid, lgrid, tgrid, np.arange(nb), indexing="ij"))
    c: dict[str, np.ndarray] = {"l0": L0, "t0": T0}
    c["L"] = L0 / np.cos(TH)
    c["n"] = c["L"] * np.sin(TH) / (math.pi * D0)
    c10 = np.array([b["c10_pa"] for b in bladders] or [0.0])
    c01 = np.array([b["c01_pa"] for b in bladders] or [0.0])
    stretch_max = np.array([b["max_stretch"] for b in bladders] or [np.inf])
    c["c10"], c["c01"] = c10[BI], c01[BI]
    p = req.pressure_max_pa
    N = len(TH)

    # requirements, every candidate at once
    f_at = _tension(model, p, L0 * (1 - req.force_contraction), c)
    l_load = _root_length(model, p, req.stroke_load_n, c)
    stroke = np.where(np.isfinite(l_load), (L0 - l_load) / L0, 0.0)
    l_free = _root_length(model, p, 1e-9 * max(req.force_n, 1.0), c)
    l_free = np.where(np.isfinite(l_free), l_free, L0)
    d_env = np.sqrt(np.maximum(c["L"] ** 2 - l_free ** 2, 0)) / (math.pi * c["n"])
    t_rest = np.maximum(_tension(model, p, L0, c), 0)
    thread_t = (p * math.pi * D0 ** 2 / 4 + t_rest) / (BRAID_THREADS * np.cos(TH))
    stress = thread_t / (math.pi * THREAD_DIAMETER_M ** 2 / 4)
    sf_by_braid = np.array([[b["tensile_strength_pa"] for b in braids]]) / stress[:, None] if braids else np.zeros((N, 0))
    braid_ok_any = (sf_by_braid >= req.safety_factor).any(axis=1) if braids else np.zeros(N, bool)
    braid_idx = np.argmax(sf_by_braid >= req.safety_factor, axis=1) if braids else np.zeros(N, int)

    masks: dict[str, np.ndarray] = {
        "force": f_at >= req.force_n * (1 - 1e-9),
        "stroke": np.ones(N, bool),
        "diameter": np.ones(N, bool) if req.diameter_max_m is None else d_env <= req.diameter_max_m * (1 + 1e-12),
        "bladder stretch": d_env / D0 <= stretch_max[BI],
        "braid strength": braid_ok_any,
        "materials": np.full(N, bool(braids and bladders and fittings)),
    }
    if req.stroke is not None:
        masks["stroke"] &= stroke >= req.stroke * (1 - 1e-9)
    if req.stroke_m is not None:
        masks["stroke"] &= stroke * L0 >= req.stroke_m * (1 - 1e-9)
    if req.stroke is None and req.stroke_m is None:
        masks["stroke"] &= np.isfinite(l_load)
    feas = np.logical_and.reduce(list(masks.values()))
    passes = {k: int(v.sum()) for k, v in masks.items()}

    designs: list[dict[str, Any]] = []
    if feas.any():
        idx = np.flatnonzero(feas)
        margin = f_at[idx] / req.force_n - 1
        order = (np.lexsort((-margin, L0[idx], d_env[idx])) if rank == "size"
                 else np.lexsort((d_env[idx], -margin)))
        for i in idx[order][:top]:
            b = braids[int(braid_idx[i])]
            E, A = b["youngs_modulus_pa"], math.pi * THREAD_DIAMETER_M ** 2 / 4
            d = {
                "rest_length_m": float(L0[i]), "rest_braid_angle_deg": float(np.degrees(TH[i])),
                "rest_diameter_m": float(D0[i]), "envelope_diameter_m": float(d_env[i]),
                "wall_thickness_m": float(T0[i]),
                "bladder": bladders[int(BI[i])].key if bladders else None, "braid": b.key,
                "fitting": fittings[0].key,
                "force_at_contraction_n": float(f_at[i]), "force_margin": float(f_at[i] / req.force_n - 1),
                "stroke_under_load": float(stroke[i]), "stroke_under_load_m": float(stroke[i] * L0[i]),
                "free_contraction": float((L0[i] - l_free[i]) / L0[i]),
                "braid_safety_factor": float(sf_by_braid[i, int(braid_idx[i])]),
                "mri_classes": {"braid": b.mri_class, "bladder": bladders[int(BI[i])].mri_class,
                                "fitting": fittings[0].mri_class},
                "muscle": {"rest_length_m": float(L0[i]), "initial_length_m": float(L0[i]),
                           "thread_length_m": float(c["L"][i]),
                           "turns": float(c["n"][i]),
                           "braid_stiffness_n_per_m": float(BRAID_THREADS * E * A / c["L"][i])},
            }
            designs.append(d)
    empty = {r: lst for r, lst in (("braid", braids), ("bladder", bladders), ("fitting", fittings)) if not lst}
    mat_msgs = [f"materials: no allowed {r} material"
                + (" in MRI zone IV: " + "; ".join(v for k, v in rejected.items() if k.startswith(r + ":"))
                   if req.mri_zone4 else "") for r in empty]
    binding = [] if feas.any() else _binding(req, masks, stroke, f_at, d_env, L0, th, mat_msgs, passes)
    return DesignResult(bool(feas.any()), designs, binding, N, int(feas.sum()), rejected, req, model, passes)


def _binding(req: Requirements, masks: dict[str, np.ndarray], stroke: np.ndarray, f_at: np.ndarray,
             d_env: np.ndarray, L0: np.ndarray, th: np.ndarray, mat_msgs: list[str],
             passes: dict[str, int]) -> list[str]:
    """Explain why nothing fits."""
    msgs: list[str] = []
    theta_min = float(th.min())
    lim_grid = 1 - 1 / (math.sqrt(3) * math.cos(theta_min))
    if req.stroke is not None and req.stroke >= IDEAL_LIMIT:
        msgs.append(f"stroke: {100 * req.stroke:.1f} % exceeds the ideal McKibben limit "
                    f"{100 * IDEAL_LIMIT:.1f} % (1 - 1/sqrt(3)) for any braid angle")
    elif req.stroke is not None and req.stroke >= lim_grid:
        msgs.append(f"stroke: {100 * req.stroke:.1f} % exceeds the ideal limit {100 * lim_grid:.1f} % "
                    f"at the smallest braid angle searched ({math.degrees(theta_min):.0f} deg)")
    msgs.extend(mat_msgs)
    best = {
        "force": lambda m: f"force: the largest force at {100 * req.force_contraction:.0f} % contraction "
                           f"is {f_at[m].max():.1f} N < {req.force_n:.1f} N required",
        "stroke": lambda m: (f"stroke: the largest stroke under {req.stroke_load_n:.0f} N is "
                             f"{100 * stroke[m].max():.1f} % ({1000 * (stroke[m] * L0[m]).max():.1f} mm) < required "
                             + (f"{100 * req.stroke:.1f} %" if req.stroke is not None else "")
                             + (f" {1000 * req.stroke_m:.1f} mm" if req.stroke_m is not None else "")),
        "diameter": lambda m: f"diameter: the smallest envelope diameter is {1000 * d_env[m].min():.1f} mm "
                              f"> {1000 * (req.diameter_max_m or 0):.1f} mm allowed",
        "bladder stretch": lambda m: "bladder stretch: every candidate stretches the bladder beyond its material's max_stretch",
        "braid strength": lambda m: f"braid strength: no allowed braid material keeps the safety factor {req.safety_factor:g}",
        "materials": lambda m: "materials",
    }
    names = [k for k in masks if k != "materials"]
    if masks["materials"].any():
        # a requirement binds if dropping it alone would leave feasible designs
        for k in names:
            others = np.logical_and.reduce([masks[j] for j in masks if j != k])
            if others.any():
                msg = best[k](others)
                if not any(x.startswith(k + ":") for x in msgs):
                    msgs.append(msg + " (among designs meeting every other requirement)")
        if not msgs:
            for k in names:
                if passes[k] == 0:
                    msgs.append(best[k](np.ones_like(masks[k])) + " (no candidate at all)")
        if not msgs:
            pairs = [(a, b) for ia, a in enumerate(names) for b in names[ia + 1:]
                     if np.logical_and.reduce([masks[j] for j in masks if j not in (a, b)]).any()]
            msgs.append("no single requirement binds; dropping one of these pairs would leave designs: "
                        + ", ".join(f"{a} + {b}" for a, b in pairs[:6]))
            for a, b in pairs[:2]:
                rest = np.logical_and.reduce([masks[j] for j in masks if j not in (a, b)])
                msgs.append(best[a](rest) + f" (among designs meeting all but {a} and {b})")
                msgs.append(best[b](rest) + f" (among designs meeting all but {a} and {b})")
    return msgs


# ---------------------------------------------------------------------------------------------
def plot_chart(res: DesignResult, path: str | Path, which: int = 0, n_pressures: int = 4) -> Path:
    """Sizing chart of one design: tension against contraction at several pressures, with the
    required force point and the load/stroke requirement."""
    from matplotlib.figure import Figure

    if not res.designs:
        raise ConfigError("--plot", str(path), "a feasible design to plot (nothing fits)")
    d = res.designs[which]
    m = candidate_model(d, res.model)
    req = res.requirements
    l0 = d["rest_length_m"]
    eps = np.linspace(0, 0.45, 400)
    fig = Figure(figsize=(7.5, 5))
    ax = fig.subplots()
    for k in range(1, n_pressures + 1):
        p = req.pressure_max_pa * k / n_pressures
        ax.plot(100 * eps, m.force(p, l0 * (1 - eps)), label=f"{p / 1e5:.2g} bar")
    ax.plot([100 * req.force_contraction], [req.force_n], "k*", ms=12, label="required force")
    ax.axhline(req.stroke_load_n, color="grey", ls="--", lw=0.8, label=f"load {req.stroke_load_n:.0f} N")
    if req.stroke is not None:
        ax.axvline(100 * req.stroke, color="grey", ls=":", lw=0.8, label="required stroke")
    ax.set_xlim(0, 45)
    ax.set_ylim(0, None)
    ax.set_xlabel("contraction [% of rest length]")
    ax.set_ylabel("tension [N]")
    ax.set_title(f"{res.model}: l0 {1000 * l0:.0f} mm, D0 {1000 * d['rest_diameter_m']:.1f} mm, "
                 f"theta0 {d['rest_braid_angle_deg']:.0f} deg, {d['braid']}/{d['bladder']}")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path


def write_design_toml(res: DesignResult, path: str | Path, which: int = 0) -> Path:
    """Write the chosen design as TOML: ``[muscle]`` in the simulator's field names (the muscle
    starts at its rest length), ``[supply]`` at the design's maximum pressure and a ``[design]``
    table with materials and predicted performance. :func:`pamtune.load_params` reads it (the
    fields it does not set come from the default set)."""
    from ..io import write_toml

    if not res.designs:
        raise ConfigError("--out", str(path), "a feasible design to write (nothing fits)")
    d = res.designs[which]
    info = {k: v for k, v in d.items() if k not in ("muscle", "mri_classes")}
    info["model"] = res.model
    info["mri_zone4"] = res.requirements.mri_zone4
    return write_toml({"muscle": d["muscle"], "supply": {"gauge_pressure_pa": float(res.requirements.pressure_max_pa)},
                       "design": info}, path,
                      header="pamtune design: muscle geometry for the simulator ([muscle], [supply] at the "
                             "design's maximum pressure; every other field from thesis-table1) and the design record")
