"""The gymnasium VectorEnv over UAV slots (RLlib's runners step it): the SB3 VecEnv's numbers step for step,
next-step auto-reset, a crash terminating one slot and truncating its mates only, seeds, bad input named."""

from __future__ import annotations

import numpy as np
import pytest

from climb_env.slot_vector_env import make_slot_vector_env
from climb_env.vec_env import make_vec_env

#: 0.4 s at 25 Hz: a 10-step episode.
SHORT = {"episode_seconds": 0.4, "wall_pool_size": 4, "action_type": "velocity"}


def test_spaces_are_the_slots() -> None:
    env = make_slot_vector_env(3, "paper", **SHORT)
    assert env.num_envs == 15
    obs, infos = env.reset(seed=0)
    assert obs.shape == (15, env.single_observation_space.shape[0]) and obs.dtype == np.float32
    assert env.observation_space.shape == obs.shape and env.action_space.shape == (15, 4)
    assert obs in env.observation_space and env.action_space.sample() in env.action_space


def test_steps_as_the_sb3_vec_env_does() -> None:
    """The same seeds and actions give the SB3 VecEnv's observations, rewards and ends (an independent adapter)."""
    slots = make_slot_vector_env(2, "paper", **{**SHORT, "episode_seconds": 2.0})
    sb3 = make_vec_env(2, "paper", **{**SHORT, "episode_seconds": 2.0})
    obs, _ = slots.reset(seed=[7 + slot for slot in range(10)])  # SB3's seeds: slot i gets seed + i
    sb3.seed(7)
    np.testing.assert_array_equal(obs, sb3.reset())
    rng = np.random.default_rng(0)
    for _ in range(49):  # up to the step before the time limit
        actions = rng.uniform(-1, 1, (10, 4)).astype(np.float32)
        obs, rewards, terminated, truncated, _ = slots.step(actions)
        sb3_obs, sb3_rewards, dones, _ = sb3.step(actions)
        np.testing.assert_array_equal(obs, sb3_obs)
        np.testing.assert_allclose(rewards, sb3_rewards)
        np.testing.assert_array_equal(terminated | truncated, dones)
        assert not dones.any()


def test_time_limit_then_next_step_auto_reset() -> None:
    env = make_slot_vector_env(2, "paper", **SHORT)
    obs, _ = env.reset(seed=0)
    hover = np.zeros((10, 4), np.float32)
    ends = []
    for call in range(1, 31):
        before = obs
        obs, rewards, terminated, truncated, _ = env.step(hover)
        assert not terminated.any()
        if truncated.any():
            assert truncated.all()  # both environments, every slot
            ends.append(call)
            # the last observation continues the episode
            assert np.abs(obs - before).max() < 1.0
        elif ends and ends[-1] == call - 1:
            assert (rewards == 0).all()  # the reset step: no reward, no end, the new episode's first observation
    # 10 steps, then each later episode from its first observation: 9 more steps (the reset step is its first)
    assert ends == [10, 20, 30]


def _crash_uav_2_of_environment_1(env, limit: int = 400):
    core = env.core
    toward = core.climber_xy[1, 0] - core.state[5 + 2, :2]
    actions = np.zeros((10, 4), np.float32)
    actions[7, :2] = toward / np.linalg.norm(toward)
    for _ in range(limit):
        obs, rewards, terminated, truncated, _ = env.step(actions)
        if (terminated | truncated).any():
            return obs, rewards, terminated, truncated
    raise AssertionError("UAV 2 of environment 1 never ended its episode")


def test_crash_terminates_one_slot_and_truncates_its_mates_only() -> None:
    # The safety filter off: with it, the UAV would stop short of the rock.
    env = make_slot_vector_env(2, "paper", **{**SHORT, "episode_seconds": 20.0, "safety__filter": False})
    env.reset(seed=1)
    _, rewards, terminated, truncated = _crash_uav_2_of_environment_1(env)
    assert terminated.tolist() == [False] * 7 + [True] + [False] * 2
    assert truncated.tolist() == [False] * 5 + [True, True, False, True, True]
    assert env.last_result.terminated[1, 2] and rewards[7] == pytest.approx(env.last_result.rewards[1, 2])
    # Environment 0 flies on; environment 1 shows its new start with reward 0 and no end, then steps afresh.
    steps_0 = int(env.core.step_count[0])
    obs, rewards, terminated, truncated, _ = env.step(np.zeros((10, 4), np.float32))
    assert not (terminated | truncated).any() and (rewards[5:] == 0).all() and (rewards[:5] != 0).any()
    assert env.core.step_count.tolist() == [steps_0 + 1, 1]
    np.testing.assert_array_equal(obs, env.core.observe().reshape(10, -1))


def test_the_discarded_actions_do_not_reach_the_new_episode() -> None:
    """The action auto-reset discards is replaced by the box's centre: any value gives the same first step."""
    firsts = []
    for discarded in (-1.0, 1.0):
        env = make_slot_vector_env(2, "paper", **SHORT)
        env.reset(seed=3)
        for _ in range(10):
            env.step(np.zeros((10, 4), np.float32))
        obs, *_ = env.step(np.full((10, 4), discarded, np.float32))
        firsts.append(obs)
    np.testing.assert_array_equal(*firsts)


def test_one_seed_fixes_the_run() -> None:
    runs = []
    for _ in range(2):
        env = make_slot_vector_env(2, "paper", **SHORT)
        obs, _ = env.reset(seed=5)
        trace = [obs]
        for _ in range(25):  # across two auto-resets
            trace.append(env.step(np.full((10, 4), 0.3, np.float32))[0])
        runs.append(np.stack(trace))
    np.testing.assert_array_equal(*runs)
    other = make_slot_vector_env(2, "paper", **SHORT).reset(seed=6)[0]
    assert not np.array_equal(other, runs[0][0])


def test_bad_input_is_named() -> None:
    env = make_slot_vector_env(2, "paper", **SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(10, 4\)"):
        env.step(np.zeros((2, 5, 4)))
    actions = np.zeros((10, 4))
    actions[6, 1] = np.nan
    with pytest.raises(ValueError, match="environment 1, uav_1"):
        env.step(actions)
    with pytest.raises(ValueError, match="one seed per slot"):
        env.reset(seed=[1, 2, 3])
    with pytest.raises(TypeError, match="num_envs"):
        make_slot_vector_env(2.5, "paper")
    with pytest.raises(TypeError, match="EnvConfig"):
        type(env)({"n_agents": 5}, 2)
