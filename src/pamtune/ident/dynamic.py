"""Dynamic identification: fit valve, damping and load parameters to recorded step responses
with the batched simulator in the loop.

Workflow::

    rec = load_recording("steps.csv")                      # one or several step responses
    fit = fit_dynamic(rec, params, fit=["valve.sonic_conductance_m3_per_s_pa",
                                        "valve.critical_pressure_ratio",
                                        "muscle.damping_n_s_per_m"], seed=0)
    fit.estimates, fit.stderr, fit.rms_pct; fit.plot("fit.png"); fit.params.to_toml()

How a recording is reproduced: every experiment (one step response) is re-simulated in closed
loop with the recording's PID gains and set-point; the candidate plant parameters are
per-instance inputs of the simulator, so one simulator call evaluates many candidates times all
experiments. (Open-loop replay of a recorded valve command ``u`` would need a "replay u(t)" mode
in the kernel; the column is read but not used.)

Stages (every stage is *batched*: one simulator call per population / Jacobian / trial set):

1. **global**: a Latin hypercube of ``n_global`` candidates over the bounds (log scale for the
   positive parameters), all experiments, one call;
2. **local**: a batched Levenberg-Marquardt started from the ``n_starts`` best candidates, all
   starts advanced together: per iteration one call computes every start's central-difference
   Jacobian (``2 p`` perturbed candidates each) and one call tries several damping factors;
3. **uncertainty** (two more calls): ``stderr`` combines two parts in quadrature:

   * ``stderr_hac``: the Jacobian sandwich ``(J^T J)^-1 S (J^T J)^-1`` with ``S`` the
     Newey-West (Bartlett, lag ``hac_lag_s``, default three PWM periods) estimate of
     ``cov(J^T r)``: the residuals of a closed-loop PWM re-simulation are correlated in time,
     so the textbook ``s^2 (J^T J)^-1`` (kept as ``stderr_iid``) is too small;
   * ``stderr_roughness``: PWM switching instants are quantised to the simulation step, so the
     cost is a smooth trend plus a jitter that moves with every parameter and holds spurious
     local minima. The jitter ``delta`` is the RMS deviation of the cost from a quadratic fitted
     to a Latin-hypercube cloud around the optimum; the optimum can lie anywhere the trend is
     within ``delta`` of its minimum, ``sqrt(2 delta (J^T J)^-1_jj)`` along parameter ``j``.
     This is a conservative bound, not a Gaussian 1-sigma.

   Measured (benchmarks/bench_fit_dynamic.py): the critical pressure ratio ``b`` is the weakly
   identifiable parameter (it only acts in subsonic flow); recordings with down-steps
   (exhausting towards atmosphere, deep in subsonic flow) as well as up-steps identify it
   several times better than up-steps alone.

Residuals are the simulated sensor reading (``y_measured`` of the noise-free re-simulation:
sampled at the controller rate, delayed as the sensor) minus the recorded position on the
recording's time grid, divided by the position noise, plus (when the recording has
``pressure_gauge_pa``) the pressure residuals divided by the pressure noise. Noise levels come
from the call, the CSV metadata (``# position_noise_std = ...``) or are estimated from the
recording's second differences.

CSV format (``load_recording``)::

    # kp = 800            <- optional metadata lines '# key = value' (gains, noise, unit)
    # ki = 100
    # kd = 16
    experiment,time_s,setpoint,position,pressure_gauge_pa,u
    0,0.001,0.0,0.0,0.0,0.0
    ...

``time_s`` (or ``time_ms``), ``setpoint`` and ``position`` in the load's unit (m for the
mass-spring, deg for the arm; explicit suffixes ``_m``, ``_mm``, ``_um``, ``_deg``, ``_rad``),
optional ``pressure_gauge_pa`` (``_kpa``, ``_bar``, ``_mbar``, ``_psi``), optional ``u`` and
``experiment``. Time restarts at each experiment; before the step the set-point column holds the
output the system rests at (the simulator's convention), the step time is where it changes.
"""
from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..errors import ConfigError, DataError
from ..params import ParameterSet, load_params
from ..params.spec import FIELD_BY_KEY

__all__ = ["Experiment", "Recording", "load_recording", "parse_recording", "simulate_recording",
           "fit_dynamic", "DynamicFit", "default_bounds", "FITTABLE", "simulate_experiments"]

# ----------------------------------------------------------------------------------------------
# recordings
# ----------------------------------------------------------------------------------------------

_POS_UNITS = {"m": ("m", 1.0), "mm": ("m", 1e-3), "um": ("m", 1e-6), "cm": ("m", 1e-2),
              "deg": ("deg", 1.0), "rad": ("deg", 180.0 / math.pi)}
_P_UNITS = {"pa": 1.0, "kpa": 1e3, "mpa": 1e6, "bar": 1e5, "mbar": 1e2, "psi": 6894.757293168}
_T_UNITS = {"s": 1.0, "ms": 1e-3}
#: Gauge pressure of a perfect vacuum at standard atmosphere [Pa] (readings below it are impossible).
_VACUUM_GAUGE_PA = 101325.0
_META_FLOAT = ("kp", "ki", "kd", "position_noise_std", "pressure_noise_std", "step_time_s")


@dataclass
class Experiment:
    """One recorded step response, in the load's measurement unit (m or deg) and SI.

    Attributes
    ----------
    name : str
        The ``experiment`` label.
    t : ndarray
        Sample times [s] from the experiment's start.
    setpoint, position : ndarray
        Set-point and measured output (m or deg).
    pressure : ndarray or None
        Measured muscle gauge pressure [Pa].
    u : ndarray or None
        Recorded controller output (not used by the fit; see the module notes).
    gains : dict
        ``kp``, ``ki``, ``kd`` used when it was recorded.
    """

    name: str
    t: np.ndarray
    setpoint: np.ndarray
    position: np.ndarray
    pressure: np.ndarray | None = None
    u: np.ndarray | None = None
    gains: dict[str, float] = field(default_factory=dict)

    @property
    def initial_y(self) -> float:
        """Output the system rests at before the step (first set-point value)."""
        return float(self.setpoint[0])

    @property
    def final_setpoint(self) -> float:
        return float(self.setpoint[-1])

    step_time: float | None = None

    @property
    def step_time_s(self) -> float:
        """Time of the set-point step: the ``step_time_s`` metadata when given, else the middle of
        the sample interval in which the set-point column changes (0 when it never changes)."""
        if self.step_time is not None:
            return float(self.step_time)
        ch = np.nonzero(self.setpoint != self.setpoint[0])[0]
        if not ch.size:
            return 0.0
        k = int(ch[0])
        return float(0.5 * (self.t[k - 1] + self.t[k])) if k > 0 else 0.0

    @property
    def step_size(self) -> float:
        return abs(self.final_setpoint - self.initial_y)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    @property
    def scenario(self):
        """This experiment as the shared :class:`pamtune.sim.scenario.Scenario`: a step (set-point,
        step time, duration, at rest at the initial output) when the set-point column is one step,
        else its recorded set-point as a held table."""
        from ..sim.scenario import Scenario

        levels = np.unique(self.setpoint)
        if levels.size <= 2 and np.all(np.diff((self.setpoint != self.setpoint[0]).astype(int)) >= 0):
            return Scenario.step(setpoint=self.final_setpoint, step_time_s=self.step_time_s,
                                 duration_s=self.duration_s, initial_y=self.initial_y)
        return Scenario.from_table(np.stack([self.t, self.setpoint], axis=1), duration_s=self.duration_s,
                                   hold=True, initial_y=self.initial_y)

    def replay_scenario(self):
        """Open loop: the recorded controller output replayed (:meth:`Scenario.replay_command`)."""
        from ..errors import ConfigError
        from ..sim.scenario import Scenario

        if self.u is None:
            raise ConfigError(f"experiment {self.name}", "no u column", "a recorded controller output to replay")
        return Scenario.replay_command(np.stack([self.t, self.u], axis=1), duration_s=self.duration_s,
                                       initial_y=self.initial_y)


