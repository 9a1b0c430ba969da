"""Gymnasium environments for every plant, backed by the batched stepper.

>>> import pamtune.envs
>>> env = pamtune.envs.make("thesis-table1")                 # a gymnasium.Env
>>> obs, info = env.reset(seed=0)
>>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
>>> venv = pamtune.envs.make_vec("regulator-dmsp10", num_envs=64)   # a gymnasium.vector.VectorEnv

``make_vec`` runs its ``num_envs`` sub-environments as the lanes of one compiled
:class:`pamtune.sim.stepper.Stepper` (one call per step for all of them), not as N Python envs.

Observation (``float32``; :attr:`PlantEnv.obs_names`)
    ``error`` = set-point - measured output (output units: m, deg), ``integral`` = the sum of
    the errors times the control period (as the PID's integral, including the current sample),
    ``derivative`` = (error - previous error) / period (0 at the first sample), ``y_measured``
    (the sensor: dead time, noise, quantisation of the set), ``setpoint``, then the plant's
    pressure(s) [Pa gauge, noise-free: a pressure transducer's reading]: ``pam-valves`` the chamber
    pressure, ``regulator-muscle``/``hysteretic-muscle`` the regulator's output, the pair both
    regulators' outputs, ``prescribed-pressure`` the applied pressure; none for a user plant
    unless ``pressures=`` names its signals.
Action
    ``Box(low, high, (1,))``: the plant's command ``u`` (:attr:`pamtune.sim.stepper.Stepper.u_low`
    ... ``u_high``): ``pam-valves`` the signed PWM duty (> 0 fill, < 0 exhaust), the regulator plants
    the regulator command as a fraction of full scale (``[0, output_limit]``: a negative command acts
    as 0), the pair the differential command around the co-contraction, ``prescribed-pressure`` the
    gauge pressure [Pa].
Reward
    ``-|e| dt`` integrated over the control period's simulation steps exactly as the simulator's
    IAE (``e`` = set-point - true output), so an episode's return is ``-IAE`` of the episode;
    minus ``switch_penalty`` per valve open/close transition (``pam-valves``). An episode ends
    (``terminated``) when the plant leaves its valid domain or its state is not finite; the reward of
    that step adds ``-|e| * (time left)``, the IAE of staying there.
Episodes
    ``episode_s`` long (default the set's ``scenario.duration_s``), the set-point active from the
    start (``step_time_s = 0``). ``setpoint_range=(lo, hi)`` draws each episode's set-point
    uniformly; ``robust=True`` (the config's ``[robust]`` table) or a ``[robust]``-style mapping
    draws each episode's plant from the table's Monte Carlo samples (``samples``, ``seed``,
    ``uncertainty``: loads, supply, ... as :func:`pamtune.sweep.robust.sample_uncertainty` draws
    them; ``noise_std`` sets the sensor noise). Everything random comes from the env's
    ``np_random`` (``reset(seed=...)``): the same seed gives the same episodes, noise included.
"""
from __future__ import annotations

import functools
import math
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError

#: Pressure signals observed per plant (stepper signal names).
PRESSURES = {"pam-valves": ("pressure_gauge_pa",), "regulator-muscle": ("reg_p",), "hysteretic-muscle": ("reg_p",),
             "antagonistic-pair": ("p1", "p2"), "prescribed-pressure": ("pressure_mean",)}
BASE_OBS = ["error", "integral", "derivative", "y_measured", "setpoint"]


def action_bounds(stepper) -> tuple[float, float]:
    """The range of commands that act on ``stepper``'s plant
    (:func:`pamtune.sim.stepper.acting_bounds`)."""
    from ..sim.stepper import acting_bounds

    return acting_bounds(stepper)


