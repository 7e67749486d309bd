"""TorchRL's PettingZooWrapper over the env: its spec checker passes and the reward terms reach rollouts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import climb_env
from climb_env.env import MEASUREMENT_KEYS
from climb_env.sim.task import REWARD_TERMS

torchrl_envs = pytest.importorskip("torchrl.envs")
from torchrl.envs.utils import check_env_specs  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
#: 0.4 s episodes at 25 Hz: a 12-step rollout crosses an episode end and a reset.
FAST = {"episode_seconds": 0.4, "wall_pool_size": 2, "action_type": "velocity"}
GROUP = "agents"


def wrapped() -> "torchrl_envs.PettingZooWrapper":
    env = climb_env.parallel_env(CONFIGS / "paper.yaml", **FAST)
    return torchrl_envs.PettingZooWrapper(env, group_map={GROUP: env.possible_agents}, return_state=True,
                                          use_mask=False, seed=0)


def test_check_env_specs_passes() -> None:
    check_env_specs(wrapped(), seed=0)


def test_reward_terms_and_measurements_reach_a_rollout() -> None:
    env = wrapped()
    rollout = env.rollout(12, break_when_any_done=False)
    info = rollout["next", GROUP, "info"]
    for key in [f"term_{k}" for k in REWARD_TERMS] + list(MEASUREMENT_KEYS):
        assert info[key].shape == (12, len(env._env.possible_agents))
    # The terms TorchRL carries, weighted by the scenario, recombine into the reward it reports.
    weights = env._env.config.reward
    total = sum(getattr(weights, k) * info[f"term_{k}"] for k in REWARD_TERMS)
    reward = rollout["next", GROUP, "reward"].squeeze(-1)
    torch.testing.assert_close(total, reward, rtol=1e-5, atol=1e-5)
    # Something was measured, not only zeros from the spec: the UAVs fly some metres from the climber.
    distance = info["distance_to_climber"].numpy()
    assert np.all(distance > 0.5)
    # The rollout crossed an episode end (0.4 s = 10 steps) and kept stepping after the reset.
    assert rollout["next", GROUP, "done"].any()