@dataclass
class Recording:
    """Step responses from one file.

    Attributes
    ----------
    experiments : list of Experiment
    unit : str
        ``"m"`` (mass-spring) or ``"deg"`` (arm).
    meta : dict
        ``# key = value`` metadata of the file.
    source : str
        File name (or ``"<text>"``).
    """

    experiments: list[Experiment]
    unit: str
    meta: dict[str, Any]
    source: str = "<text>"

    @property
    def has_pressure(self) -> bool:
        return all(e.pressure is not None for e in self.experiments)

    @property
    def n_samples(self) -> int:
        return sum(e.t.size for e in self.experiments)


def _column(name: str, src: str) -> tuple[str, float, str | None]:
    """(kind, factor, unit) of a header; kind in time/setpoint/position/pressure/u/experiment."""
    h = name.strip().lower()
    if h == "experiment":
        return "experiment", 1.0, None
    if h == "u":
        return "u", 1.0, None
    for kind, units in (("time", _T_UNITS), ("pressure_gauge", _P_UNITS)):
        if h == kind or h.startswith(kind + "_"):
            unit = h[len(kind) + 1:] if h != kind else ("s" if kind == "time" else "pa")
            if unit not in units:
                raise DataError(f"{src}: column '{name}': unknown {kind.split('_')[0]} unit '{unit}'; "
                                f"known: {', '.join(units)}")
            return ("pressure" if kind == "pressure_gauge" else kind), units[unit], unit
    for kind in ("setpoint", "position"):
        if h == kind:
            return kind, 1.0, None
        if h.startswith(kind + "_"):
            unit = h[len(kind) + 1:]
            if unit not in _POS_UNITS:
                raise DataError(f"{src}: column '{name}': unknown {kind} unit '{unit}'; "
                                f"known: {', '.join(_POS_UNITS)} (or no suffix: the load's unit, m or deg)")
            return kind, _POS_UNITS[unit][1], unit
    if h.startswith("pressure"):
        raise DataError(f"{src}: column '{name}': expected 'pressure_gauge_<unit>' with unit among "
                        f"{', '.join(_P_UNITS)}")
    return "other", 1.0, None


def parse_recording(text: str, source: str = "<text>", unit: str | None = None) -> Recording:
    """Parse the CSV text of a recording (see the module docstring for the format).

    Parameters
    ----------
    text : str
        The CSV, with optional leading ``# key = value`` metadata lines.
    source : str
        Name used in error messages.
    unit : {"m", "deg"}, optional
        Unit of unsuffixed ``setpoint``/``position`` columns (default: the metadata ``unit`` or
        metres).

    Returns
    -------
    Recording

    Raises
    ------
    DataError
        Missing columns, empty or non-numeric values, NaN, negative or non-increasing time,
        unknown units, gauge pressures below vacuum.
    """
    meta: dict[str, Any] = {}
    body: list[str] = []
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("#"):
            kv = s[1:].split("=", 1)
            if len(kv) == 2:
                k, v = kv[0].strip().lower(), kv[1].strip()
                if k in _META_FLOAT:
                    try:
                        meta[k] = float(v)
                    except ValueError:
                        raise DataError(f"{source}: metadata '{k}': {v!r} is not a number") from None
                else:
                    meta[k] = v
            continue
        if s:
            body.append(line)
    if not body:
        raise DataError(f"{source}: no header row (expected columns time_s, setpoint, position)")
    rows = list(csv.reader(body))
    header = [h.strip() for h in rows[0]]
    cols: dict[str, tuple[int, float, str | None]] = {}
    for j, h in enumerate(header):
        kind, fac, u = _column(h, source)
        if kind == "other":
            continue
        if kind in cols:
            raise DataError(f"{source}: two {kind} columns ('{header[cols[kind][0]]}' and '{h}')")
        cols[kind] = (j, fac, u)
    missing = [k for k in ("time", "setpoint", "position") if k not in cols]
    if missing:
        names = {"time": "time_s", "setpoint": "setpoint", "position": "position"}
        raise DataError(f"{source}: missing column(s) {', '.join(names[m] for m in missing)} "
                        f"(found: {', '.join(header)})")
    # the load's unit
    default_unit = unit or str(meta.get("unit", "m")).lower()
    if default_unit not in ("m", "deg"):
        raise DataError(f"{source}: unknown unit {default_unit!r} (metadata 'unit'); known: m, deg")
    units = {_POS_UNITS[cols[k][2]][0] for k in ("setpoint", "position") if cols[k][2] is not None}
    if len(units) > 1:
        raise DataError(f"{source}: set-point and position columns in different dimensions ({', '.join(sorted(units))})")
    rec_unit = units.pop() if units else default_unit
    if unit is not None and rec_unit != unit:
        raise DataError(f"{source}: position in {rec_unit} but the load's output is in {unit}")
    data: dict[str, list[float]] = {k: [] for k in cols if k != "experiment"}
    labels: list[str] = []
    for lineno, r in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in r):
            continue
        if len(r) < len(header):
            raise DataError(f"{source}: data row {lineno}: {len(r)} values for {len(header)} columns")
        for kind, (j, fac, _u) in cols.items():
            cell = r[j].strip()
            if kind == "experiment":
                labels.append(cell)
                continue
            if cell == "":
                raise DataError(f"{source}: data row {lineno}, column '{header[j]}': missing value")
            try:
                v = float(cell)
            except ValueError:
                raise DataError(f"{source}: data row {lineno}, column '{header[j]}': {cell!r} is not a number") from None
            if not math.isfinite(v):
                raise DataError(f"{source}: data row {lineno}, column '{header[j]}': value {cell!r} is not finite")
            if kind == "pressure" and v * fac < -_VACUUM_GAUGE_PA:
                raise DataError(f"{source}: data row {lineno}, column '{header[j]}': gauge pressure {v * fac:g} Pa "
                                f"is below vacuum (allowed: >= -{_VACUUM_GAUGE_PA:g} Pa; small negative readings "
                                f"from sensor noise are fine)")
            data[kind].append(v * fac)
    if not data["time"]:
        raise DataError(f"{source}: no data rows after the header")
    arr = {k: np.asarray(v) for k, v in data.items()}
    if "experiment" not in cols:
        labels = ["0"] * arr["time"].size
    order = list(dict.fromkeys(labels))
    lab = np.asarray(labels)
    gains = {k: float(meta[k]) for k in ("kp", "ki", "kd") if k in meta}
    exps: list[Experiment] = []
    for name in order:
        idx = np.nonzero(lab == name)[0]
        if np.any(np.diff(idx) != 1):
            raise DataError(f"{source}: experiment {name!r}: its rows are not contiguous")
        t = arr["time"][idx]
        if t[0] < 0:
            raise DataError(f"{source}: experiment {name!r}: negative time {t[0]:g} s "
                            f"(time starts at 0 at each experiment)")
        bad = np.nonzero(np.diff(t) <= 0)[0]
        if bad.size:
            k = int(bad[0])
            raise DataError(f"{source}: experiment {name!r}: time is not strictly increasing "
                            f"({t[k]:g} s then {t[k + 1]:g} s at data row {int(idx[k + 1]) + 2})")
        if t.size < 3:
            raise DataError(f"{source}: experiment {name!r}: {t.size} samples (at least 3 needed)")
        exps.append(Experiment(name, t, arr["setpoint"][idx], arr["position"][idx],
                               arr["pressure"][idx] if "pressure" in arr else None,
                               arr["u"][idx] if "u" in arr else None, dict(gains), meta.get("step_time_s")))
    return Recording(exps, rec_unit, meta, source)


