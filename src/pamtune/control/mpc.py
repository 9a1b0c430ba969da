"""Model-predictive control: MPPI (sampling-based) with pamtune's batched stepper as its model.

>>> from pamtune.control.mpc import MPPI, run_mpc
>>> r = run_mpc("regulator-dmsp10", duration_s=1.0, horizon_s=0.3, samples=128)
>>> r.metrics["iae"], r.metrics["overshoot_pct"], r.metrics["valve_switches_per_s"], r.step_ms

Why sampling-based (issue 15, item 1; measured figures in docs/mpc.md)
    The plants are stiff, switched and non-smooth: PWM valves toggling inside a step, dead times
    of 44/96 ms, regulator dead band and saturation, hysteresis. A gradient NMPC (do-mpc/CasADi,
    IPOPT) needs a smooth reduced model (PWM averaged to a duty, dead times as Pade states, the
    hysteresis dropped) and its cost per step is one IPOPT solve of a collocated NLP; MPPI needs
    only forward simulation, which pamtune already has compiled and batched, on the *same* model
    the tuner and the benchmarks use, and its cost is known in advance: ``samples x horizon /
    dt`` instance-steps per control step.

Algorithm (Williams et al., "Information-theoretic MPC", 2017), per control step
    1. the plant's current state (:class:`pamtune.sim.stepper.StepperState`: states, valve PWM
       phase, regulator lags, dead-time buffers, clock) is copied into ``samples`` lanes of a
       model stepper (sensor noise off);
    2. lane ``k`` runs the command sequence ``clip(U_nom + eps_k)`` over the horizon (``eps``
       Gaussian, ``sigma`` x half the command range, independent per period); lane 0 runs ``U_nom``
       itself, lanes 1 and 2 the constant extremes;
    3. cost ``J_k`` = the IAE over the horizon (the simulator's definition) + ``switch_penalty``
       x valve transitions + ``terminal_s`` x the final absolute error; a lane that leaves the
       plant's valid domain costs infinity;
    4. ``U_nom <- sum_k w_k U_k``, ``w_k ~ exp(-(J_k - J_min) / (temperature (J_med - J_min)))``
       (the temperature relative to the spread of the costs, so it needs no scaling);
    5. the first command is applied for one control period, ``U_nom`` is shifted for the next.

State feedback: ``act`` reads the plant's full state, as a simulation can give it; on a bench it
needs a state estimator (not built). The model is the nominal parameter set unless ``inputs``
(per-instance fields) say otherwise, so ``run_mpc(..., plant_inputs=...)`` measures robustness to
a plant that differs from the model.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError


@dataclass
class MPCResult:
    """A closed-loop MPC run: ``metrics`` as :func:`pamtune.plants.simulate_batch` reports them
    (one instance: ``iae``, ``overshoot_pct``, ``t_settle``, ``t98``, ... and
    ``valve_switches_per_s``), the trajectory at the control periods (``t``, ``y``, ``u``,
    ``setpoint``), and the compute per control step [ms] (``step_ms``: median, ``step_ms_p95``,
    ``step_ms_max``; process CPU time of one thread)."""

    metrics: dict[str, float]
    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    setpoint: np.ndarray
    step_ms: float
    step_ms_p95: float
    step_ms_max: float
    control_period_s: float
    instance_steps_per_step: int
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def fits_30hz(self) -> bool:
        """The 95th percentile of the compute per step within a 30 Hz loop's period (33.3 ms)."""
        return self.step_ms_p95 <= 1000.0 / 30.0