class _Lanes:
    """The episode logic over the lanes of one stepper (shared by the Env and the VectorEnv)."""

    def __init__(self, params: Any, num: int, *, control_period_s: float | None = None,
                 episode_s: float | None = None, setpoint_range: Sequence[float] | None = None,
                 robust: bool | Mapping[str, Any] | None = None, switch_penalty: float = 0.0,
                 pressures: Sequence[str] | None = None, plant: Any = None, **stepper_kw: Any) -> None:
        from .. import plants as PL
        from ..sim.stepper import Stepper

        p = PL.load(params, plant=plant)
        self.params = p.replace({"scenario.step_time_s": 0.0})
        if control_period_s is None:
            rate = float(p["controller.rate_hz"])
            control_period_s = max(1.0 / rate if rate > 0 else float(p["simulation.dt_s"]), 1e-3)
            dt = float(stepper_kw.get("dt_s") or p["simulation.dt_s"])
            control_period_s = round(control_period_s / dt) * dt
        self.st = Stepper(self.params, n=num, plant=plant, control_period_s=control_period_s, **stepper_kw)
        self.n = num
        self.Ts = self.st.control_period_s
        ep = float(p["scenario.duration_s"] if episode_s is None else episode_s)
        if not (ep > 0 and math.isfinite(ep)):
            raise ConfigError("episode_s", episode_s, "a positive duration in seconds")
        self.ep_steps = max(1, int(round(ep / self.Ts)))
        self.episode_s = self.ep_steps * self.Ts
        self.switch_penalty = float(switch_penalty)
        if not (self.switch_penalty >= 0):
            raise ConfigError("switch_penalty", switch_penalty, "a penalty >= 0 per valve transition")
        if setpoint_range is not None:
            lo, hi = (float(v) for v in setpoint_range)
            f = self.st.plant.field_by_key["scenario.setpoint"]
            if not (lo <= hi) or (f.lo is not None and lo < f.lo) or (f.hi is not None and hi > f.hi):
                raise ConfigError("setpoint_range", setpoint_range, f"(lo, hi) with lo <= hi inside [{f.lo}, {f.hi}] {f.unit}")
            self.sp_range = (lo, hi)
        else:
            self.sp_range = None
        self.samples: dict[str, np.ndarray] = {}
        self.noise_std = None
        if robust:
            from ..sweep.robust import sample_uncertainty

            tab = dict(getattr(p, "extra", {}).get("robust", {}) or {}) if robust is True else dict(robust)
            if robust is True and not tab:
                raise ConfigError("robust", True, f"a [robust] table in {getattr(p, 'source', p.name)}, or a mapping")
            unc = {k: (tuple(v) if isinstance(v, list) else v) for k, v in dict(tab.get("uncertainty", {})).items()}
            S = int(tab.get("samples", 32))
            self.samples = sample_uncertainty(unc, S, tab.get("seed", 0)) if unc else {}
            self.n_samples = S
            self.noise_std = tab.get("noise_std")
        self.pressures = list(PRESSURES.get(self.st.plant.name, ()) if pressures is None else pressures)
        for s in self.pressures:
            if s not in self.st.signals:
                raise ConfigError("pressures", s, "signals of the stepper: " + ", ".join(self.st.signals))
        self.obs_names = BASE_OBS + self.pressures
        self.u_bounds = action_bounds(self.st)
        self.integ = np.zeros(num)
        self.eprev = np.zeros(num)
        self.k = np.zeros(num, dtype=np.int64)
        self.iae0 = np.zeros(num)
        self.sw0 = np.zeros(num)
        self.obs = np.zeros((num, len(self.obs_names)), dtype=np.float32)

    def reset(self, idx: np.ndarray, rng: np.random.Generator) -> None:
        """New episodes on lanes ``idx``: draw the plant sample, set-point and noise seeds."""
        if idx.size == 0:
            return
        vals: dict[str, Any] = {}
        if self.samples:
            j = rng.integers(self.n_samples, size=idx.size)
            vals.update({k: v[j] for k, v in self.samples.items()})
        if self.sp_range is not None:
            vals["scenario.setpoint"] = rng.uniform(self.sp_range[0], self.sp_range[1], size=idx.size)
        if self.noise_std is not None:
            vals["sensor.noise_std"] = float(self.noise_std)
        self.st.seeds[idx] = rng.integers(0, 2**63 - 1, size=idx.size, dtype=np.int64).astype(np.uint64)
        if vals:
            self.st.set_fields(vals, idx)
        else:
            self.st.reset(lanes=idx)
        o = self.st.observe(idx)
        e = o["setpoint"] - o["y_measured"]
        self.integ[idx] = e * self.Ts
        self.eprev[idx] = e
        self.k[idx] = 0
        self.iae0[idx] = 0.0
        self.sw0[idx] = 0.0
        self.obs[idx] = self._features(o, e, np.zeros(idx.size), self.integ[idx])

    def _features(self, o: Mapping[str, np.ndarray], e, d, integ) -> np.ndarray:
        cols = [e, integ, d, o["y_measured"], o["setpoint"]] + [o[s] for s in self.pressures]
        return np.stack(cols, axis=1).astype(np.float32)

    def step(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        u = np.asarray(u, dtype=float).reshape(self.n)
        if not np.all(np.isfinite(u)):
            raise ConfigError("action", u.tolist(), "finite commands")
        o = self.st.step(np.clip(u, *self.u_bounds))
        e = o["setpoint"] - o["y_measured"]
        d = (e - self.eprev) / self.Ts
        self.integ += e * self.Ts
        self.eprev = e
        self.k += 1
        iae, sw = o["iae"], o["valve_switches"]
        reward = -(iae - self.iae0) - self.switch_penalty * (sw - self.sw0)
        self.iae0, self.sw0 = iae.copy(), sw.copy()
        terminated = o["status"] != 0.0
        truncated = (self.k >= self.ep_steps) & ~terminated
        left = np.maximum(self.ep_steps - self.k, 0) * self.Ts
        err_true = np.abs(o["setpoint"] - o["y"])
        reward = np.where(terminated, reward - np.where(np.isfinite(err_true), err_true, 0.0) * left, reward)
        self.obs = self._features(o, e, d, self.integ)
        self.obs = np.where(np.isfinite(self.obs), self.obs, 0.0).astype(np.float32)
        info = {"iae": iae, "valve_switches": sw, "y": o["y"], "t": o["t"]}
        return self.obs.copy(), reward, terminated, truncated, info


def _spaces(lanes: _Lanes):
    from gymnasium import spaces

    obs = spaces.Box(-np.inf, np.inf, shape=(len(lanes.obs_names),), dtype=np.float32)
    lo, hi = lanes.u_bounds
    act = spaces.Box(np.float32(lo), np.float32(hi), shape=(1,), dtype=np.float32)
    return obs, act


@functools.lru_cache(maxsize=None)
def _env_class():
    import gymnasium as gym

    class PlantEnv(gym.Env):
        """One plant as a :class:`gymnasium.Env` (see :mod:`pamtune.envs`)."""

        metadata = {"render_modes": []}

        def __init__(self, params: Any = "thesis-table1", **opts: Any) -> None:
            super().__init__()
            self._lanes = _Lanes(params, 1, **opts)
            self.observation_space, self.action_space = _spaces(self._lanes)
            self.obs_names = list(self._lanes.obs_names)
            self.stepper = self._lanes.st
            self.control_period_s = self._lanes.Ts
            self.episode_s = self._lanes.episode_s

        def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
            super().reset(seed=seed)
            self._lanes.reset(np.arange(1), self.np_random)
            return self._lanes.obs[0].copy(), {}

        def step(self, action):
            obs, r, term, trunc, info = self._lanes.step(np.asarray(action, dtype=float).reshape(1))
            return (obs[0], float(r[0]), bool(term[0]), bool(trunc[0]),
                    {k: float(v[0]) for k, v in info.items()})

    return PlantEnv


@functools.lru_cache(maxsize=None)
def _vec_class():
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space

    class PlantVecEnv(VectorEnv):
        """``num_envs`` episodes of one plant as the lanes of one stepper (:mod:`pamtune.envs`).

        ``autoreset_mode``: ``"next_step"`` (gymnasium's default: the step after an episode ends
        returns the new episode's first observation, reward 0) or ``"same_step"`` (the ending
        step returns the new episode's first observation; the last one is in
        ``info["final_obs"]``, masked by ``info["_final_obs"]``: what Stable-Baselines3 expects).
        """

        metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

        def __init__(self, params: Any = "thesis-table1", num_envs: int = 8, autoreset_mode: str = "next_step",
                     **opts: Any) -> None:
            if int(num_envs) < 1:
                raise ConfigError("num_envs", num_envs, "an integer >= 1")
            modes = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP}
            if autoreset_mode not in modes:
                raise ConfigError("autoreset_mode", autoreset_mode, "next_step or same_step")
            self.metadata = {**self.metadata, "autoreset_mode": modes[autoreset_mode]}
            self._same_step = autoreset_mode == "same_step"
            self.num_envs = int(num_envs)
            self._lanes = _Lanes(params, self.num_envs, **opts)
            self.single_observation_space, self.single_action_space = _spaces(self._lanes)
            self.observation_space = batch_space(self.single_observation_space, self.num_envs)
            self.action_space = batch_space(self.single_action_space, self.num_envs)
            self.obs_names = list(self._lanes.obs_names)
            self.stepper = self._lanes.st
            self.control_period_s = self._lanes.Ts
            self.episode_s = self._lanes.episode_s
            self._autoreset = np.zeros(self.num_envs, dtype=bool)

        def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
            if seed is not None:
                self._np_random, self._np_random_seed = __import__("gymnasium").utils.seeding.np_random(seed)
            self._lanes.reset(np.arange(self.num_envs), self.np_random)
            self._autoreset[:] = False
            return self._lanes.obs.copy(), {}

        def step(self, actions):
            obs, r, term, trunc, info = self._lanes.step(np.asarray(actions, dtype=float).reshape(self.num_envs))
            if self._same_step:
                done = term | trunc
                ar = np.flatnonzero(done)
                if ar.size:
                    final = np.empty(self.num_envs, dtype=object)
                    for i in ar:
                        final[i] = obs[i].copy()
                    info = {**info, "final_obs": final, "_final_obs": done.copy()}
                    self._lanes.reset(ar, self.np_random)
                    obs[ar] = self._lanes.obs[ar]
                return obs, r, term, trunc, info
            ar = np.flatnonzero(self._autoreset)
            if ar.size:
                self._lanes.reset(ar, self.np_random)
                obs[ar] = self._lanes.obs[ar]
                r[ar] = 0.0
                term[ar] = False
                trunc[ar] = False
            self._autoreset = term | trunc
            return obs, r, term, trunc, info

    return PlantVecEnv


def make(params: Any = "thesis-table1", **opts: Any):
    """A :class:`gymnasium.Env` of ``params``' plant (options: see the module docstring, plus the
    :class:`~pamtune.sim.stepper.Stepper` keywords ``control_period_s`` (default the set's
    controller period, at least 1 ms), ``dt_s``, ``method``, ``plant``, ``inputs``)."""
    return _env_class()(params, **opts)


def make_vec(params: Any = "thesis-table1", num_envs: int = 8, **opts: Any):
    """A :class:`gymnasium.vector.VectorEnv` of ``num_envs`` lanes of one batched stepper."""
    return _vec_class()(params, num_envs=num_envs, **opts)


__all__ = ["make", "make_vec", "action_bounds", "PRESSURES", "BASE_OBS"]
