"""Fitting a rig's unknowns to a recording, and validating a fitted rig on another one.

:func:`fit_rig` replays the recording's inputs through the rig (:func:`pamtune.rigs.simulate.replay`)
and minimises the sum over output signals of ``nrmse^2`` (each signal's residuals divided by its
measured range, so that millimetres and bar weigh alike) with bounded least squares
(``scipy.optimize.least_squares``, TRF) from the rig's start values and ``n_starts - 1`` Latin-hypercube
starts. Parameters are searched on ``[0, 1]`` maps of their bounds (logarithmic for positive bounds).

Uncertainty: at the optimum the residuals of each signal are divided by that signal's residual RMS
(its noise level as the fit sees it, misfit included) and the covariance is the Jacobian sandwich
``A^-1 S A^-1`` with ``A = J^T J`` and ``S`` the Newey-West (Bartlett) estimate of ``cov(J^T r)``:
residuals of a replay are correlated from sample to sample, and the textbook ``(J^T J)^-1`` would be
too optimistic. ``stderr`` is the square root of its diagonal, ``correlations`` its normalised form.

Verdicts, per parameter: ``identified``; ``poorly identified`` (standard error above 25 % of the
value, or of 1 % of the bound range for values near zero); ``not identifiable from this recording``
(above 100 %, or no effect on the residuals); ``at bound``; and pairs correlated above 0.95. The
smallest singular direction of the scaled Jacobian names the least determined combination.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..errors import ConfigError
from .recording import Recording
from .rig import DEFAULTS, Rig
from .simulate import replay

UNITS_SI = {"position": "m", "pressure": "Pa"}
BAR = 1e5


def _is_log(lo: float, hi: float) -> bool:
    return lo > 0.0 and hi / lo > 10.0


def _to_theta(z: np.ndarray, bounds: Sequence[tuple[float, float]]) -> np.ndarray:
    out = np.empty(len(z))
    for i, ((lo, hi), zi) in enumerate(zip(bounds, z)):
        out[i] = lo * (hi / lo) ** zi if _is_log(lo, hi) else lo + (hi - lo) * zi
    return out


def _to_z(theta: Sequence[float], bounds: Sequence[tuple[float, float]]) -> np.ndarray:
    out = np.empty(len(theta))
    for i, ((lo, hi), t) in enumerate(zip(bounds, theta)):
        out[i] = math.log(t / lo) / math.log(hi / lo) if _is_log(lo, hi) else (t - lo) / (hi - lo)
    return np.clip(out, 0.0, 1.0)


def _dtheta_dz(theta: np.ndarray, bounds: Sequence[tuple[float, float]]) -> np.ndarray:
    return np.array([t * math.log(hi / lo) if _is_log(lo, hi) else hi - lo for t, (lo, hi) in zip(theta, bounds)])


def _outputs(rig: Rig, rec: Recording) -> list[str]:
    outs = [o for o in rig.outputs if o in rec.signals]
    if not outs:
        raise ConfigError("plant.outputs", rig.outputs, f"signals the recording has ({', '.join(rec.signals)})")
    return outs


class _Problem:
    def __init__(self, rig: Rig, rec: Recording, mask: np.ndarray, names: list[str]):
        self.rig, self.rec, self.mask, self.names = rig, rec, mask, names
        self.bounds = [rig.unknowns[n] for n in names]
        self.outputs = _outputs(rig, rec)
        self.meas = {o: rec.signals[o][mask] for o in self.outputs}
        self.range = {o: max(float(np.ptp(v)), 1e-12) for o, v in self.meas.items()}
        self.n_calls = 0

    def predict(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        r = self.rig.with_values(dict(zip(self.names, theta)))
        self.n_calls += 1
        return replay(r, self.rec, self.mask).signals

    def residuals(self, z: np.ndarray) -> np.ndarray:
        theta = _to_theta(z, self.bounds)
        try:
            pred = self.predict(theta)
        except (ValueError, ZeroDivisionError, FloatingPointError):
            return np.full(sum(len(v) for v in self.meas.values()), 10.0)
        parts = []
        for o in self.outputs:
            e = (pred[o] - self.meas[o]) / self.range[o] / math.sqrt(len(self.meas[o]))
            parts.append(np.where(np.isfinite(e), e, 10.0))
        return np.concatenate(parts)


@dataclass
class RigFit:
    """Result of :func:`fit_rig`."""

    rig: Rig
    recording: str
    part: str
    estimates: dict[str, float]
    initial: dict[str, float]
    stderr: dict[str, float]
    stderr_iid: dict[str, float]
    correlations: dict[str, dict[str, float]]
    verdicts: dict[str, str]
    weakest_combination: dict[str, float]
    condition_number: float
    signals: dict[str, dict[str, float]]
    n_residuals: int
    n_simulations: int
    wall_s: float
    notes: list[str] = field(default_factory=list)
    earlier: dict[str, Any] = field(default_factory=dict)

    @property
    def identifiable(self) -> bool:
        """Whether every estimated parameter is identified."""
        return all(v == "identified" for v in self.verdicts.values())

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        units = {k: _unit(k) for k in self.estimates}
        return {
            "rig": self.rig.name, "recording": self.recording, "part": self.part,
            "estimates": self.estimates, "units": units, "stderr": self.stderr, "stderr_iid": self.stderr_iid,
            "initial": self.initial, "correlations": self.correlations, "verdicts": self.verdicts,
            "identifiable": self.identifiable, "weakest_combination": self.weakest_combination,
            "condition_number": self.condition_number, "signals": self.signals,
            "n_residuals": self.n_residuals, "n_simulations": self.n_simulations, "wall_s": self.wall_s,
            "notes": self.notes,
            "known": {k: self.rig.get(k) for k in _known_names(self.rig)},
            "problems": self.fitted_table()["problems"], "trusted": self.fitted_table()["trusted"],
        }

    def problems(self, max_nrmse: float = 0.10) -> list[str]:
        """Why this fit cannot be trusted (empty: nothing found): unknowns that this recording does
        not identify, and fitted signals with an nrmse above ``max_nrmse`` (the model does not
        explain the recording)."""
        out = []
        for k, v in self.estimates.items():
            verdict = self.verdicts[k]
            if "not identifiable" in verdict:
                why = " (no effect on it: kept at its start value)" if "no effect" in verdict else ""
                out.append(f"{k} is not identifiable from this recording{why}: {v:.6g} +- {self.stderr[k]:.3g}")
        for sig, e in self.signals.items():
            if not e["nrmse"] <= max_nrmse:
                out.append(f"the model does not explain the recording: {sig} nrmse {100 * e['nrmse']:.1f} % "
                           f"(> {100 * max_nrmse:.0f} %)")
        return out

    def fitted_table(self) -> dict[str, Any]:
        """The ``[fitted]`` table of the fitted rig (also set as ``self.rig.fitted``).

        A fit that started from a fitted rig (``--config FITTED.toml``, e.g. rig B's exhaust on the
        vent after its fill valve on the fill) keeps what the earlier fit said about the parameters
        it did not re-estimate: their standard errors, correlations among them (none with this
        fit's: a block-diagonal covariance) and verdicts, and the earlier problems, prefixed with
        the part they came from; ``trusted`` covers both. ``stages`` lists each fit's recording,
        part and parameters.
        """
        prev = self.earlier or {}
        keep = [k for k in prev.get("estimates", {}) if k not in self.estimates]
        own = self.problems()
        old = [p for p in (prev.get("problems") or []) if not any(p.startswith(k + " ") for k in self.estimates)]
        tag = f"earlier fit ({prev.get('part', '?')})"
        old = [p if p.startswith("earlier fit") else f"{tag}: {p}" for p in old]
        stage = {"recording": self.recording, "part": self.part, "names": list(self.estimates)}
        pick = (lambda key: {k: prev.get(key, {})[k] for k in keep if k in prev.get(key, {})})
        corr_prev = {k: {kk: vv for kk, vv in (prev.get("correlations", {}).get(k) or {}).items() if kk in keep}
                     for k in keep}
        return {"recording": self.recording, "part": self.part,
                "estimates": {**pick("estimates"), **self.estimates},
                "stderr": {**pick("stderr"), **self.stderr}, "verdicts": {**pick("verdicts"), **self.verdicts},
                "signals": {k: {kk: vv for kk, vv in v.items() if isinstance(vv, (int, float, str))}
                            for k, v in self.signals.items()},
                "correlations": {**corr_prev, **{k: v for k, v in self.correlations.items()}}, "notes": self.notes,
                "trusted": not (own or old), "problems": own + old,
                "stages": [*(prev.get("stages") or ([{"recording": prev.get("recording"), "part": prev.get("part"),
                                                        "names": keep}] if keep else [])), stage]}

    def write_toml(self, path: str) -> str:
        """Write the fitted rig (estimates in place, a ``[fitted]`` table)."""
        text = self.rig.to_toml(self.fitted_table())
        with open(path, "w") as fh:
            fh.write(text)
        return str(path)


def _unit(k: str) -> str:
    if k in DEFAULTS:
        return DEFAULTS[k][1]
    from ..models.force_models import model_class

    for m in ("elastic", "gaylord", "klute-hannaford"):
        try:
            return model_class(m).param_spec(k.split(".", 1)[1]).unit
        except Exception:  # noqa: BLE001 - not that model's parameter
            continue
    return ""


def _known_names(rig: Rig) -> list[str]:
    out = []
    for k in rig.parameter_names():
        if k in rig.unknowns:
            continue
        try:
            v = rig.get(k)
        except ConfigError:
            continue
        if isinstance(v, float) and math.isnan(v):
            continue
        sec = k.split(".", 1)[0]
        if sec == "hysteresis" and rig.hysteresis == "none":
            continue
        if sec == "regulator" and rig.drive != "regulator":
            continue
        if sec == "valves" and rig.drive != "valves":
            continue
        out.append(k)
    return out


def signal_errors(pred: dict[str, np.ndarray], meas: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Per signal: ``rmse``, ``nrmse`` (RMSE / measured range), ``max_abs``, ``unit``, ``n``."""
    out = {}
    for o, m in meas.items():
        e = pred[o] - m
        rmse = float(np.sqrt(np.mean(e * e)))
        out[o] = {"rmse": rmse, "nrmse": rmse / max(float(np.ptp(m)), 1e-300), "max_abs": float(np.max(np.abs(e))),
                  "unit": UNITS_SI[o], "n": int(len(m))}
    return out


def _newey_west(Jw: np.ndarray, rw: np.ndarray, groups: list[slice]) -> np.ndarray:
    p = Jw.shape[1]
    S = np.zeros((p, p))
    for g in groups:
        G = Jw[g] * rw[g, None]
        n = len(G)
        lag = int(math.floor(4.0 * (n / 100.0) ** (2.0 / 9.0)))
        S += G.T @ G
        for l in range(1, min(lag, n - 1) + 1):
            w = 1.0 - l / (lag + 1.0)
            C = G[l:].T @ G[:-l]
            S += w * (C + C.T)
    return S


def fit_rig(rig: Rig, rec: Recording, part: str | None = None, names: Sequence[str] | None = None,
            n_starts: int = 4, seed: int = 0, progress=None) -> RigFit:
    """Estimate ``names`` (default: the rig's ``[unknowns]``) on the rows ``part`` of ``rec``.

    Parameters
    ----------
    rig : Rig
    rec : Recording
    part : str, optional
        Rows to fit (:meth:`Recording.select`), e.g. ``"cycle:1"`` or ``"phase:fill"``.
    names : sequence of str, optional
        Parameters to estimate (each must be in ``[unknowns]``, which gives its bounds).
    n_starts : int
        Least-squares starts: the rig's values plus ``n_starts - 1`` Latin-hypercube points.
    seed : int
        Seed of the starts.
    """
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    names = list(rig.unknowns) if names is None else list(names)
    for n_ in names:
        if n_ not in rig.unknowns:
            raise ConfigError("--fit", n_, f"parameters listed in the rig's [unknowns]: {', '.join(rig.unknowns)}")
    if not names:
        raise ConfigError("unknowns", {}, "at least one parameter to estimate")
    if n_starts < 1:
        raise ConfigError("--starts", n_starts, "an integer >= 1")
    mask = rec.select(part)
    prob = _Problem(rig, rec, mask, names)
    z0 = _to_z([rig.get(n_) for n_ in names], prob.bounds)
    rng = np.random.default_rng(seed)
    starts = [z0]
    k = n_starts - 1
    if k > 0:
        lhs = (rng.permuted(np.tile(np.arange(k), (len(names), 1)), axis=1).T + rng.random((k, len(names)))) / k
        starts += list(lhs)
    best = None
    for i, z in enumerate(starts):
        res = least_squares(prob.residuals, z, bounds=(0.0, 1.0), x_scale=1.0, diff_step=1e-4,
                            xtol=1e-10, ftol=1e-10, max_nfev=200 * len(names))
        if progress:
            progress(f"start {i + 1}/{len(starts)}: cost {res.cost:.4g}")
        if best is None or res.cost < best.cost:
            best = res
    z = best.x
    theta = _to_theta(z, prob.bounds)
    fitted = rig.with_values(dict(zip(names, theta)))
    pred = replay(fitted, rec, mask).signals
    meas = prob.meas
    errs = signal_errors(pred, meas)
    # Jacobian in natural units of the unweighted SI residuals (central differences in z)
    h = 1e-4
    cols = []
    base = np.concatenate([pred[o] for o in prob.outputs])
    for j in range(len(names)):
        zp, zm = z.copy(), z.copy()
        zp[j] = min(z[j] + h, 1.0)
        zm[j] = max(z[j] - h, 0.0)
        fp = prob.predict(_to_theta(zp, prob.bounds))
        fm = prob.predict(_to_theta(zm, prob.bounds))
        dz = zp[j] - zm[j]
        dtheta = _to_theta(zp, prob.bounds)[j] - _to_theta(zm, prob.bounds)[j]
        cols.append(np.concatenate([(fp[o] - fm[o]) for o in prob.outputs]) / (dtheta if dtheta != 0 else dz))
    J = np.stack(cols, axis=1)
    e = base - np.concatenate([meas[o] for o in prob.outputs])
    N, p = J.shape
    groups, sig_rows, start = [], [], 0
    for o in prob.outputs:
        n_o = len(meas[o])
        groups.append(slice(start, start + n_o))
        s_o = math.sqrt(float(np.sum(e[start:start + n_o] ** 2)) / max(n_o - p * n_o / N, 1.0))
        sig_rows.append(np.full(n_o, max(s_o, 1e-300)))
        start += n_o
    sw = np.concatenate(sig_rows)
    Jw = J / sw[:, None]
    rw = e / sw
    cn = np.linalg.norm(Jw, axis=0)
    cn = np.where(cn > 0, cn, 1.0)
    Jn = Jw / cn[None, :]          # unit columns: the inverse is well scaled whatever the units
    Ainv_n = np.linalg.pinv(Jn.T @ Jn, rcond=1e-12)
    Ainv = Ainv_n / np.outer(cn, cn)
    S_n = _newey_west(Jn, rw, groups)
    cov = (Ainv_n @ S_n @ Ainv_n) / np.outer(cn, cn)
    # effect of each parameter across its bound range (unit-free): none at all -> unbounded error
    eff = np.linalg.norm(Jw, axis=0) * np.array([hi - lo for lo, hi in prob.bounds])
    dead = eff <= 1e-9 * max(float(eff.max()), 1e-300)
    se = np.where(dead, math.inf, np.sqrt(np.maximum(np.diag(cov), 0.0)))       # no effect: unbounded
    se_iid = np.where(dead, math.inf, np.sqrt(np.maximum(np.diag(Ainv), 0.0)))
    d = np.where((se > 0) & np.isfinite(se), se, 1.0)
    corr = np.where(np.outer(dead, dead) | dead[:, None] | dead[None, :], 0.0, cov / np.outer(d, d))
    # scaled Jacobian: columns per unit of each parameter's bound range
    scale = np.array([hi - lo for lo, hi in prob.bounds])
    Js = Jw * scale[None, :]
    norms = np.linalg.norm(Js, axis=0)
    U, sv, Vt = np.linalg.svd(Js / np.where(norms > 0, norms, 1.0), full_matrices=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    weakest = {n_: float(v) for n_, v in zip(names, Vt[-1])}
    verdicts = {}
    for j, n_ in enumerate(names):
        lo, hi = prob.bounds[j]
        ref = abs(theta[j]) if _is_log(lo, hi) else max(abs(theta[j]), 0.01 * (hi - lo))
        rel = se[j] / ref if ref > 0 else math.inf
        if dead[j]:
            v = "not identifiable from this recording (no effect on it): kept at its start value"
        elif norms[j] < 1e-9 * max(norms.max(), 1e-300) or not math.isfinite(rel) or rel > 1.0:
            v = "not identifiable from this recording"
        elif rel > 0.25:
            v = f"poorly identified (+/- {100 * rel:.0f} %)"
        else:
            v = "identified"
        if z[j] < 1e-4 or z[j] > 1 - 1e-4:
            v = f"at bound ({'lower' if z[j] < 0.5 else 'upper'}); " + v
        partners = [f"{names[k]} (r = {corr[j, k]:+.3f})" for k in range(len(names))
                    if k != j and abs(corr[j, k]) > 0.95]
        if partners:
            v += "; correlated with " + ", ".join(partners)
        verdicts[n_] = v
    if dead.any():   # no effect: whatever the search left there means nothing; keep the prior value
        theta = np.where(dead, [rig.get(n_) for n_ in names], theta)
        fitted = rig.with_values(dict(zip(names, theta)))
    notes = list(rec.notes)
    if cond > 1e6:
        top = sorted(weakest.items(), key=lambda kv: -abs(kv[1]))[:3]
        notes.append("the Jacobian is nearly rank deficient (condition %.3g): the combination %s is not determined"
                     % (cond, " ".join(f"{v:+.2f}*{k}" for k, v in top)))
    res = RigFit(
        rig=fitted, recording=rec.path, part=part or "all",
        estimates={n_: float(v) for n_, v in zip(names, theta)},
        initial={n_: float(rig.get(n_)) for n_ in names},
        stderr={n_: float(v) for n_, v in zip(names, se)},
        stderr_iid={n_: float(v) for n_, v in zip(names, se_iid)},
        correlations={a: {b: float(corr[i, j]) for j, b in enumerate(names) if j != i} for i, a in enumerate(names)},
        verdicts=verdicts, weakest_combination=weakest, condition_number=cond, signals=errs,
        n_residuals=int(N), n_simulations=prob.n_calls, wall_s=time.perf_counter() - t0, notes=notes,
        earlier=dict(rig.fitted or {}))
    res.rig.fitted = res.fitted_table()
    return res


# ---------------------------------------------------------------------------------------------
def _crossing(t: np.ndarray, y: np.ndarray, level: float, rising: bool) -> float:
    ok = y >= level if rising else y <= level
    k = np.nonzero(ok)[0]
    if not len(k):
        return math.nan
    k = int(k[0])
    if k == 0:
        return float(t[0])
    y0, y1 = y[k - 1], y[k]
    f = (level - y0) / (y1 - y0) if y1 != y0 else 0.0
    return float(t[k - 1] + f * (t[k] - t[k - 1]))


def transient_figures(t: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """Figures of one transient (a phase): initial and final values, the 10-90 % time of the change
    from the first to the last sample, and the initial rate: the mean slope between the 10 % and
    30 % crossings (robust to a dead time at the start)."""
    y0, y1 = float(y[0]), float(y[-1])
    dy = y1 - y0
    rising = dy >= 0
    t10 = _crossing(t, y, y0 + 0.1 * dy, rising)
    t30 = _crossing(t, y, y0 + 0.3 * dy, rising)
    t90 = _crossing(t, y, y0 + 0.9 * dy, rising)
    rate = (0.2 * dy) / (t30 - t10) if t30 > t10 else math.nan
    return {"initial": y0, "final": y1, "t10_s": t10 - float(t[0]), "t90_s": t90 - float(t[0]),
            "rise_10_90_s": t90 - t10, "initial_rate_per_s": rate}


def loop_widths(p: np.ndarray, s: np.ndarray, levels_pa: Sequence[float] = (2e5, 3e5, 4e5)) -> dict[str, float]:
    """Hysteresis loop width (descending minus ascending stroke) at given pressures for one
    up/down staircase cycle: the branches split at the pressure maximum; NaN outside a branch."""
    k = int(np.argmax(p))
    up_p, up_s = p[:k + 1], s[:k + 1]
    dn_p, dn_s = p[k:][::-1], s[k:][::-1]
    out = {}
    for lv in levels_pa:
        def at(pp, ss):
            if not (pp.min() <= lv <= pp.max()):
                return math.nan
            o = np.argsort(pp, kind="stable")
            return float(np.interp(lv, pp[o], ss[o]))
        out[f"{lv / BAR:g}bar"] = at(dn_p, dn_s) - at(up_p, up_s)
    return out


def figures(rig: Rig, rec: Recording, mask: np.ndarray, pred: dict[str, np.ndarray]) -> dict[str, Any]:
    """Staircase loops (per cycle, at 2/3/4 bar) or transient figures (per phase) of ``pred``
    against the measurement on the rows ``mask``."""
    idx = np.nonzero(mask)[0]
    out: dict[str, Any] = {}
    if rec.kind == "staircase" and "position" in pred and "pressure" in rec.signals:
        loops = {}
        branches = {}
        for c in sorted(set(rec.cycle[idx])):
            sel = rec.cycle[idx] == c
            p = rec.signals["pressure"][idx][sel]
            sm = rec.signals["position"][idx][sel]
            sp = pred["position"][sel]
            wm, wp = loop_widths(p, sm), loop_widths(p, sp)
            loops[f"cycle {c}"] = {k: {"measured_m": wm[k], "predicted_m": wp[k], "error_m": wp[k] - wm[k]} for k in wm}
            k = int(np.argmax(p))
            br = {}
            for name, sl in (("up", slice(0, k + 1)), ("down", slice(k, None))):
                e = sp[sl] - sm[sl]
                rmse = float(np.sqrt(np.mean(e * e)))
                br[name] = {"rmse": rmse, "nrmse": rmse / max(float(np.ptp(sm)), 1e-300), "unit": "m"}
            branches[f"cycle {c}"] = br
        out["loops"] = loops
        out["branches"] = branches
    elif rec.kind == "transient":
        ph = rec.phases()[idx]
        t = rec.signals["time"][idx]
        tr = {}
        for name in dict.fromkeys(ph):
            sel = ph == name
            if sel.sum() < 4:
                continue
            d = {}
            for o in pred:
                if o in rec.signals:
                    d[o] = {"measured": transient_figures(t[sel], rec.signals[o][idx][sel]),
                            "predicted": transient_figures(t[sel], pred[o][sel]), "unit": UNITS_SI[o]}
            tr[name] = d
        out["transients"] = tr
    return out


def prediction_uncertainty(rig: Rig, rec: Recording, mask: np.ndarray, pred: dict[str, np.ndarray],
                           exclude: Sequence[str] = ()) -> tuple[dict[str, float], dict[str, Any]]:
    """How sure a fitted rig is of its prediction on the rows ``mask``.

    The fit's covariance (its ``[fitted]`` standard errors and correlations) is propagated linearly
    through the replay (central differences): per signal, the RMS over the rows of the prediction's
    standard deviation. Parameters the fit could not identify at all (infinite standard error) are
    not averaged in: each is reported with the RMS change of the prediction when it is off by a factor
    of 2 (log-bounded) or by a quarter of its bound range, so that what the fitted recording could
    not tell, and what it matters for, is said rather than hidden.
    """
    f = rig.fitted or {}
    se = {k: float(v) for k, v in f.get("stderr", {}).items() if k in rig.unknowns and k not in exclude}
    corr = f.get("correlations", {})
    names = [k for k in se if math.isfinite(se[k])]
    inf_names = [k for k in se if not math.isfinite(se[k])]
    outs = list(pred)
    base = np.concatenate([pred[o] for o in outs])
    sizes = [len(pred[o]) for o in outs]

    def run(ch):
        p = replay(rig.with_values(ch), rec, mask).signals
        return np.concatenate([p[o] for o in outs])

    cols = []
    for k in names:
        v = rig.get(k)
        lo, hi = rig.unknowns[k]
        h = max(1e-3 * abs(v), 1e-6 * (hi - lo)) if v != 0 else 1e-6 * (hi - lo)
        cols.append((run({k: v + h}) - run({k: v - h})) / (2 * h))
    band = np.zeros_like(base)
    if cols:
        J = np.stack(cols, axis=1)
        C = np.array([[se[a] * se[b] * (1.0 if a == b else float(corr.get(a, {}).get(b, 0.0))) for b in names]
                      for a in names])
        band = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", J, C, J), 0.0))
    unc, start = {}, 0
    for o, n in zip(outs, sizes):
        unc[o] = float(np.sqrt(np.mean(band[start:start + n] ** 2)))
        start += n
    unknown = {}
    for k in inf_names:
        v = rig.get(k)
        lo, hi = rig.unknowns[k]
        alt = [v * 2.0, v / 2.0] if _is_log(lo, hi) or (lo >= 0 and v > 0) else [v + 0.25 * (hi - lo), v - 0.25 * (hi - lo)]
        eff, start = {}, 0
        changes = [run({k: a}) - base for a in alt]
        for o, n in zip(outs, sizes):
            eff[o] = float(max(np.sqrt(np.mean(c[start:start + n] ** 2)) for c in changes))
            start += n
        unknown[k] = {"value": v, "rms_change_if_off": eff,
                      "off_by": "a factor of 2" if len(alt) and alt[0] == v * 2.0 else "a quarter of its bounds",
                      "verdict": f.get("verdicts", {}).get(k, "")}
    return unc, unknown


def validate_rig(rig: Rig, rec: Recording, part: str | None = None, reestimate: bool = True,
                 seed: int = 0) -> dict[str, Any]:
    """Replay ``rec`` (rows ``part``) through a fitted rig and score it.

    The rig's ``per_recording`` parameters (at most two) are re-estimated on this recording first
    when ``reestimate`` is true; everything else stays as fitted.
    """
    mask = rec.select(part)
    re = {}
    r = rig
    if reestimate and rig.per_recording:
        f = fit_rig(rig, rec, part, names=rig.per_recording, n_starts=1, seed=seed)
        r = f.rig
        r.fitted = rig.fitted          # the rig's own fit (its covariance), not this re-estimation's
        re = {k: {"value": f.estimates[k], "stderr": f.stderr[k], "fitted_value": rig.get(k),
                  "verdict": f.verdicts[k], "unit": _unit(k)} for k in rig.per_recording}
    pred = replay(r, rec, mask).signals
    meas = {o: rec.signals[o][mask] for o in _outputs(r, rec)}
    out: dict[str, Any] = {"rig": rig.name, "recording": rec.path, "part": part or "all",
                           "signals": signal_errors(pred, meas), "reestimated": re,
                           "fixed": [k for k in rig.unknowns if k not in re], "notes": list(rec.notes)}
    unc, unknown = prediction_uncertainty(r, rec, mask, pred, exclude=list(re))
    for o, v in unc.items():
        out["signals"][o]["prediction_std_rms"] = v
    out["not_known_from_fit"] = unknown
    out.update(figures(r, rec, mask, pred))
    out["_pred"] = pred
    out["_mask"] = mask
    return out


def plot_replay(path: str, rig: Rig, rec: Recording, mask: np.ndarray, pred: dict[str, np.ndarray], title: str) -> str:
    """Measured against predicted: stroke against pressure (staircases) or signals against time."""
    import matplotlib.pyplot as plt

    outs = list(pred)
    fig, axes = plt.subplots(1, len(outs), figsize=(5.5 * len(outs), 4.2), squeeze=False)
    idx = np.nonzero(mask)[0]
    for ax, o in zip(axes[0], outs):
        m = rec.signals[o][idx]
        if rec.kind == "staircase":
            x = rec.signals["pressure"][idx] / BAR if o == "position" else rec.signals["command"][idx]
            xl = "measured pressure [bar]" if o == "position" else "command [V]"
        else:
            x, xl = rec.signals["time"][idx], "time [s]"
        f = 1e3 if o == "position" else 1 / BAR
        ax.plot(x, m * f, ".", ms=3, label="measured")
        ax.plot(x, pred[o] * f, "-", lw=1, label="predicted")
        ax.set_xlabel(xl)
        ax.set_ylabel("contraction [mm]" if o == "position" else "pressure [bar gauge]")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
