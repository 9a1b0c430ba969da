"""pamtune.envs: Gymnasium environments on the batched stepper."""
from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import pamtune.envs as E  # noqa: E402
import pamtune.plants as pl  # noqa: E402
from pamtune.control.pid import pid_update_r  # noqa: E402


def test_env_passes_gymnasiums_checker():
    from gymnasium.utils.env_checker import check_env

    env = E.make("thesis-table1", episode_s=0.05)
    check_env(env, skip_render_check=True)
    assert env.obs_names == ["error", "integral", "derivative", "y_measured", "setpoint", "pressure_gauge_pa"]
    assert env.action_space.low[0] == -1.0 and env.action_space.high[0] == 1.0


def test_episode_return_is_minus_the_simulators_iae_under_the_sets_pid():
    """A PID acting through the env (its observation, its action) gives return = -IAE of
    simulate_batch for the same loop (the regulator set's 1 kHz controller = the env's period)."""
    p = pl.load("regulator-dmsp10")
    env = E.make(p, episode_s=0.4)
    assert env.control_period_s == pytest.approx(1e-3)
    obs, _ = env.reset(seed=0)
    Ts = env.control_period_s
    kp, ki, kd = p["controller.kp"], p["controller.ki"], p["controller.kd"]
    integ = d = 0.0
    e_prev = y_prev = 0.0
    ret, k, done = 0.0, 0, False
    while not done:
        e, y, sp = float(obs[0]), float(obs[3]), float(obs[4])
        u, integ, d = pid_update_r(e, sp - y, y, e_prev, y_prev, integ, d, Ts, 1.0 / Ts, 0.0, kp, ki, kd, 1.0, True,
                                   False, k == 0, 0)
        e_prev, y_prev = e, y
        # float32 actions would round u: feed the env's stepper the exact command through a float64 array
        obs, r, term, trunc, info = env.step(np.array([u]))
        ret += r
        k += 1
        done = term or trunc
    assert k == 400 and trunc and not term
    b = pl.simulate_batch(p, duration_s=0.4, objective="iae")
    assert -ret == pytest.approx(float(b.cost[0]), rel=1e-6)   # obs are float32: the PID sees rounded errors
    assert info["iae"] == pytest.approx(-ret, rel=1e-12)


def test_vector_env_is_reproducible_draws_the_robust_set_and_autoresets():
    robust = {"samples": 8, "seed": 1, "uncertainty": {"load.mass_kg": ["uniform", 2.0, 5.0]}}
    kw = dict(num_envs=6, episode_s=0.02, setpoint_range=(0.01, 0.03), robust=robust)
    venv = E.make_vec("regulator-dmsp10", **kw)
    assert isinstance(venv, gym.vector.VectorEnv) and venv.observation_space.shape == (6, 6)
    runs = []
    for _ in range(2):
        obs0, _ = venv.reset(seed=5)
        out = [obs0]
        for k in range(20):
            obs, r, term, trunc, info = venv.step(np.full((6, 1), 0.5, dtype=np.float32))
            out.append(obs)
            out.append(r[:, None])
        assert np.all(trunc) and not np.any(term)          # 20 periods of 1 ms = the episode
        runs.append(np.concatenate(out, axis=1))
    np.testing.assert_array_equal(runs[0], runs[1])
    sp = obs0[:, 4]
    assert np.all((sp >= 0.01) & (sp <= 0.03)) and np.unique(sp).size == 6
    masses = venv.stepper.field("load.mass_kg")
    from pamtune.sweep.robust import sample_uncertainty

    drawn = sample_uncertainty({"load.mass_kg": ("uniform", 2.0, 5.0)}, 8, 1)["load.mass_kg"]
    assert set(np.round(masses, 12)) <= set(np.round(drawn, 12))
    # the step after the end: new episodes, reward 0, clocks back at one period
    obs, r, term, trunc, info = venv.step(np.zeros((6, 1), dtype=np.float32))
    assert np.all(r == 0.0) and not np.any(trunc)
    np.testing.assert_allclose(venv.stepper.row("t"), 0.0)


def test_same_step_autoreset_hands_back_the_final_observation():
    venv = E.make_vec("regulator-dmsp10", num_envs=3, episode_s=0.005, autoreset_mode="same_step")
    venv.reset(seed=0)
    for k in range(5):
        obs, r, term, trunc, info = venv.step(np.full((3, 1), 0.5, dtype=np.float32))
    assert np.all(trunc) and np.all(info["_final_obs"])
    assert info["final_obs"][0].shape == (6,) and np.all(r < 0)
    np.testing.assert_allclose(venv.stepper.row("t"), 0.0)        # already the next episode
    np.testing.assert_allclose(obs[:, 1], obs[:, 0] * venv.control_period_s, rtol=1e-6)   # its first integral