class MPPI:
    """Model-predictive path-integral control on :class:`pamtune.sim.stepper.Stepper`.

    Parameters
    ----------
    params : parameter set of any plant (name, file, loaded set)
    horizon_s : float
        Prediction horizon [s] (rounded to whole control periods).
    samples : int
        Rollouts per control step (K).
    control_period_s : float
        The MPC's control period [s] (a multiple of the set's controller sample).
    sigma : float
        Exploration noise, a fraction of half the command range.
    temperature : float
        MPPI temperature relative to the spread of the rollout costs (> 0).
    switch_penalty : float
        Cost per valve open/close transition (IAE units, output x s).
    terminal_s : float
        Weight [s] of the final absolute error (a tail the horizon does not see).
    u_bounds : (float, float), optional
        Command range (default :func:`pamtune.sim.stepper.acting_bounds`: the range that acts).
    seed : int
        Exploration noise seed.
    inputs : mapping, optional
        Per-instance fields of the model (scalars; default the set's values).
    plant : optional
        The plant of an unregistered plant's file.
    """

    def __init__(self, params: Any = "thesis-table1", *, horizon_s: float = 0.3, samples: int = 128,
                 control_period_s: float = 0.01, sigma: float = 0.5, temperature: float = 0.05,
                 switch_penalty: float = 0.0, terminal_s: float = 0.0, u_bounds: tuple[float, float] | None = None,
                 seed: int = 0, inputs: Mapping[str, Any] | None = None, plant: Any = None) -> None:
        from ..plants import load
        from ..sim.stepper import Stepper

        if int(samples) < 4:
            raise ConfigError("samples", samples, "an integer >= 4 (rollouts per control step)")
        for name, v in (("sigma", sigma), ("temperature", temperature)):
            if not (float(v) > 0):
                raise ConfigError(name, v, "a number > 0")
        for name, v in (("switch_penalty", switch_penalty), ("terminal_s", terminal_s)):
            if not (float(v) >= 0):
                raise ConfigError(name, v, "a number >= 0")
        self.params = load(params, plant=plant)
        self.K = int(samples)
        self.model = Stepper(self.params, n=self.K, plant=plant, control_period_s=control_period_s,
                             inputs={k: np.full(self.K, float(v)) for k, v in (inputs or {}).items()},
                             u_bounds=u_bounds)
        self.control_period_s = self.model.control_period_s
        self.H = max(1, int(round(float(horizon_s) / self.control_period_s)))
        if not (float(horizon_s) > 0):
            raise ConfigError("horizon_s", horizon_s, "a positive horizon in seconds")
        if u_bounds is None:
            from ..sim.stepper import acting_bounds

            u_bounds = acting_bounds(self.model)
        self.lo, self.hi = float(u_bounds[0]), float(u_bounds[1])
        self.sigma = float(sigma) * 0.5 * (self.hi - self.lo)
        self.temperature = float(temperature)
        self.switch_penalty = float(switch_penalty)
        self.terminal_s = float(terminal_s)
        self.rng = np.random.default_rng(seed)
        self._noise_row = self.model._c.rows["p:sensor_noise_std"]
        self.reset()

    @property
    def instance_steps_per_step(self) -> int:
        """Simulated instance-steps per control step: ``samples x horizon periods x steps``."""
        return self.K * self.H * self.model.steps_per_period

    def reset(self) -> None:
        """Forget the warm start (the nominal sequence starts at the middle of the range, or 0)."""
        mid = 0.0 if self.lo <= 0.0 <= self.hi else 0.5 * (self.lo + self.hi)
        self.U = np.full(self.H, mid)

    def act(self, state: Any) -> float:
        """The command for the next control period from the plant's state: a
        :class:`~pamtune.sim.stepper.StepperState` of one lane, or a one-lane
        :class:`~pamtune.sim.stepper.Stepper` (its current state)."""
        from ..sim.stepper import Stepper, StepperState

        if isinstance(state, Stepper):
            state = state.get_state([0])
        if not isinstance(state, StepperState) or state.n != 1:
            raise ConfigError("state", type(state).__name__, "a one-lane StepperState or Stepper (full state feedback)")
        m = self.model
        m.set_state(state.take(np.zeros(self.K, dtype=np.int64)))
        m.W[self._noise_row, :] = 0.0          # the model predicts without sensor noise
        eps = self.rng.normal(0.0, self.sigma, size=(self.H, self.K))
        eps[:, 0] = 0.0
        U = np.clip(self.U[:, None] + eps, self.lo, self.hi)
        U[:, 1], U[:, 2] = self.lo, self.hi
        iae0 = m.row("iae").copy()
        sw0 = m.row("valve_switches").copy()
        m.advance(U, record=False)
        J = m.row("iae") - iae0 + self.switch_penalty * (m.row("valve_switches") - sw0)
        if self.terminal_s > 0:   # the model's (noise-free) measured output against the set-point
            R = m._c.rows
            W = m.W[:, :self.K]
            sp = np.where(W[R["s:t"]] >= W[R["p:scenario_step_time_s"]], W[R["p:scenario_setpoint"]], W[R["s:y0"]])
            J = J + self.terminal_s * np.abs(sp - m.row("y_measured"))
        J = np.where((m.row("status") == 0.0) & np.isfinite(J), J, np.inf)
        if not np.any(np.isfinite(J)):
            u0 = float(self.U[0])
        else:
            jmin = float(np.min(J))
            spread = float(np.median(J[np.isfinite(J)])) - jmin
            w = np.exp(-(J - jmin) / (self.temperature * spread)) if spread > 0 else (J == jmin) * 1.0
            w = np.where(np.isfinite(w), w, 0.0)
            self.U = (U * w[None, :]).sum(axis=1) / w.sum()
            u0 = float(self.U[0])
        self.U = np.concatenate([self.U[1:], self.U[-1:]])
        return u0


