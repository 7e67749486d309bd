"""The SB3 VecEnv over the batched core: auto-reset, terminal observations, time limits, seeds, SB3 and SuperSuit."""

from __future__ import annotations

import numpy as np
import pytest

import climb_env
from climb_env.vec_env import make_vec_env

#: 0.4 s at 25 Hz: a 10-step episode.
SHORT = {"episode_seconds": 0.4, "wall_pool_size": 4, "action_type": "velocity"}


def test_slots_and_spaces() -> None:
    venv = make_vec_env(3, "paper", **SHORT)
    assert venv.num_envs == 3 * 5
    obs = venv.reset()
    assert obs.shape == (15, venv.observation_space.shape[0]) and obs.dtype == np.float32
    assert venv.action_space.shape == (4,)


def test_time_limit_auto_reset() -> None:
    venv = make_vec_env(2, "paper", **SHORT)
    venv.seed(0)
    obs = venv.reset()
    hover = np.zeros((venv.num_envs, 4), np.float32)
    for step in range(1, 11):
        before = obs
        obs, rewards, dones, infos = venv.step(hover)
        assert rewards.shape == (10,) and np.isfinite(rewards).all()
        if step < 10:
            assert not dones.any()
            assert not any("terminal_observation" in i for i in infos)
    assert dones.all()
    for slot, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        term = info["terminal_observation"]
        assert term.shape == obs[slot].shape
        # the terminal observation continues the episode; the returned one starts a fresh one
        assert np.abs(term - before[slot]).max() < np.abs(term - obs[slot]).max()
    assert (venv.core.step_count == 0).all()
    np.testing.assert_array_equal(obs, venv.core.observe().reshape(10, -1))


def test_termination_is_not_a_time_limit() -> None:
    # The safety filter off: with it, the UAV would stop short of the rock.
    venv = make_vec_env(2, "paper", **{**SHORT, "episode_seconds": 20.0, "safety__filter": False})
    venv.seed(1)
    venv.reset()
    core = venv.core
    # Environment 1, UAV 3 flies at the climber (on the wall) until it hits the rock.
    toward = core.climber_xy[1, 0] - core.state[8, :2]
    actions = np.zeros((10, 4), np.float32)
    actions[8, :2] = toward / np.linalg.norm(toward)
    for _ in range(400):
        _, _, dones, infos = venv.step(actions)
        if dones.any():
            break
    assert dones.tolist() == [False] * 5 + [True] * 5
    assert infos[8]["TimeLimit.truncated"] is False
    assert [infos[s]["TimeLimit.truncated"] for s in (5, 6, 7, 9)] == [True] * 4
    assert venv.last_result.terminated[1, 3] and venv.last_result.terms["wall_contact"][1, 3] == -1.0


def test_seed_then_reset_is_reproducible() -> None:
    venv = make_vec_env(2, "paper", **SHORT)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (25, 10, 4)).astype(np.float32)

    def rollout(seed: int) -> np.ndarray:
        venv.seed(seed)
        out = [venv.reset()]
        for a in actions:  # crosses two auto-resets
            out.append(venv.step(a)[0])
        return np.stack(out)

    first = rollout(4)
    np.testing.assert_array_equal(first, rollout(4))
    assert not np.array_equal(first, rollout(5))


def test_bad_actions_name_the_slot() -> None:
    venv = make_vec_env(2, "paper", **SHORT)
    venv.reset()
    actions = np.zeros((10, 4), np.float32)
    actions[7, 2] = np.nan
    with pytest.raises(ValueError, match=r"slot 7 \(environment 1, uav_2\)"):
        venv.step(actions)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((10, 3), np.float32))


def test_vec_check_nan_and_ppo_learn() -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecCheckNan

    venv = VecCheckNan(make_vec_env(2, "paper", **{**SHORT, "action_type": "waypoint"}), raise_exception=True)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=80, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=320)  # 10 slots x 32 steps: crosses several auto-resets
    assert model.num_timesteps >= 320


def test_supersuit_vec_env_on_the_parallel_env() -> None:
    import supersuit as ss

    env = climb_env.parallel_env("paper", **SHORT)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (5, env.core.obs_dim)
    for _ in range(12):  # past the 10-step time limit: SuperSuit resets it
        obs, rew, term, trunc, _ = venv.step(np.zeros((5, 4), np.float32))
        assert np.isfinite(obs).all() and np.isfinite(rew).all()
    assert obs.shape == (5, env.core.obs_dim)
