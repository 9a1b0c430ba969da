"""Train a Stable-Baselines3 agent on a pamtune plant and compare its IAE with PID.

    pip install -e ".[rl]"                     # gymnasium, stable-baselines3, torch (CPU is enough)
    python examples/rl_sb3/train.py --steps 200000 --out reports/rl_sb3
    python examples/rl_sb3/train.py --set regulator-dmsp10 --algo sac --steps 50000

The environment is ``pamtune.envs.make_vec`` (``--envs`` lanes of one batched stepper; wrapped for
SB3 by :class:`PamtuneVecEnv` below, no subprocesses): a 1 s episode, the command every
``--period`` (5 ms), set-points drawn from ``--sp-range`` while training. Observations and
rewards are normalised by SB3's ``VecNormalize``. Evaluation: the deterministic policy on the
set's own step (its set-point, 1 s) with the normalisation frozen; the episode's IAE is the
simulator's (the return is -IAE). It is compared with PID on the same step: the set's gains and
gains tuned by pamtune's default tuner (``pamtune.plants.tune``, ``--tune-budget`` simulations),
both at the set's controller rate and at the agent's rate. Output: a JSON summary and a plot.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import pamtune.envs
import pamtune.plants as pl


def sb3_vec_env(params, num_envs, **opts):
    """``pamtune.envs.make_vec`` as an SB3 ``VecEnv`` (same-step autoreset, SB3's info keys)."""
    from stable_baselines3.common.vec_env import VecEnv

    class PamtuneVecEnv(VecEnv):
        def __init__(self):
            self.venv = pamtune.envs.make_vec(params, num_envs=num_envs, autoreset_mode="same_step", **opts)
            super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
            self._seed = None
            self._actions = None

        def reset(self):
            obs, _ = self.venv.reset(seed=self._seed)
            self._seed = None
            return obs

        def step_async(self, actions):
            self._actions = actions

        def step_wait(self):
            obs, r, term, trunc, info = self.venv.step(self._actions)
            done = term | trunc
            infos = [{"iae": float(info["iae"][i])} for i in range(self.num_envs)]
            if "final_obs" in info:
                for i in np.flatnonzero(done):
                    infos[i]["terminal_observation"] = info["final_obs"][i]
                    infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                    infos[i]["episode_iae"] = float(info["iae"][i])
            return obs, r.astype(np.float32), done, infos

        def seed(self, seed=None):
            self._seed = seed
            return [seed] * self.num_envs

        def close(self):
            pass

        def get_attr(self, name, indices=None):
            return [getattr(self.venv, name)] * len(self._get_indices(indices))

        def set_attr(self, name, value, indices=None):
            setattr(self.venv, name, value)

        def env_method(self, name, *args, indices=None, **kw):
            return [getattr(self.venv, name)(*args, **kw)] * len(self._get_indices(indices))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._get_indices(indices))

    return PamtuneVecEnv()