def run_mpc(params: Any = "thesis-table1", *, duration_s: float | None = None, plant_inputs: Mapping[str, Any] | None = None,
            seed: int | None = None, plant: Any = None, progress: bool = False, **mppi: Any) -> MPCResult:
    """Run MPPI in closed loop on one instance of ``params``' plant and measure it.

    The plant is a one-lane :class:`~pamtune.sim.stepper.Stepper` of the set (its sensor noise,
    dead times, PWM, ...; ``plant_inputs``: per-instance fields that differ from the model's, e.g.
    ``{"load.mass_kg": 1.2}``), run for ``duration_s`` (default the set's duration, rounded to
    whole control periods); its metrics are the simulator's (``Stepper.batch_result``), so the IAE
    is computed exactly as :func:`pamtune.plants.simulate_batch` computes it. ``mppi``: the
    :class:`MPPI` options (``horizon_s``, ``samples``, ``control_period_s``, ...).
    """
    from ..plants import load
    from ..sim.stepper import Stepper

    p = load(params, plant=plant)
    ctl = MPPI(p, plant=plant, **mppi)
    true = Stepper(p, n=1, plant=plant, control_period_s=ctl.control_period_s, seed=seed,
                   inputs={k: [float(v)] for k, v in (plant_inputs or {}).items()}, u_bounds=(ctl.lo, ctl.hi))
    dur = float(p["scenario.duration_s"] if duration_s is None else duration_s)
    n = max(1, int(round(dur / ctl.control_period_s)))
    ts, ys, us, sps, cpu = (np.empty(n) for _ in range(5))
    for k in range(n):
        c0 = time.thread_time()
        u = ctl.act(true.get_state([0]))
        cpu[k] = time.thread_time() - c0
        o = true.step(u)
        ts[k], ys[k], us[k], sps[k] = o["t"][0], o["y"][0], o["u"][0], o["setpoint"][0]
        if progress and (k % max(1, n // 10) == 0):
            print(f"mpc: {k}/{n} periods, {1e3 * np.median(cpu[:k + 1]):.1f} ms/step", flush=True)
    b = true.batch_result()
    m = {k: float(np.asarray(v).reshape(-1)[0]) if np.ndim(v) else float(v) for k, v in b.metrics.items()}
    sw = true.metrics()
    m["valve_switches"] = float(sw["valve_switches"][0])
    m["valve_switches_per_s"] = float(sw["valve_switches_per_s"][0])
    ms = 1e3 * cpu
    settings = {"horizon_s": ctl.H * ctl.control_period_s, "samples": ctl.K, "control_period_s": ctl.control_period_s,
                "sigma": ctl.sigma, "temperature": ctl.temperature, "switch_penalty": ctl.switch_penalty,
                "terminal_s": ctl.terminal_s, "u_bounds": (ctl.lo, ctl.hi)}
    return MPCResult(m, ts, ys, us, sps, float(np.median(ms)), float(np.percentile(ms, 95)), float(ms.max()),
                     ctl.control_period_s, ctl.instance_steps_per_step, settings)


__all__ = ["MPPI", "run_mpc", "MPCResult"]
