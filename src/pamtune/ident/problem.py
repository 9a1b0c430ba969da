"""The dynamic-fit problem: which fields can be fitted (:data:`FITTABLE`), their default bounds,
and :class:`_Problem` (unit-cube coordinates, batched residuals of candidate parameter sets)."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..params import ParameterSet
from ..params.spec import FIELD_BY_KEY
from .recording import Experiment
from .simulation import simulate_experiments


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
        from ..sim import instance_seeds
        base = instance_seeds(self.noise_seed, K_ * E)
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