def evaluate(model, vecnorm, params, period, episode_s):
    """The deterministic policy on the set's step: (IAE, valve switches per s, t, y, u, sp)."""
    env = pamtune.envs.make(params, control_period_s=period, episode_s=episode_s)
    obs, _ = env.reset(seed=123)
    ts, ys, us, sps = [], [], [], []
    done = False
    info = {}
    while not done:
        a, _ = model.predict(vecnorm.normalize_obs(obs[None]), deterministic=True)
        obs, r, term, trunc, info = env.step(a[0])
        done = term or trunc
        ts.append(info["t"])
        ys.append(info["y"])
        us.append(float(np.clip(a[0][0], env.action_space.low[0], env.action_space.high[0])))
        sps.append(float(obs[4]))
    return info["iae"], info["valve_switches"] / episode_s, np.array(ts), np.array(ys), np.array(us), np.array(sps)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--set", default="thesis-table1", help="parameter set (default thesis-table1)")
    ap.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    ap.add_argument("--steps", type=int, default=200_000, help="environment steps of training (all lanes)")
    ap.add_argument("--envs", type=int, default=16, help="parallel lanes (default 16)")
    ap.add_argument("--period", type=float, default=0.005, help="control period [s] (default 0.005)")
    ap.add_argument("--episode", type=float, default=1.0, help="episode length [s] (default 1)")
    ap.add_argument("--sp-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                    help="training set-points (default: 0.5x to 1.5x the set's)")
    ap.add_argument("--switch-penalty", type=float, default=0.0, help="reward penalty per valve transition")
    ap.add_argument("--tune-budget", type=int, default=300, help="simulations for the tuned PID (default 300)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="reports/rl_sb3", help="output folder")
    a = ap.parse_args(argv)

    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    p = pl.load(a.set)
    sp = float(p["scenario.setpoint"])
    sp_range = a.sp_range or (0.5 * sp, 1.5 * sp)
    opts = dict(control_period_s=a.period, episode_s=a.episode, setpoint_range=sp_range,
                switch_penalty=a.switch_penalty)
    venv = VecNormalize(sb3_vec_env(p, a.envs, **opts), norm_obs=True, norm_reward=True, gamma=0.99)
    venv.seed(a.seed)
    if a.algo == "ppo":
        model = PPO("MlpPolicy", venv, n_steps=256, batch_size=512, learning_rate=3e-4, gamma=0.99, seed=a.seed,
                    policy_kwargs=dict(net_arch=[64, 64]), verbose=0)
    else:
        model = SAC("MlpPolicy", venv, learning_rate=3e-4, gamma=0.99, seed=a.seed, train_freq=1,
                    gradient_steps=-1, batch_size=256, policy_kwargs=dict(net_arch=[64, 64]), verbose=0)
    t0 = time.time()
    model.learn(total_timesteps=a.steps)
    train_s = time.time() - t0
    venv.training = False
    model.save(out / f"{a.algo}_{a.set}")
    venv.save(str(out / f"{a.algo}_{a.set}_vecnormalize.pkl"))

    iae, sw, t, y, u, sps = evaluate(model, venv, p, a.period, a.episode)
    # PID on the same step (1 s, the set's set-point): the set's gains, tuned gains; at the set's
    # controller rate and at the agent's
    res = {"set": a.set, "algo": a.algo, "train_steps": a.steps, "train_wall_s": round(train_s, 1),
           "control_period_s": a.period, "episode_s": a.episode, "agent": {"iae": iae, "valve_switches_per_s": sw}}
    tuned = pl.tune(p, objective="iae", budget=a.tune_budget, seed=a.seed, duration_s=a.episode)
    gains = {k: float(v) for k, v in tuned.recommended.items()}
    for label, g in (("pid_set", {}), ("pid_tuned", gains)):
        for rate_label, over in (("", {}), ("_at_agent_rate", {"controller.rate_hz": 1.0 / a.period})):
            q = p.replace(over) if over else p
            b = pl.simulate_batch(q, duration_s=a.episode, objective="iae", n=1, **g)
            res[label + rate_label] = {"iae": float(b.cost[0]), "gains": g or {k: float(p[f"controller.{k}"])
                                                                              for k in ("kp", "ki", "kd")}}
    (out / "summary.json").write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))
    import matplotlib.figure

    fig = matplotlib.figure.Figure(figsize=(7, 5))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    rec = pl.simulate(p, duration_s=a.episode, record=10, **gains)
    a1.plot(rec.signals["t"], rec.signals["y"], label=f"tuned PID (IAE {res['pid_tuned']['iae']:.3g})")
    a1.plot(t, y, label=f"{a.algo.upper()} agent (IAE {iae:.3g})")
    a1.plot(t, sps, "k--", lw=0.8, label="set-point")
    a1.set_ylabel(getattr(p, "measurement_unit", "y"))
    a1.legend()
    a2.plot(t, u, lw=0.8)
    a2.set_ylabel("command u")
    a2.set_xlabel("t [s]")
    fig.savefig(out / f"{a.algo}_{a.set}.png", dpi=110)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
