"""Objectives (thesis 6.8.1.1) and step-response metrics.

Every objective maps the simulator's per-instance metrics (arrays, see
:data:`pamtune.sim.kernel.OUT_FIELDS`) to one cost per instance, lower is better:

``iae``, ``itae``, ``ise``
    Integral criteria accumulated online during the simulation (eq. 6.19, 6.20; ISE = integral of
    e^2). They only grow, so the simulator may stop an instance early once its value exceeds a
    cap (``cap_metric``) without changing which instance is better.
``direct``
    The direct penalisation of eq. 6.15-6.18 exactly as printed (the factors 350 and 600 and the
    time units mixed with position units are the thesis's), see :func:`direct_penalty`.
``rise_time``, ``settling_time``, ``overshoot``, ``steady_state_error``
    Step-response metrics (:func:`step_info` names them as python-control does).

A user objective is a Python callable: ``objective(metrics: dict[str, ndarray]) -> ndarray`` on
the metric arrays, or, with ``needs_trajectory=True``, ``objective(t, y, setpoint) -> float`` on
each recorded trajectory (see :class:`Objective`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from ..errors import ConfigError

#: Penalty factors of eq. 6.17 and 6.18.
OVERSHOOT_FACTOR = 350.0
RAISE_ONLY_FACTOR = 600.0

DIRECT_UNDER, DIRECT_RISE, DIRECT_OVERSHOOT, DIRECT_RAISE_ONLY = 0, 1, 2, 3
DIRECT_CATEGORIES = {0: "under 98 %", 1: "0 -> 98 % rise", 2: "overshoot", 3: "raise only"}


def direct_category(t98, overshoot, final_y, setpoint, y0):
    """Category of each response for the direct penalisation (fig. 38).

    * under 98 %: never reached 98 % of the step;
    * 0 -> 98 %: reached 98 % and never passed the set-point;
    * overshoot: passed the set-point and is back at or below it at ``t_s``;
    * raise only: passed the set-point and is still beyond it at ``t_s``.

    The thesis does not say how "overshoot" and "raise only" are told apart; pamtune uses the
    position at the end of the simulation, which is what eq. 6.18 penalises.
    """
    t98, overshoot, final_y = map(np.asarray, (t98, overshoot, final_y))
    direction = np.where(np.asarray(setpoint) >= np.asarray(y0), 1.0, -1.0)
    beyond_end = direction * (final_y - setpoint) > 0
    cat = np.where(np.isnan(t98), DIRECT_UNDER, DIRECT_RISE)
    cat = np.where(overshoot > 0, np.where(beyond_end, DIRECT_RAISE_ONLY, DIRECT_OVERSHOOT), cat)
    return cat.astype(int)


def direct_penalty(t98, overshoot, t_last, final_y, setpoint, y0, t_s):
    """Direct penalisation score, eq. 6.15-6.18.

    Parameters
    ----------
    t98 : array
        0 -> 98 % rise time [s] (NaN if never reached).
    overshoot : array
        Largest excursion beyond the set-point, in the output's units (0 if none).
    t_last : array
        Time of the last instant beyond the set-point [s].
    final_y : array
        Output at ``t_s``.
    setpoint, y0 : float or array
        Set-point and initial output.
    t_s : float
        Simulated time [s].

    Returns
    -------
    ndarray
        ``t_s + d`` (under, eq 6.15, ``d = sp - z(t_s)``), ``t_raise`` (eq 6.16),
        ``t_s + 350 os + t_last`` (eq 6.17) or ``t_s + 600 (z(t_s) - sp)`` (eq 6.18), with distances
        taken in the direction of the step.
    """
    cat = direct_category(t98, overshoot, final_y, setpoint, y0)
    direction = np.where(np.asarray(setpoint) >= np.asarray(y0), 1.0, -1.0)
    d = direction * (np.asarray(setpoint) - np.asarray(final_y))
    t_last = np.nan_to_num(np.asarray(t_last, dtype=float), nan=0.0)
    return np.select(
        [cat == DIRECT_UNDER, cat == DIRECT_RISE, cat == DIRECT_OVERSHOOT],
        [t_s + d, np.nan_to_num(np.asarray(t98, dtype=float)), t_s + OVERSHOOT_FACTOR * np.asarray(overshoot) + t_last],
        t_s + RAISE_ONLY_FACTOR * (-d),
    )


@dataclass(frozen=True)
class Objective:
    """A named objective.

    Attributes
    ----------
    name : str
    fn : callable
        ``fn(metrics) -> ndarray`` (``metrics`` maps names to per-instance arrays; it also has
        ``setpoint`` and ``t_s``), or ``fn(t, y, setpoint) -> float`` when ``needs_trajectory``.
    cap_metric : str or None
        Integral the simulator may cap for early termination (only for objectives that are that
        integral, monotone in time).
    needs_trajectory : bool
    unit : str
    """

    name: str
    fn: Callable
    cap_metric: str | None = None
    needs_trajectory: bool = False
    unit: str = ""
    doc: str = ""

    def __call__(self, metrics: Mapping[str, np.ndarray], trajectories=None) -> np.ndarray:
        if self.needs_trajectory:
            if trajectories is None:
                raise ConfigError("objective", self.name, "a simulation run with trajectories (record=True)")
            t, y, sp = trajectories
            return np.array([self.fn(t[i], y[i], sp[i]) for i in range(len(y))], dtype=float)
        return np.asarray(self.fn(metrics), dtype=float)


def _direct(m):
    return direct_penalty(m["t98"], m["overshoot"], m["t_last_over"], m["final_y"], m["setpoint"], m["y0"], m["t_s"])


def _bad_to_inf(m, v):
    v = np.asarray(v, dtype=float)
    return np.where(np.isfinite(m["iae"]), v, np.inf)


OBJECTIVES: dict[str, Objective] = {
    "iae": Objective("iae", lambda m: m["iae"], "iae", unit="unit s", doc="integral of |e| dt (eq 6.19)"),
    "itae": Objective("itae", lambda m: m["itae"], "itae", unit="unit s^2", doc="integral of t |e| dt (eq 6.20)"),
    "ise": Objective("ise", lambda m: m["ise"], "ise", unit="unit^2 s", doc="integral of e^2 dt"),
    "direct": Objective("direct", lambda m: _bad_to_inf(m, _direct(m)), unit="s (mixed)",
                        doc="direct penalisation, eq 6.15-6.18"),
    "rise_time": Objective("rise_time", lambda m: _bad_to_inf(m, np.nan_to_num(m["t90"] - m["t10"], nan=np.inf)),
                           unit="s", doc="10 -> 90 % rise time (inf if never reached)"),
    "settling_time": Objective("settling_time", lambda m: _bad_to_inf(m, m["t_settle"]), unit="s",
                               doc="last time outside the 2 % band"),
    "overshoot": Objective("overshoot", lambda m: _bad_to_inf(m, m["overshoot_pct"]), unit="%",
                           doc="peak overshoot in % of the step"),
    "steady_state_error": Objective("steady_state_error", lambda m: _bad_to_inf(m, np.abs(m["setpoint"] - m["final_y"])),
                                    unit="unit", doc="|sp - y(t_s)|"),
}


def available() -> list[str]:
    """Names of the built-in objectives."""
    return list(OBJECTIVES)


def get(objective: str | Objective | Callable, needs_trajectory: bool = False) -> Objective:
    """Return an :class:`Objective` for a name, an Objective, or a user callable."""
    if isinstance(objective, Objective):
        return objective
    if callable(objective):
        return Objective(getattr(objective, "__name__", "user"), objective, None, needs_trajectory)
    if objective not in OBJECTIVES:
        raise ConfigError("objective", objective, "one of " + ", ".join(OBJECTIVES) + ", or a Python callable")
    return OBJECTIVES[objective]



def resolve(objective: Any, cap: float | None, record: bool | int) -> tuple[Objective | None, str | None, int]:
    """What a batch run needs of its objective: the objective (or None), the metric an objective
    cap stops on (``cap`` needs an integral objective), and the recording interval in steps
    (``record=True`` is every 10 steps; an objective that needs trajectories turns recording on)."""
    obj = get(objective) if objective is not None else None
    cap_metric = None
    if cap is not None:
        if obj is None or obj.cap_metric is None:
            raise ConfigError("cap", cap, "a cap only with an integral objective (iae, itae, ise)")
        cap_metric = obj.cap_metric
    if obj is not None and obj.needs_trajectory and not record:
        record = True
    return obj, cap_metric, 10 if record is True else int(record or 0)


def step_info(t, y, setpoint, y0=None, settling_band: float = 0.02) -> dict[str, float]:
    """Step-response metrics of one trajectory: python-control's ``step_info`` (0.10), same names,
    same definitions, applied to the step from rest.

    python-control describes a step response that starts at rest at 0 and measures against its
    *steady-state value* (the last sample), not the set-point. pamtune applies exactly that to the
    deviation ``y - y0`` from the initial output, with the time counted from the first sample:
    ``control.step_info(y - y0, t - t[0])`` gives the same ``RiseTime``, ``SettlingTime``,
    ``Overshoot`` and ``Undershoot`` (tested). Output values (``Peak``, ``SettlingMin``,
    ``SettlingMax``, ``SteadyStateValue``) are given back in the output's own coordinates
    (``y0`` added), so for a step from 0 they are python-control's numbers too.

    Parameters
    ----------
    t, y : array
        Time [s] and output from the step on (the step at ``t[0]``).
    setpoint : float
        Final set-point: only for ``SteadyStateError`` (pamtune's addition, set-point minus the
        steady-state value) and to check that there is a step.
    y0 : float, optional
        Initial output (default ``y[0]``).
    settling_band : float
        python-control's ``SettlingTimeThreshold`` (fraction of the steady-state change).

    Returns
    -------
    dict
        python-control's keys ``RiseTime`` (10 -> 90 % of the steady-state change),
        ``SettlingTime`` (from which on the change stays within the band), ``SettlingMin``,
        ``SettlingMax`` (extremes after the rise), ``Overshoot`` [%] (peak beyond the steady-state
        value, in % of the steady-state change), ``Undershoot`` [%] (initial move against it),
        ``Peak``, ``PeakTime``, ``SteadyStateValue``; and ``SteadyStateError``.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    y0 = float(y[0]) if y0 is None else float(y0)
    if setpoint - y0 == 0:
        raise ConfigError("setpoint", setpoint, "a set-point different from the initial output")
    T = t - t[0]
    yout = y - y0
    inf = float(yout[-1])            # python-control: the last value is the steady state
    nan = float("nan")
    info = {"RiseTime": nan, "SettlingTime": nan, "SettlingMin": nan, "SettlingMax": nan,
            "Overshoot": nan, "Undershoot": nan, "Peak": float("inf"), "PeakTime": float("inf"),
            "SteadyStateValue": nan}
    if math.isfinite(inf) and inf != 0.0 and np.all(np.isfinite(yout)):
        sgn = np.sign(inf)
        lo = np.nonzero(sgn * (yout - 0.1 * inf) >= 0)[0][0]
        hi = np.nonzero(sgn * (yout - 0.9 * inf) >= 0)[0][0]
        outside = np.nonzero(np.abs(yout / inf - 1) >= settling_band)[0]
        settled = 0 if outside.size == 0 else outside[-1] + 1
        dy_os = np.abs((sgn * yout).max()) - np.abs(inf)
        y_us = yout[(sgn * yout).argmin()]
        ipk = int(np.abs(yout).argmax())
        info.update({
            "RiseTime": float(T[hi] - T[lo]),
            "SettlingTime": float(T[settled]) if settled < len(T) else nan,
            "SettlingMin": y0 + float(min(yout[hi:].min(), inf)),
            "SettlingMax": y0 + float(max(yout[hi:].max(), inf)),
            "Overshoot": float(abs(100.0 * dy_os / inf)) if dy_os > 0 else 0.0,
            "Undershoot": float(-100.0 * y_us / inf) if sgn * y_us < 0 else 0.0,
            "Peak": y0 + float(yout[ipk]),
            "PeakTime": float(T[ipk]),
            "SteadyStateValue": y0 + inf,
        })
    info["SteadyStateError"] = float(setpoint - (y0 + inf)) if math.isfinite(inf) else nan
    return info


__all__ = ["Objective", "OBJECTIVES", "available", "get", "direct_penalty", "direct_category", "step_info"]
