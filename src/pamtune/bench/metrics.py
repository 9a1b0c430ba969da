"""Metrics of a recorded bench trajectory, in the simulator's metric dict.

:func:`trajectory_metrics` turns a trajectory recorded by the bench server (``t``, ``setpoint``,
``y`` sampled at the controller's ticks) into the same fields the simulator reports
(:data:`pamtune.sim.kernel.OUT_FIELDS` plus ``setpoint``, ``t_s``, ``overshoot_pct``,
``rise_time``, ``direct``), so ``pamtune.objectives.OBJECTIVES[name](metrics)`` gives the cost
of a bench trial with the same code as in simulation.

Differences from the simulator, by necessity:

* the bench only knows the *measured* output at the controller's ticks (30 Hz, with the camera's
  dead time and noise), so the integrals are rectangle sums of the measured error held between
  ticks (the simulator integrates the true output at every physics step);
* ``y0`` is the first measured sample and the step time is the last change of the set-point
  profile;
* a trial that did not finish (``aborted:<reason>`` or ``fault``) has status
  :data:`STATUS_ABORTED` / :data:`STATUS_FAULT` and infinite integrals, so every built-in
  objective rates it worst.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from ..sim.kernel import OUT_FIELDS

#: Status codes beyond the simulator's (0-4): the trial was aborted / the bench faulted.
STATUS_ABORTED = 5
STATUS_FAULT = 6


def status_code(status: str) -> int:
    """Numeric status of a bench status string (0 ok, 5 aborted, 6 fault)."""
    if status == "ok":
        return 0
    return STATUS_ABORTED if status.startswith("aborted") else STATUS_FAULT


def trajectory_metrics(traj: Mapping[str, Sequence[float]], status: str = "ok",
                       duration_s: float | None = None, settling_band: float = 0.02) -> dict[str, float]:
    """The simulator's metric dict for one recorded bench trajectory.

    Parameters
    ----------
    traj : mapping
        ``t`` [s from the experiment start], ``setpoint`` and ``y`` (measured) at each tick;
        optional ``pressure_pa``.
    status : str
        The trial status (``"ok"``, ``"aborted:<reason>"``, ``"fault"``).
    duration_s : float, optional
        Experiment duration (the last sample is held until then); default: the last time stamp.
    settling_band : float
        Settling band as a fraction of the step (the simulator's 2 %).

    Returns
    -------
    dict
        Floats keyed as :data:`pamtune.sim.kernel.OUT_FIELDS` plus ``setpoint``, ``t_s``,
        ``overshoot_pct``, ``rise_time`` and ``direct``.
    """
    from ..objectives import OBJECTIVES

    t = np.asarray(traj.get("t", []), dtype=float)
    y = np.asarray(traj.get("y", []), dtype=float)
    sp = np.asarray(traj.get("setpoint", []), dtype=float)
    code = status_code(status)
    nan = math.nan
    if t.size == 0 or not (t.size == y.size == sp.size):
        m = {k: nan for k in OUT_FIELDS}
        m.update(iae=math.inf, itae=math.inf, ise=math.inf, status=float(code if code else STATUS_FAULT),
                 setpoint=nan, t_s=float(duration_s or 0.0), overshoot_pct=nan, rise_time=nan,
                 overshoot=0.0, y0=nan, final_y=nan)
        m["direct"] = math.inf
        return m
    t_end = float(duration_s) if duration_s is not None else float(t[-1])
    edges = np.append(t[1:], max(t_end, float(t[-1])))
    dts = np.clip(edges - t, 0.0, None)
    y0 = float(y[0])
    sp_final = float(sp[-1])
    changes = np.flatnonzero(np.diff(sp) != 0)
    t_step = float(t[changes[-1] + 1]) if changes.size else 0.0
    err = sp - y
    iae = float(np.sum(np.abs(err) * dts))
    itae = float(np.sum(edges * np.abs(err) * dts))
    ise = float(np.sum(err * err * dts))
    step = abs(sp_final - y0) or 1.0
    direction = 1.0 if sp_final >= y0 else -1.0
    after = t >= t_step
    tr = t - t_step
    prog = direction * (y - y0) / step

    def first(mask: np.ndarray) -> float:
        idx = np.flatnonzero(mask & after)
        return float(tr[idx[0]]) if idx.size else nan

    over = direction * (y - sp_final)
    os_ = float(np.max(np.where(after, over, -np.inf))) if after.any() else 0.0
    crossed = np.flatnonzero(after & (over > 0))
    outside = np.flatnonzero(after & (np.abs(y - sp_final) > settling_band * step))
    dy = np.where(after, direction * y, -np.inf)
    ipk = int(np.argmax(dy)) if after.any() else 0
    p = traj.get("pressure_pa")
    pmax = nan
    if p is not None:
        pa = np.asarray([nan if v is None else v for v in p], dtype=float)
        if pa.size and np.isfinite(pa).any():
            pmax = float(np.nanmax(pa))
    bad = code != 0
    m: dict[str, float] = {
        "iae": math.inf if bad else iae, "itae": math.inf if bad else itae, "ise": math.inf if bad else ise,
        "t98": first(prog >= 0.98), "overshoot": max(os_, 0.0),
        "t_last_over": float(tr[crossed[-1]]) if crossed.size else nan,
        "final_y": float(y[-1]), "peak_y": float(y[ipk]), "t_peak": float(tr[ipk]),
        "t10": first(prog >= 0.1), "t90": first(prog >= 0.9),
        "t_settle": float(tr[outside[-1]]) if outside.size else 0.0,
        "t_end": float(t[-1]), "status": float(code), "y0": y0, "max_pressure_pa": pmax,
    }
    m["setpoint"] = sp_final
    m["t_s"] = t_end
    m["overshoot_pct"] = 100.0 * m["overshoot"] / step
    m["rise_time"] = m["t90"] - m["t10"]
    m["direct"] = float(OBJECTIVES["direct"]({**m, "iae": m["iae"]}))
    return m


def metrics_batch(results: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """Metric arrays of several trial results (``{"trajectory", "status", "request"}`` dicts)."""
    rows = [trajectory_metrics(r.get("trajectory") or {}, r.get("status", "fault"),
                               (r.get("request") or {}).get("duration_s")) for r in results]
    keys = list(rows[0]) if rows else list(OUT_FIELDS)
    out = {k: np.array([row[k] for row in rows], dtype=float) for k in keys}
    if "status" in out:
        out["status"] = out["status"].astype(int)
    return out


__all__ = ["trajectory_metrics", "metrics_batch", "status_code", "STATUS_ABORTED", "STATUS_FAULT"]
