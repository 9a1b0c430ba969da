"""Simulation of recorded experiments (batched, closed loop with the recording's gains) and
synthetic recordings made with the simulator (:func:`simulate_recording`)."""
from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError
from ..params import ParameterSet, load_params
from .recording import Experiment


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
    from ..sim import instance_seeds
    from ..sim import kernel as K
    from ..sim.backends import default_backend, get_backend
    from ..sim.pack import options, pack

    iy = np.asarray(initial_y, dtype=float)
    P = pack(params, inputs, n=iy.size, initial_y=iy)
    opts, dt = options(params, record_every=int(record_every), duration_s=duration_s)
    if seeds is None:
        seeds = instance_seeds(int(params["sensor.seed"] if seed is None else seed), P.shape[0])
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



def _default_y0(p: ParameterSet) -> float:
    """The parameter set's own initial output (m or deg)."""
    return float(p["load.initial_position_m"] if p["load.type"] == "mass_spring" else p["load.initial_angle_deg"])