def load_recording(path: str | Path, unit: str | None = None) -> Recording:
    """Read a recording CSV file (see :func:`parse_recording`).

    Raises
    ------
    DataError
        The file is missing, empty or malformed.
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{path}: no such file")
    return parse_recording(p.read_text(), source=str(path), unit=unit)


# ----------------------------------------------------------------------------------------------
# simulation of experiments (batched)
# ----------------------------------------------------------------------------------------------

def simulate_experiments(params: ParameterSet, inputs: Mapping[str, Any], *, initial_y: np.ndarray,
                         duration_s: float, record_every: int, seed: int | None = None,
                         backend: str | None = None, threads: int | None = None,
                         seeds: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Run one batch of closed-loop instances; return ``(trajectories, status)``.

    Like :func:`pamtune.simulate_batch` with ``record=record_every``; ``initial_y`` may be NaN
    for the instances that start from the parameter set's own initial state (vented muscle at
    its initial length) while the others start at rest at ``initial_y`` (both done by
    :func:`pamtune.sim.pack.pack`, whose one derivation makes every per-instance field count).

    Parameters
    ----------
    params : ParameterSet
        Base system (batch-wide fields: valve law, controller rate, sensor delay, ...).
    inputs : mapping
        Per-instance kernel fields ``"section.name" -> array`` (all of one length n).
    initial_y : ndarray
        ``(n,)`` start output per instance (m or deg), NaN = the parameter set's initial state.
    duration_s : float
        Simulated time.
    record_every : int
        Record every this many steps.
    seed : int, optional
        Sensor-noise seed (only matters where ``sensor.noise_std`` > 0).
    seeds : ndarray, optional
        ``(n,)`` uint64 noise-stream seeds per instance (overrides ``seed``).

    Returns
    -------
    (ndarray, ndarray)
        ``(n, n_record, len(REC_SIGNALS))`` trajectories and ``(n,)`` status codes.
    """
    from ..sim import _instance_seeds
    from ..sim import kernel as K
    from ..sim.backends import default_backend, get_backend
    from ..sim.pack import options, pack

    iy = np.asarray(initial_y, dtype=float)
    P = pack(params, inputs, n=iy.size, initial_y=iy)
    opts, dt = options(params, record_every=int(record_every), duration_s=duration_s)
    if seeds is None:
        seeds = _instance_seeds(int(params["sensor.seed"] if seed is None else seed), P.shape[0])
    seeds = np.ascontiguousarray(np.asarray(seeds, dtype=np.uint64))
    out = np.empty((P.shape[0], len(K.OUT_FIELDS)))
    rec = np.empty((P.shape[0], max(int(opts[K.OPT_N_REC]), 1), K.N_SIGNALS))
    get_backend(backend or default_backend())(P, opts, dt, seeds, out, rec, threads=threads)
    return rec, out[:, K.O_STATUS].astype(int)


def _gains_for(e: Experiment, params: ParameterSet, gains: Mapping[str, float] | None) -> dict[str, float]:
    g = {k: float(params[f"controller.{k}"]) for k in ("kp", "ki", "kd")}
    g.update(e.gains)
    g.update({k: float(v) for k, v in (gains or {}).items()})
    return g


def simulate_recording(params: ParameterSet | str, setpoints: Sequence[float] = (0.01, 0.02, 0.03), *,
                       gains: Mapping[str, float] | None = None, initial_ys: Sequence[float | None] | None = None,
                       step_time_s: float = 0.05, duration_s: float = 1.0, sample_rate_hz: float = 1000.0,
                       noise_std: float = 0.0, pressure_noise_std: float | None = None,
                       noise_in_loop: bool = True, with_u: bool = True, seed: int = 0,
                       path: str | Path | None = None) -> str:
    """Simulate a noisy recording of step responses and return it as CSV text.

    Parameters
    ----------
    params : ParameterSet or str
        The "true" system.
    setpoints : sequence of float
        One experiment per set-point (m or deg).
    gains : mapping, optional
        ``kp``, ``ki``, ``kd`` (default: the parameter set's ``[controller]``); written as metadata.
    initial_ys : sequence, optional
        Rest output before each step (None = the parameter set's initial state).
    step_time_s : float
        Time of the set-point step in each experiment.
    duration_s : float
        Length of each experiment.
    sample_rate_hz : float
        Logging rate; the logged position is the controller's sensor reading at that time.
    noise_std : float
        Gaussian position-sensor noise (m or deg, RMS).
    pressure_noise_std : float, optional
        Gaussian pressure-gauge noise [Pa]; None = no pressure column.
    noise_in_loop : bool
        True: the controller sees the noisy sensor (as on a bench). False: the loop runs on the
        ideal sensor and the noise is added to the log only.
    with_u : bool
        Write the controller output column ``u``.
    seed : int
        Seed of every noise stream.
    path : str or Path, optional
        Also write the CSV there.

    Returns
    -------
    str
        The CSV text (metadata lines, then ``experiment,time_s,setpoint,position[,...]``).
    """
    from ..sim import kernel as K

    p = load_params(params) if isinstance(params, str) else params
    dt = float(p["simulation.dt_s"])
    every = max(1, int(round(1.0 / (sample_rate_hz * dt))))
    n = len(setpoints)
    iys = np.full(n, np.nan) if initial_ys is None else np.array([np.nan if v is None else v for v in initial_ys], float)
    g = {k: float(p[f"controller.{k}"]) for k in ("kp", "ki", "kd")}
    g.update({k: float(v) for k, v in (gains or {}).items()})
    inputs = {"scenario.setpoint": np.asarray(setpoints, float), "scenario.step_time_s": np.full(n, step_time_s),
              "controller.kp": np.full(n, g["kp"]), "controller.ki": np.full(n, g["ki"]),
              "controller.kd": np.full(n, g["kd"]),
              "sensor.noise_std": np.full(n, noise_std if noise_in_loop else 0.0)}
    rec, status = simulate_experiments(p, inputs, initial_y=iys, duration_s=duration_s, record_every=every,
                                       seed=seed)
    if np.any(status >= K.STATUS_DIVERGED):
        raise ConfigError("params", p.name, "a system whose recorded steps do not diverge "
                          f"(status {status.tolist()})")
    rng = np.random.default_rng(seed)
    sig = K.REC_SIGNALS
    buf = io.StringIO()
    buf.write(f"# pamtune synthetic recording of '{p.name}' (seed {seed})\n")
    buf.write(f"# unit = {p.measurement_unit}\n")
    for k in ("kp", "ki", "kd"):
        buf.write(f"# {k} = {g[k]!r}\n")
    buf.write(f"# step_time_s = {float(step_time_s)!r}\n")
    buf.write(f"# position_noise_std = {float(noise_std)!r}\n")
    if pressure_noise_std is not None:
        buf.write(f"# pressure_noise_std = {float(pressure_noise_std)!r}\n")
    cols = ["experiment", "time_s", "setpoint", "position"]
    if pressure_noise_std is not None:
        cols.append("pressure_gauge_pa")
    if with_u:
        cols.append("u")
    buf.write(",".join(cols) + "\n")
    for e in range(n):
        tr = rec[e]
        keep = np.isfinite(tr[:, 0])
        tr = tr[keep]
        t = tr[:, sig.index("t")]
        y = tr[:, sig.index("y_measured")].copy()
        if not noise_in_loop and noise_std > 0:
            y = y + rng.normal(0.0, noise_std, y.size)
        cells = [t, tr[:, sig.index("setpoint")], y]
        if pressure_noise_std is not None:
            pg = tr[:, sig.index("pressure_gauge_pa")]
            cells.append(pg + (rng.normal(0.0, pressure_noise_std, pg.size) if pressure_noise_std > 0 else 0.0))
        if with_u:
            cells.append(tr[:, sig.index("u")])
        for k in range(t.size):
            buf.write(f"{e}," + ",".join(f"{c[k]:.10g}" for c in cells) + "\n")
    text = buf.getvalue()
    if path is not None:
        Path(path).write_text(text)
    return text


# ----------------------------------------------------------------------------------------------
# the fit
# ----------------------------------------------------------------------------------------------

#: Fields the dynamic fit can identify, with their default scale ("log" or "lin").
FITTABLE: dict[str, str] = {
    "valve.sonic_conductance_m3_per_s_pa": "log",
    "valve.critical_pressure_ratio": "lin",
    "valve.switching_time_s": "log",
    "valve.empirical_m_max_kg_per_s": "log",
    "valve.empirical_s": "log",
    "muscle.damping_n_s_per_m": "log",
    "muscle.braid_stiffness_n_per_m": "log",
    "load.spring_n_per_m": "log",
    "load.mass_kg": "log",
    "load.inertia_kg_m2": "log",
    "load.spring_n_m_per_rad": "log",
    "load.joint_damping_n_m_s_per_rad": "log",
    "load.pulley_radius_m": "log",
    "supply.gauge_pressure_pa": "log",
}
_LAW_FIELDS = {"iso6358": ("valve.sonic_conductance_m3_per_s_pa", "valve.critical_pressure_ratio"),
               "empirical": ("valve.empirical_m_max_kg_per_s", "valve.empirical_s", "valve.empirical_f")}


