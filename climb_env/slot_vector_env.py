"""A `gymnasium.vector.VectorEnv` over the batched core: one sub-environment per UAV slot.

As in the SB3 VecEnv (`climb_env.vec_env`), one policy shared by all UAVs
(parameter sharing) sees `num_worlds * n_agents` slots; slot `b * n_agents + i`
is UAV i of environment b, its reward the core's reward of that UAV (the terms
as `sim/task.py` spells them). This is what RLlib's env runners step
(`climb_env.rllib.register_slots`, `gym_env_vectorize_mode="vector_entry_point"`):
one runner, one core, one batched forward pass of the policy per control step.

Episode ends follow gymnasium's next-step auto-reset (`AutoresetMode.NEXT_STEP`,
the only mode RLlib's runners read). When an environment's episode ends, all its
slots end together, in that step: `terminated` for the UAV that hit the rock, was
lost or flipped, `truncated` for its mates and at the time limit (so that they are
bootstrapped). The environment is then reset at once, the core stepping all
environments together; the next step's actions for its slots are the ones
auto-reset discards: the environment takes its first control step with the
action box's centre, and that step's observation is what the slots return as the
new episode's first one, with reward 0 and no end (gymnasium's reset step).
The new episode is thus seen from one control step after the core's reset.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from climb_env.config.schema import EnvConfig, load_config
from climb_env.sim.autoreset import reset_ended
from climb_env.sim.core import ACTION_DIM, ClimbCore, StepResult
from climb_env.vec_env import check_num_envs


class ClimbSlotVectorEnv(VectorEnv):
    """`num_worlds * n_agents` slots over one `ClimbCore` of `num_worlds` environments (next-step auto-reset)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, config: EnvConfig, num_worlds: int) -> None:
        if not isinstance(config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig (see load_config), got {type(config).__name__}")
        check_num_envs(num_worlds)
        self.core = ClimbCore(config, num_worlds)
        self.config = config
        self.n_agents = config.n_agents
        self.num_worlds = num_worlds
        self.num_envs = num_worlds * self.n_agents
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (self.core.obs_dim,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        #: Environments reset at the end of the last step: their slots' next actions are discarded.
        self._fresh = np.zeros(num_worlds, dtype=bool)
        #: The last step's result, for callers that log reward terms and metrics.
        self.last_result: StepResult | None = None

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset every environment. `seed`: an int (environment b gets seed + b), one seed per slot
        (environment b takes its first slot's), or None (each environment continues its own stream)."""
        self.core.reset(np.arange(self.num_worlds), self._world_seeds(seed))
        self._fresh[:] = False
        return self._flat(self.core.observe()), {}

    def _world_seeds(self, seed: int | list[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_worlds
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + b for b in range(self.num_worlds)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"reset(seed=...) takes an int or one seed per slot ({self.num_envs}), got {len(seeds)}")
        return seeds[:: self.n_agents]

    def step(self, actions: np.ndarray):
        N = self.n_agents
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, ACTION_DIM):
            raise ValueError(f"actions must have shape ({self.num_envs}, {ACTION_DIM}), got {actions.shape}")
        per_world = actions.reshape(self.num_worlds, N, ACTION_DIM).copy()
        per_world[self._fresh] = 0.0  # auto-reset discards these: the box's centre instead
        result = self.core.step(per_world)  # ValueError naming the environment and UAV for a NaN/inf action
        self.last_result = result
        obs = self._flat(result.observations)
        rewards = result.rewards.reshape(-1).astype(np.float32)
        terminated = result.terminated.reshape(-1).copy()
        truncated = result.truncated.reshape(-1).copy()
        fresh_slots = np.repeat(self._fresh, N)
        rewards[fresh_slots] = 0.0
        terminated[fresh_slots] = truncated[fresh_slots] = False
        restarted = reset_ended(self.core, result.observations)
        ended = restarted.env_ids
        # A fresh environment ending in its first step shows its new start (and is not fresh then: its next
        # actions are the policy's, for that start); the others show their last observation.
        refreshed = ended[self._fresh[ended]]
        self._fresh[:] = False
        self._fresh[ended] = True
        self._fresh[refreshed] = False
        if len(refreshed):
            obs = obs.copy()  # the step's own array stays as it was (`last_result`)
            obs[_slots(refreshed, N)] = self._flat(restarted.observations[refreshed])
        return obs, rewards, terminated, truncated, {}

    def _flat(self, per_world: np.ndarray) -> np.ndarray:
        return per_world.reshape(-1, self.core.obs_dim)

    def close_extras(self, **kwargs: Any) -> None:
        pass


def _slots(worlds: np.ndarray, n_agents: int) -> np.ndarray:
    """The slot indices of environments `worlds`, in order."""
    return (worlds[:, None] * n_agents + np.arange(n_agents)).reshape(-1)


def make_slot_vector_env(num_worlds: int, config: Any = None, **overrides: Any) -> ClimbSlotVectorEnv:
    """The slot VectorEnv of `num_worlds` environments; `config` as in `climb_env.vec_env.make_vec_env`."""
    check_num_envs(num_worlds)
    return ClimbSlotVectorEnv(load_config(config, **overrides), num_worlds)