def default_bounds(key: str, value: float) -> tuple[float, float]:
    """Search bounds of a fitted field around its configured value: a factor of 5 either way
    for the positive (log-scaled) fields, [0.05, 0.9] for the critical pressure ratio; clipped to
    the field's valid range."""
    f = FIELD_BY_KEY[key]
    if key == "valve.critical_pressure_ratio":
        lo, hi = 0.05, 0.9
    else:
        v = value if value > 0 else 1.0
        lo, hi = v / 5.0, v * 5.0
    if f.lo is not None:
        lo = max(lo, f.lo if f.lo > 0 or FITTABLE.get(key) != "log" else 1e-300)
    if f.hi is not None:
        hi = min(hi, f.hi)
    return lo, hi


@dataclass
class _Problem:
    """The experiments flattened for the batched residual evaluation."""

    params: ParameterSet
    experiments: list[Experiment]
    keys: list[str]
    scale: list[str]
    lo: np.ndarray
    hi: np.ndarray
    sigma_y: float
    sigma_p: float | None
    gains: list[dict[str, float]]
    initial_y: np.ndarray
    duration_s: float
    record_every: int
    use_pressure: bool
    n_sims: int = 0
    n_calls: int = 0
    sim_wall_s: float = 0.0
    threads: int | None = None
    backend: str | None = None
    masks: list[np.ndarray] | None = None
    loop_noise: float = 0.0
    noise_samples: int = 1
    noise_seed: int = 0
    spread: list | None = None
    _last_realisations: np.ndarray | None = field(default=None, repr=False)

    # transformed coordinates x in [0, 1]^p map to the bounds (log or linear)
    def to_theta(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        out = np.empty_like(x)
        for j, s in enumerate(self.scale):
            if s == "log":
                out[..., j] = np.exp(np.log(self.lo[j]) + x[..., j] * (np.log(self.hi[j]) - np.log(self.lo[j])))
            else:
                out[..., j] = self.lo[j] + x[..., j] * (self.hi[j] - self.lo[j])
        return out

    def to_x(self, theta: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta, float)
        out = np.empty_like(theta)
        for j, s in enumerate(self.scale):
            if s == "log":
                out[..., j] = (np.log(theta[..., j]) - np.log(self.lo[j])) / (np.log(self.hi[j]) - np.log(self.lo[j]))
            else:
                out[..., j] = (theta[..., j] - self.lo[j]) / (self.hi[j] - self.lo[j])
        return out

    def dtheta_dx(self, theta: np.ndarray) -> np.ndarray:
        return np.array([(theta[j] * (np.log(self.hi[j]) - np.log(self.lo[j]))) if s == "log"
                         else (self.hi[j] - self.lo[j]) for j, s in enumerate(self.scale)])

    def segment_lengths(self) -> list[int]:
        """Lengths of the contiguous residual segments (per experiment: position, then pressure),
        in the order of :meth:`residuals`."""
        out = []
        for m in self.masks:
            out.append(int(m.sum()))
            if self.use_pressure:
                out.append(int(m.sum()))
        return out

    @property
    def n_residuals(self) -> int:
        n = sum(int(m.sum()) for m in self.masks)
        return 2 * n if self.use_pressure else n

    def simulate(self, thetas: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """Trajectories of every experiment for each candidate ``(m, p)``: list over candidates
        of ``(E, n_rec, signals)``, and the worst status per candidate."""
        thetas = np.atleast_2d(thetas)
        m, E = thetas.shape[0], len(self.experiments)
        K_ = self.noise_samples if self.loop_noise > 0 else 1
        mm = m * K_                      # candidate-major, then noise sample, then experiment
        inputs: dict[str, np.ndarray] = {}
        for j, k in enumerate(self.keys):
            inputs[k] = np.repeat(thetas[:, j], K_ * E)
        for k in ("kp", "ki", "kd"):
            inputs[f"controller.{k}"] = np.tile([g[k] for g in self.gains], mm)
        inputs["scenario.setpoint"] = np.tile([e.final_setpoint for e in self.experiments], mm)
        inputs["scenario.step_time_s"] = np.tile([e.step_time_s for e in self.experiments], mm)
        inputs["sensor.noise_std"] = np.full(mm * E, float(self.loop_noise))
        iy = np.tile(self.initial_y, mm)
        # common random numbers: noise sample k of experiment e has the same stream for every
        # candidate, so candidates differ by their parameters only
        from ..sim import _instance_seeds
        base = _instance_seeds(self.noise_seed, K_ * E)
        seeds = np.tile(base, m)
        t0 = time.perf_counter()
        rec, status = simulate_experiments(self.params, inputs, initial_y=iy, duration_s=self.duration_s,
                                           record_every=self.record_every, backend=self.backend,
                                           threads=self.threads, seeds=seeds)
        self.sim_wall_s += time.perf_counter() - t0
        self.n_sims += mm * E
        self.n_calls += 1
        rec = rec.reshape(m, K_, E, rec.shape[1], rec.shape[2])
        status = status.reshape(m, K_ * E).max(axis=1)
        self._last_realisations = rec
        # the expected reading: average of the noise samples
        return [rec[c].mean(axis=0) for c in range(m)], status

    def set_spread_weights(self, theta: np.ndarray) -> None:
        """Weight the residuals by the spread of the in-loop noise realisations at ``theta``.

        With the sensor noise inside the loop the recorded run is one realisation; it differs
        from the mean of the re-simulated realisations by the sensor noise *and* by the
        realisation-to-realisation spread ``v(t)`` the loop creates, so each residual is divided
        by ``sqrt(sigma^2 + (1 + 1/K) v(t))`` (``v`` from the K realisations at ``theta``, held
        fixed while the parameters move: iteratively re-weighted least squares)."""
        if self.loop_noise <= 0 or self.noise_samples < 2:
            return
        self.spread = None
        self.simulate(np.atleast_2d(theta))
        reals = self._last_realisations[0]            # (K, E, n_rec, signals)
        K_ = reals.shape[0]
        per = [self.predictions(reals[k]) for k in range(K_)]
        out = []
        for e in range(len(self.experiments)):
            ys = np.stack([per[k][e][0] for k in range(K_)])
            vy = ys.var(axis=0, ddof=1) * (1.0 + 1.0 / K_)
            vp = None
            if self.use_pressure:
                ps = np.stack([per[k][e][1] for k in range(K_)])
                vp = ps.var(axis=0, ddof=1) * (1.0 + 1.0 / K_)
            out.append((vy, vp))
        self.spread = out

    def predictions(self, rec: np.ndarray) -> list[tuple[np.ndarray, np.ndarray | None]]:
        """Simulated sensor reading (and pressure) on each experiment's time grid."""
        from ..sim import kernel as K

        sig = K.REC_SIGNALS
        out = []
        for e, ex in enumerate(self.experiments):
            tr = rec[e]
            ts = tr[:, 0]
            ok = np.isfinite(ts)
            ts = ts[ok]
            ym = tr[ok, sig.index("y_measured")]
            # the sensor reading is held between controller samples: previous-value lookup
            idx = np.clip(np.searchsorted(ts, ex.t + 1e-9, side="right") - 1, 0, ts.size - 1)
            y = ym[idx]
            pg = None
            if self.use_pressure:
                pg = np.interp(ex.t, ts, tr[ok, sig.index("pressure_gauge_pa")])
            out.append((y, pg))
        return out

    def residuals(self, rec: np.ndarray) -> np.ndarray:
        parts = []
        for e, ((y, pg), ex, m) in enumerate(zip(self.predictions(rec), self.experiments, self.masks)):
            sy, sp = self.sigma_y, self.sigma_p
            if self.spread is not None:
                vy, vp = self.spread[e]
                sy = np.sqrt(self.sigma_y ** 2 + vy[m])
                sp = np.sqrt(self.sigma_p ** 2 + vp[m]) if vp is not None else sp
            parts.append((y[m] - ex.position[m]) / sy)
            if self.use_pressure:
                parts.append((pg[m] - ex.pressure[m]) / sp)
        r = np.concatenate(parts)
        return np.where(np.isfinite(r), r, 1e6)

    def evaluate(self, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residual vectors ``(m, N)`` and costs ``(m,)`` (inf for diverged candidates) at ``xs``."""
        from ..sim import kernel as K

        xs = np.clip(np.atleast_2d(xs), 0.0, 1.0)
        recs, status = self.simulate(self.to_theta(xs))
        R = np.stack([self.residuals(r) for r in recs])
        cost = 0.5 * np.sum(R * R, axis=1)
        cost = np.where(status >= K.STATUS_DIVERGED, np.inf, cost)
        return R, cost


def _hac_meat(J: np.ndarray, R: np.ndarray, segments: Sequence[int], lag: int) -> np.ndarray:
    """Newey-West (Bartlett-kernel) estimate of ``cov(J^T R)`` for residuals that are correlated
    in time within each segment (and independent between segments).

    ``sum_seg sum_{|l| <= lag} (1 - |l|/(lag+1)) sum_t g_t g_{t+l}^T`` with ``g_t = J_t r_t``; with
    ``lag = 0`` it is ``sum_t r_t^2 J_t J_t^T`` (White's heteroscedasticity-robust estimate).
    The dof correction ``N/(N-p)`` is applied.
    """
    N, p = J.shape
    G = J * R[:, None]
    S = np.zeros((p, p))
    i0 = 0
    for n in segments:
        g = G[i0:i0 + n]
        i0 += n
        S += g.T @ g
        for l in range(1, min(lag, n - 1) + 1):
            w = 1.0 - l / (lag + 1.0)
            c = g[l:].T @ g[:-l]
            S += w * (c + c.T)
    return S * N / max(N - p, 1)


#: Half-width of the roughness probe box as a fraction of ``fd_step``.
ROUGH_BOX = 0.1


def _roughness_stderr(pr: _Problem, x: np.ndarray, J: np.ndarray, h: float, n: int,
                      seed: int) -> tuple[np.ndarray, float]:
    """Uncertainty of the optimum from the roughness of the cost (unit-cube coordinates).

    The cost is evaluated at ``n`` Latin-hypercube points in the box ``x +- h`` (one simulator
    call) and a full quadratic is fitted to them by least squares; the RMS deviation of the
    costs from that quadratic is the jitter ``delta`` (cost units) that PWM switching adds to
    the smooth trend. A minimiser of trend + jitter can end anywhere the trend is within
    ``delta`` of its minimum: ``dx^T H dx / 2 <= delta`` with the Gauss-Newton Hessian
    ``H = J^T J``, whose extent along coordinate ``j`` is ``sqrt(2 delta (H^-1)_jj)``.

    Returns
    -------
    (ndarray, float)
        Per-coordinate half-widths in ``x`` and ``delta``.
    """
    from scipy.stats import qmc

    p = x.size
    U = qmc.LatinHypercube(d=p, seed=np.random.default_rng(seed + 7)).random(n)
    X = np.clip(x[None] + (2.0 * U - 1.0) * h, 0.0, 1.0)
    _, c = pr.evaluate(X)
    ok = np.isfinite(c)
    D = X[ok] - x[None]
    cols = [np.ones(D.shape[0])] + [D[:, j] for j in range(p)]
    cols += [D[:, i] * D[:, j] for i in range(p) for j in range(i, p)]
    A = np.column_stack(cols)
    if D.shape[0] <= A.shape[1]:
        return np.full(p, np.nan), math.nan
    coef, *_ = np.linalg.lstsq(A, c[ok], rcond=None)
    delta = float(np.sqrt(np.sum((c[ok] - A @ coef) ** 2) / (D.shape[0] - A.shape[1])))
    Hinv = np.linalg.pinv(J.T @ J)
    return np.sqrt(2.0 * delta * np.clip(np.diag(Hinv), 0.0, None)), delta


def _noise_estimate(y: np.ndarray) -> float:
    """Noise RMS of a sampled signal from its second differences (robust MAD estimate):
    for white noise ``var(y[k+1] - 2 y[k] + y[k-1]) = 6 sigma^2``."""
    d2 = np.diff(y, 2)
    mad = np.median(np.abs(d2 - np.median(d2)))
    return float(1.4826 * mad / math.sqrt(6.0))


@dataclass
class DynamicFit:
    """Result of :func:`fit_dynamic`.

    Attributes
    ----------
    params : ParameterSet
        The configured set with the fitted fields replaced (``.to_toml()`` for every command).
    estimates, stderr : dict
        Fitted values and their uncertainty (SI): ``stderr`` is ``stderr_hac`` and
        ``stderr_roughness`` in quadrature (see the module notes).
    stderr_iid, stderr_hac, stderr_roughness : dict
        The textbook ``s^2 (J^T J)^-1`` errors (white residuals; too small here), the
        Newey-West errors, and the half-widths from the cost's PWM jitter.
    cost_jitter : float
        RMS jitter of the cost about its local quadratic trend (cost units, 0.5 chi-square).
    initial : dict
        The configured values the fit started from.
    rms : dict
        RMS fit error per signal: ``position`` (m or deg) and ``pressure_pa`` when fitted.
    rms_pct : dict
        The position RMS in % of each experiment's step (``experiment name -> %``) and
        ``"all"`` (RMS over all samples in % of the mean step).
    sigma : dict
        Noise levels used as weights (``position``, ``pressure_pa``) and their source.
    n_simulations, n_calls : int
        Simulated instances (candidates x experiments) and simulator calls.
    wall_s, sim_wall_s : float
        Wall time of the fit and of its simulator calls.
    """

    params: ParameterSet
    estimates: dict[str, float]
    stderr: dict[str, float]
    stderr_iid: dict[str, float]
    stderr_hac: dict[str, float]
    stderr_roughness: dict[str, float]
    cost_jitter: float
    initial: dict[str, float]
    bounds: dict[str, tuple[float, float]]
    at_bound: list[str]
    rms: dict[str, float]
    rms_pct: dict[str, float]
    sigma: dict[str, Any]
    cost: float
    reduced_chi2: float
    n_residuals: int
    n_simulations: int
    n_calls: int
    wall_s: float
    sim_wall_s: float
    law: str
    seed: int
    correlation: np.ndarray
    rank_deficient: bool
    stages: dict[str, Any]
    _problem: _Problem = field(repr=False)
    _best_x: np.ndarray = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data summary (JSON-ready)."""
        return {"law": self.law, "seed": self.seed,
                "estimates": dict(self.estimates), "stderr": dict(self.stderr),
                "stderr_iid": dict(self.stderr_iid), "stderr_hac": dict(self.stderr_hac),
                "stderr_roughness": dict(self.stderr_roughness), "cost_jitter": self.cost_jitter,
                "rel_stderr_pct": {k: 100.0 * self.stderr[k] / abs(v) if v else math.nan
                                   for k, v in self.estimates.items()},
                "initial": dict(self.initial), "bounds": {k: list(v) for k, v in self.bounds.items()},
                "at_bound": list(self.at_bound), "rms": dict(self.rms), "rms_pct_of_step": dict(self.rms_pct),
                "sigma": dict(self.sigma), "cost": self.cost, "reduced_chi2": self.reduced_chi2,
                "n_residuals": self.n_residuals, "n_simulations": self.n_simulations,
                "n_simulator_calls": self.n_calls, "wall_s": self.wall_s, "sim_wall_s": self.sim_wall_s,
                "correlation": self.correlation.tolist(), "rank_deficient": self.rank_deficient,
                "stages": dict(self.stages)}

    def to_toml(self, source: str = "", problems: Sequence[str] = ()) -> str:
        """The fitted parameter set as TOML (loadable by :func:`pamtune.load_params`), with a
        ``[fit]`` table of the estimates, standard errors and fit errors, and a
        ``[fit.verdict]`` (``trusted = false``, ``problems``) when ``problems`` are given."""
        from ..io import dumps_toml

        fit: dict[str, Any] = {"kind": "dynamic", "source": source, "law": self.law,
                               "rms_position": self.rms["position"], "rms_pct_of_step": self.rms_pct["all"],
                               "reduced_chi2": self.reduced_chi2, "n_simulations": self.n_simulations,
                               "stderr": dict(self.stderr)}
        if problems:
            fit["verdict"] = {"trusted": False, "problems": list(problems)}
        return self.params.to_toml().rstrip("\n") + "\n\n" + dumps_toml({"fit": fit})

    def write_toml(self, path: str | Path, source: str = "", problems: Sequence[str] = ()) -> Path:
        """Write :meth:`to_toml` to ``path``; returns the path."""
        p = Path(path)
        p.write_text(self.to_toml(source, problems))
        return p

    def plot(self, path: str | Path | None = None):
        """Measured vs fitted position (and pressure) of every experiment.

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        pr = self._problem
        recs, _ = pr.simulate(pr.to_theta(self._best_x)[None])
        preds = pr.predictions(recs[0])
        E = len(pr.experiments)
        rows = 2 if pr.use_pressure else 1
        fig, axes = plt.subplots(rows, E, figsize=(4.2 * E + 0.5, 3.0 * rows + 0.6), squeeze=False, sharex="col")
        unit = self.params.measurement_unit
        for e, (ex, (y, pg)) in enumerate(zip(pr.experiments, preds)):
            ax = axes[0, e]
            ax.plot(ex.t, ex.position, ".", ms=1.5, color="0.55", label="measured")
            ax.plot(ex.t, y, "-", lw=1.2, color="C3", label="fitted model")
            ax.plot(ex.t, ex.setpoint, "k--", lw=0.7, label="set-point")
            ax.set_title(f"experiment {ex.name}: rms {self.rms_pct.get(ex.name, math.nan):.2f} % of step", fontsize=9)
            ax.set_ylabel(f"position [{unit}]")
            ax.grid(alpha=0.3)
            if e == 0:
                ax.legend(fontsize=7)
            if pr.use_pressure:
                ax = axes[1, e]
                ax.plot(ex.t, ex.pressure / 1e5, ".", ms=1.5, color="0.55")
                ax.plot(ex.t, pg / 1e5, "-", lw=1.2, color="C3")
                ax.set_ylabel("gauge pressure [bar]")
                ax.grid(alpha=0.3)
            axes[-1, e].set_xlabel("time [s]")
        fig.suptitle(f"dynamic fit ({self.law}): " + ", ".join(
            f"{k.split('.')[-1]}={v:.4g}" for k, v in self.estimates.items()), fontsize=8)
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=110)
            plt.close(fig)
        return fig


def _lm_batched(pr: _Problem, x0: np.ndarray, *, max_iter: int, fd_step: float, lambdas: np.ndarray,
                progress: Callable[[str], None] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Levenberg-Marquardt from several starts at once, every Jacobian and every trial set one
    simulator call. Coordinates are the unit-cube ``x``; returns the final ``x``, residuals and
    costs of every start and the number of iterations."""
    S, p = x0.shape
    x = x0.copy()
    R, cost = pr.evaluate(x)
    mu = np.full(S, 1e-2)          # relative LM damping per start
    active = np.isfinite(cost)
    it = 0
    for it in range(1, max_iter + 1):
        idx = np.nonzero(active)[0]
        if idx.size == 0:
            break
        # central-difference Jacobians of every active start: one batch
        h = np.full(p, fd_step)
        pts = []
        for s in idx:
            for j in range(p):
                for sgn in (1.0, -1.0):
                    xp = x[s].copy()
                    xp[j] = xp[j] + sgn * h[j]
                    pts.append(xp)
        pts = np.array(pts)
        # keep the perturbed points inside [0, 1]: one-sided where needed
        Rp, cp = pr.evaluate(np.clip(pts, 0.0, 1.0))
        Rp = Rp.reshape(idx.size, p, 2, -1)
        cp = cp.reshape(idx.size, p, 2)
        xc = np.clip(pts, 0.0, 1.0).reshape(idx.size, p, 2, p)
        trials, owner = [], []
        J_all = {}
        for a, s in enumerate(idx):
            J = np.empty((R.shape[1], p))
            for j in range(p):
                hp = xc[a, j, 0, j] - x[s, j]
                hm = x[s, j] - xc[a, j, 1, j]
                okp, okm = np.isfinite(cp[a, j, 0]) and hp > 0, np.isfinite(cp[a, j, 1]) and hm > 0
                if okp and okm:
                    J[:, j] = (Rp[a, j, 0] - Rp[a, j, 1]) / (hp + hm)
                elif okp:
                    J[:, j] = (Rp[a, j, 0] - R[s]) / hp
                elif okm:
                    J[:, j] = (R[s] - Rp[a, j, 1]) / hm
                else:
                    J[:, j] = 0.0
            J_all[s] = J
            A = J.T @ J
            g = J.T @ R[s]
            dA = np.diag(np.diag(A)) + 1e-12 * np.eye(p) * max(np.trace(A), 1e-300)
            for lam in lambdas * mu[s]:
                try:
                    step = -np.linalg.solve(A + lam * dA, g)
                except np.linalg.LinAlgError:
                    continue
                trials.append(np.clip(x[s] + step, 0.0, 1.0))
                owner.append((s, lam))
        if not trials:
            break
        Rt, ct = pr.evaluate(np.array(trials))
        for s in idx:
            mine = [k for k, (o, _l) in enumerate(owner) if o == s]
            if not mine:
                active[s] = False
                continue
            k = min(mine, key=lambda kk: ct[kk])
            if ct[k] < cost[s]:
                gain = (cost[s] - ct[k]) / max(cost[s], 1e-300)
                dx = np.max(np.abs(np.array(trials[k]) - x[s]))
                x[s], R[s], cost[s] = trials[k], Rt[k], ct[k]
                mu[s] = max(owner[k][1] / 3.0, 1e-8)
                if gain < 1e-7 or dx < 1e-6:
                    active[s] = False
            else:
                mu[s] *= 30.0
                if mu[s] > 1e6:
                    active[s] = False
        if progress is not None:
            progress(f"LM iteration {it}: best cost {np.min(cost):.6g}")
    return x, R, cost, it


def fit_dynamic(recordings: Recording | Sequence[Recording] | str | Path, params: ParameterSet | str,
                fit: Sequence[str] = ("valve.sonic_conductance_m3_per_s_pa", "valve.critical_pressure_ratio",
                                      "muscle.damping_n_s_per_m"), *,
                law: str | None = None, seed: int = 0, gains: Mapping[str, float] | None = None,
                bounds: Mapping[str, tuple[float, float]] | None = None, noise_std: float | None = None,
                pressure_noise_std: float | None = None, use_pressure: bool = True,
                window_s: float | None = None, loop_noise_samples: int = 0, hac_lag_s: float | None = None,
                n_rough: int | None = None, n_global: int | None = None, n_starts: int = 3, max_iter: int = 25,
                fd_step: float = 0.02,
                threads: int | None = None, backend: str | None = None,
                progress: Callable[[str], None] | None = None) -> DynamicFit:
    """Fit plant parameters to recorded closed-loop step responses.

    Parameters
    ----------
    recordings : Recording, list of Recording, or path
        The measured step responses (see :func:`load_recording`).
    params : ParameterSet or str
        The system as configured: every field not fitted is held at its value; the fitted ones
        start there and are searched within :func:`default_bounds` (or ``bounds``).
    fit : sequence of str
        Fields to identify (keys of :data:`FITTABLE`). With ``law="empirical"`` fit
        ``valve.empirical_m_max_kg_per_s`` and ``valve.empirical_s`` (only ``s + f`` is
        identifiable: ``valve.empirical_f`` stays fixed).
    law : {"iso6358", "empirical"}, optional
        Valve flow law (default: the parameter set's ``valve.law``).
    seed : int
        Seed of the global Latin-hypercube stage (the only random element).
    gains : mapping, optional
        ``kp``/``ki``/``kd`` overriding the recording's metadata and the config's ``[controller]``.
    bounds : mapping, optional
        ``key -> (lo, hi)`` search bounds (SI).
    noise_std, pressure_noise_std : float, optional
        Measurement noise RMS used as residual weights (default: the recording's metadata, else
        estimated from second differences of the recorded signal).
    use_pressure : bool
        Include the pressure residuals when every experiment has a pressure column.
    window_s : float, optional
        Fit only the samples up to ``window_s`` after each step (default: the whole record).
        A PWM-driven loop often ends in a small limit cycle or valve chatter whose phase depends
        chaotically on every parameter; its samples make the cost surface rough without adding
        information about the valves, so a window over the transient (rise, overshoot,
        settling) gives a smooth, better-conditioned fit.
    loop_noise_samples : int
        0: re-simulate with an ideal sensor. K > 0: the recording's controller saw the noisy
        sensor (as on a bench); re-simulate each candidate K times with sensor noise of the
        position noise RMS in the loop (common random numbers across candidates) and fit the
        average reading. Needed when the controller amplifies the noise (derivative gain at a
        fast rate): the noise-free loop then behaves differently from the recorded one. With
        K >= 2 the residuals are also weighted by the spread of the K realisations
        (``sqrt(sigma^2 + (1 + 1/K) v(t))``, computed at the best global candidate and twice more
        at the optimum, each time followed by a short LM polish), since the recorded run is one
        realisation and differs from their mean by more than the sensor noise.
    n_global : int, optional
        Latin-hypercube candidates (default ``max(32, 16 p)``).
    hac_lag_s : float, optional
        Correlation time of the residuals for the Newey-West standard errors (default three
        PWM periods; 0 gives White's heteroscedasticity-robust errors).
    n_rough : int, optional
        Points of the roughness probe (default ``max(20, 2 (p+1)(p+2))``; 0 skips it and
        ``stderr`` is the Newey-West part only).
    n_starts : int
        Local (LM) starts from the best global candidates, advanced together.
    max_iter : int
        LM iterations.
    fd_step : float
        Central-difference step in the unit-cube coordinates of the bounds (0.02 of a factor-25
        log range is 6 %). Deliberately large: PWM switching events make the residuals
        piecewise smooth at the sub-percent scale, and a step that spans many such events gives
        the derivative of the trend rather than of the jitter.
    threads, backend : optional
        Simulator options.
    progress : callable, optional
        Called with a status line after each stage / iteration.

    Returns
    -------
    DynamicFit
    """
    t_start = time.perf_counter()
    p0 = load_params(params) if isinstance(params, str) else params
    if isinstance(recordings, (str, Path)):
        recordings = [load_recording(recordings, unit=p0.measurement_unit)]
    elif isinstance(recordings, Recording):
        recordings = [recordings]
    recordings = list(recordings)
    if not recordings:
        raise ConfigError("recordings", recordings, "at least one recording")
    law = law or p0["valve.law"]
    if law not in _LAW_FIELDS:
        raise ConfigError("--law", law, "iso6358 or empirical")
    if law != p0["valve.law"]:
        p0 = p0.replace({"valve.law": law})
    keys = list(dict.fromkeys(fit))
    if not keys:
        raise ConfigError("--fit", "", "at least one parameter among " + ", ".join(FITTABLE))
    for k in keys:
        if k == "valve.empirical_f":
            raise ConfigError("--fit", k, "valve.empirical_s (only s + f is identifiable; hold f fixed)")
        if k not in FITTABLE:
            raise ConfigError("--fit", k, "fields among " + ", ".join(FITTABLE))
        if k.startswith("load.") and FIELD_BY_KEY[k].doc.split(":")[0] != p0["load.type"].replace("_", "-"):
            raise ConfigError("--fit", k, f"a field of the configured load '{p0['load.type']}'")
        other = "empirical" if law == "iso6358" else "iso6358"
        if k in _LAW_FIELDS[other]:
            raise ConfigError("--fit", k, f"a field of the '{law}' valve law (or pass --law {other})")
    for rec in recordings:
        if rec.unit != p0.measurement_unit:
            raise DataError(f"{rec.source}: position in {rec.unit} but the '{p0['load.type']}' load's output is in "
                            f"{p0.measurement_unit}")
    exps = [e for r in recordings for e in r.experiments]
    egains = [_gains_for(e, p0, gains) for e in exps]
    # noise levels (weights)
    def _sig(name: str, given: float | None, get: Callable[[Experiment], np.ndarray]) -> tuple[float, str]:
        if given is not None:
            if not (given > 0 and math.isfinite(given)):
                raise ConfigError(name, given, "a positive noise RMS")
            return float(given), "given"
        metas = [r.meta.get(name) for r in recordings]
        if all(m is not None and m > 0 for m in metas):
            return float(np.sqrt(np.mean(np.square(metas)))), "metadata"
        est = float(np.median([_noise_estimate(get(e)) for e in exps]))
        return (est if est > 0 else 0.0), "estimated"

    sy, sy_src = _sig("position_noise_std", noise_std, lambda e: e.position)
    steps = np.array([e.step_size for e in exps])
    if sy <= 0:  # noise-free (or quantised) recording: weight by a tiny fraction of the step
        sy, sy_src = 1e-6 * float(np.mean(steps)) if np.mean(steps) > 0 else 1e-9, "floor (noise-free record)"
    has_p = use_pressure and all(r.has_pressure for r in recordings)
    sp, sp_src = (None, "unused")
    if has_p:
        sp, sp_src = _sig("pressure_noise_std", pressure_noise_std, lambda e: e.pressure)
        if sp <= 0:
            sp, sp_src = 1.0, "floor (noise-free record)"
    dt = float(p0["simulation.dt_s"])
    rec_dt = min(float(np.median(np.diff(e.t))) for e in exps)
    record_every = int(max(1, min(10, round(rec_dt / dt))))
    iy = np.array([np.nan if abs(e.initial_y - _default_y0(p0)) <= 1e-12 + 1e-9 * abs(e.initial_y) else e.initial_y
                   for e in exps])
    duration = max(e.duration_s for e in exps) + 2 * dt
    theta0 = np.array([float(p0[k]) for k in keys])
    bnds = {k: tuple(map(float, (bounds or {}).get(k, default_bounds(k, float(p0[k]))))) for k in keys}
    lo = np.array([bnds[k][0] for k in keys])
    hi = np.array([bnds[k][1] for k in keys])
    scale = [FITTABLE[k] for k in keys]
    for j, k in enumerate(keys):
        if not lo[j] < hi[j]:
            raise ConfigError(f"bounds {k}", bnds[k], "LO < HI")
        if scale[j] == "log" and lo[j] <= 0:
            raise ConfigError(f"bounds {k}", bnds[k], "positive bounds (the field is searched on a log scale)")
    if window_s is not None and not (window_s > 0 and math.isfinite(window_s)):
        raise ConfigError("--window", window_s, "a positive duration in seconds")
    masks = [np.ones(e.t.size, bool) if window_s is None else (e.t <= e.step_time_s + window_s) for e in exps]
    for e, m in zip(exps, masks):
        if m.sum() < 3:
            raise ConfigError("--window", window_s, f"a window holding samples of experiment {e.name!r}")
    pr = _Problem(p0, exps, keys, scale, lo, hi, sy, sp, egains, iy, duration, record_every, has_p,
                  threads=threads, backend=backend, masks=masks,
                  loop_noise=sy if loop_noise_samples > 0 and sy_src != "floor (noise-free record)" else 0.0,
                  noise_samples=max(1, int(loop_noise_samples)), noise_seed=int(seed) + 1)
    p = len(keys)
    if hac_lag_s is None:
        hac_lag_s = 3.0 / float(p0["pwm.frequency_hz"]) if float(p0["pwm.frequency_hz"]) > 0 else 0.03
    if not (hac_lag_s >= 0 and math.isfinite(hac_lag_s)):
        raise ConfigError("hac_lag_s", hac_lag_s, "a non-negative duration in seconds")
    hac_lag = int(round(hac_lag_s / rec_dt))
    n_rough = int(max(20, 2 * (p + 1) * (p + 2)) if n_rough is None else n_rough)
    # ---- stage 1: global Latin hypercube (one call), plus the configured values
    from scipy.stats import qmc

    n_glob = int(n_global if n_global is not None else max(32, 16 * p))
    X = qmc.LatinHypercube(d=p, seed=np.random.default_rng(seed)).random(n_glob)
    x_cfg = np.clip(pr.to_x(np.clip(theta0, lo, hi)), 0.0, 1.0)
    X = np.vstack([x_cfg[None], X])
    _, cost_g = pr.evaluate(X)
    order = np.argsort(cost_g)
    n_ok = int(np.sum(np.isfinite(cost_g)))
    if n_ok == 0:
        raise ConfigError("params", p0.name, "a configuration for which the recording can be re-simulated "
                          "(every global candidate diverged)")
    if progress is not None:
        progress(f"global: {X.shape[0]} candidates, best cost {cost_g[order[0]]:.6g}")
    starts = X[order[:max(1, min(n_starts, n_ok))]]
    sims_global = pr.n_sims
    # ---- stage 2: batched LM from the best starts
    lambdas = np.array([1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0])
    reweight = pr.loop_noise > 0 and pr.noise_samples >= 2
    if reweight:   # weights from the realisation spread at the best global candidate
        pr.set_spread_weights(pr.to_theta(starts[0]))
    xs, Rs, cs, iters = _lm_batched(pr, starts, max_iter=max_iter, fd_step=fd_step, lambdas=lambdas,
                                    progress=progress)
    b = int(np.argmin(cs))
    xb, Rb, cb = xs[b], Rs[b], float(cs[b])
    for _ in range(2 if reweight else 0):   # re-weight at the optimum, polish
        pr.set_spread_weights(pr.to_theta(xb))
        xs2, Rs2, cs2, it2 = _lm_batched(pr, xb[None], max_iter=max(5, max_iter // 3), fd_step=fd_step,
                                         lambdas=lambdas, progress=progress)
        iters += it2
        xb, Rb, cb = xs2[0], Rs2[0], float(cs2[0])
    # ---- stage 3: Jacobian at the optimum (one call) and standard errors
    J = _jacobian(pr, xb, Rb, fd_step)
    theta = pr.to_theta(xb)
    N = Rb.size
    dof = max(N - p, 1)
    chi2 = float(np.sum(Rb * Rb) / dof)
    # relative sensitivities d r / d ln(theta): columns of comparable size, so the (pseudo)inverse
    # does not drop the parameters with small absolute values
    ref = np.where(theta != 0, np.abs(theta), 1.0)
    Jr = J / pr.dtheta_dx(theta)[None, :] * ref[None, :]
    finite_j = bool(np.all(np.isfinite(Jr)))
    sv = np.linalg.svd(Jr, compute_uv=False) if finite_j else np.zeros(0)
    rank_def = bool(sv.size == 0 or sv.min() <= sv.max() * 1e-8)
    if finite_j:
        bread = np.linalg.pinv(Jr.T @ Jr)
        cov_iid = chi2 * bread * np.outer(ref, ref)
        meat = _hac_meat(Jr, Rb, pr.segment_lengths(), hac_lag)
        cov = (bread @ meat @ bread) * np.outer(ref, ref)
    else:
        cov = cov_iid = np.full((p, p), np.nan)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    se_iid = np.sqrt(np.clip(np.diag(cov_iid), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    # ---- roughness of the cost surface (one call): PWM switching makes the cost piecewise
    # smooth; the minimiser can land anywhere the smooth trend is within the jitter of its minimum
    se_rough, jitter = (np.full(p, np.nan), math.nan)
    if finite_j and n_rough > 0:
        se_rough, jitter = _roughness_stderr(pr, xb, J, fd_step * ROUGH_BOX, n_rough, seed)
        se_rough = se_rough * np.abs(pr.dtheta_dx(theta))
    se_total = np.sqrt(se ** 2 + np.nan_to_num(se_rough) ** 2)
    estimates = {k: float(v) for k, v in zip(keys, theta)}
    fitted = p0.replace(estimates)
    at_bound = [k for j, k in enumerate(keys) if xb[j] <= 1e-4 or xb[j] >= 1 - 1e-4]
    # ---- fit errors
    recs, _ = pr.simulate(theta[None])
    preds = pr.predictions(recs[0])
    err_all = np.concatenate([(y - e.position)[m] for (y, _pg), e, m in zip(preds, exps, masks)])
    err_rec = np.concatenate([y - e.position for (y, _pg), e in zip(preds, exps)])
    rms = {"position": float(np.sqrt(np.mean(err_all ** 2))),
           "position_whole_record": float(np.sqrt(np.mean(err_rec ** 2)))}
    rms_pct: dict[str, float] = {}
    for (y, _pg), e, m in zip(preds, exps, masks):
        rms_pct[e.name] = (100.0 * float(np.sqrt(np.mean((y - e.position)[m] ** 2))) / e.step_size
                           if e.step_size else math.nan)
    rms_pct["all"] = 100.0 * rms["position"] / float(np.mean(steps)) if np.mean(steps) > 0 else math.nan
    if has_p:
        perr = np.concatenate([(pg - e.pressure)[m] for (_y, pg), e, m in zip(preds, exps, masks)])
        rms["pressure_pa"] = float(np.sqrt(np.mean(perr ** 2)))
    wall = time.perf_counter() - t_start
    return DynamicFit(
        params=fitted, estimates=estimates, stderr={k: float(s) for k, s in zip(keys, se_total)},
        stderr_iid={k: float(s) for k, s in zip(keys, se_iid)},
        stderr_hac={k: float(s) for k, s in zip(keys, se)},
        stderr_roughness={k: float(s) for k, s in zip(keys, se_rough)}, cost_jitter=float(jitter),
        initial={k: float(v) for k, v in zip(keys, theta0)}, bounds=bnds, at_bound=at_bound, rms=rms,
        rms_pct=rms_pct,
        sigma={"position": sy, "position_source": sy_src, "pressure_pa": sp, "pressure_source": sp_src},
        cost=cb, reduced_chi2=chi2, n_residuals=N, n_simulations=pr.n_sims, n_calls=pr.n_calls, wall_s=wall,
        sim_wall_s=pr.sim_wall_s, law=law, seed=seed, correlation=corr, rank_deficient=rank_def,
        stages={"global_candidates": int(X.shape[0]), "global_simulations": sims_global,
                "global_best_cost": float(cost_g[order[0]]), "lm_starts": int(starts.shape[0]),
                "lm_iterations": iters, "start_costs": [float(c) for c in cs],
                "experiments": len(exps), "record_every_steps": record_every, "window_s": window_s,
                "hac_lag_samples": hac_lag},
        _problem=pr, _best_x=xb)


def _default_y0(p: ParameterSet) -> float:
    """The parameter set's own initial output (m or deg)."""
    return float(p["load.initial_position_m"] if p["load.type"] == "mass_spring" else p["load.initial_angle_deg"])


def _jacobian(pr: _Problem, x: np.ndarray, R: np.ndarray, h: float) -> np.ndarray:
    """Central-difference Jacobian ``dR/dx`` at ``x`` (one simulator call)."""
    p = x.size
    pts = []
    for j in range(p):
        for sgn in (1.0, -1.0):
            xp = x.copy()
            xp[j] = min(max(xp[j] + sgn * h, 0.0), 1.0)
            pts.append(xp)
    pts = np.array(pts)
    Rp, cp = pr.evaluate(pts)
    J = np.empty((R.size, p))
    for j in range(p):
        hp, hm = pts[2 * j, j] - x[j], x[j] - pts[2 * j + 1, j]
        okp, okm = np.isfinite(cp[2 * j]) and hp > 0, np.isfinite(cp[2 * j + 1]) and hm > 0
        if okp and okm:
            J[:, j] = (Rp[2 * j] - Rp[2 * j + 1]) / (hp + hm)
        elif okp:
            J[:, j] = (Rp[2 * j] - R) / hp
        elif okm:
            J[:, j] = (R - Rp[2 * j + 1]) / hm
        else:
            J[:, j] = np.nan
    return J
