"""A stable-baselines3 VecEnv over the batched core: one slot per UAV per environment.

One policy shared by all UAVs (parameter sharing) sees `num_envs * n_agents`
independent slots; slot `b * n_agents + i` is UAV i of environment b. When an
environment's episode ends, all its slots are done together: their infos
carry `terminal_observation`, and `TimeLimit.truncated` is True for the slots
that were truncated (time limit, or another UAV of the env failed) rather than
terminated, so SB3 bootstraps their value. The environment is then reset
in place (auto-reset, `climb_env.sim.autoreset`), as SB3 expects; `last_result` keeps the step's
own observations (the terminal ones of the environments that ended).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from climb_env.config.schema import EnvConfig, load_config
from climb_env.sim.autoreset import reset_ended
from climb_env.sim.core import ACTION_DIM, ClimbCore, StepResult


class ClimbVecEnv(VecEnv):
    """SB3 VecEnv with `num_envs * n_agents` slots over a `ClimbCore` of `num_envs` environments."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, config: EnvConfig, num_envs: int) -> None:
        if not isinstance(config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig (see load_config), got {type(config).__name__}")
        check_num_envs(num_envs)
        self.core = ClimbCore(config, num_envs)
        self.config = config
        self.n_agents = config.n_agents
        self.num_worlds = num_envs
        observation_space = spaces.Box(-np.inf, np.inf, (self.core.obs_dim,), np.float32)
        action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self.render_mode = None  # read by VecEnv.__init__ through get_attr
        super().__init__(num_envs * self.n_agents, observation_space, action_space)
        self._actions: np.ndarray | None = None
        #: The last step's result, for callbacks that log reward terms and metrics.
        self.last_result: StepResult | None = None

    def _slot_name(self, slot: int) -> str:
        return f"slot {slot} (environment {slot // self.n_agents}, uav_{slot % self.n_agents})"

    def reset(self) -> np.ndarray:
        seeds = [self._seeds[b * self.n_agents] for b in range(self.num_worlds)]
        self.core.reset(np.arange(self.num_worlds), seeds)
        self._reset_seeds()
        self._reset_options()
        return self.core.observe().reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, ACTION_DIM):
            raise ValueError(f"actions must have shape ({self.num_envs}, {ACTION_DIM}), got {actions.shape}")
        finite = np.isfinite(actions).all(axis=1)
        if not finite.all():
            slot = int(np.argmax(~finite))
            raise ValueError(f"action of {self._slot_name(slot)} is not finite: {actions[slot].tolist()}")
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        N = self.n_agents
        result = self.core.step(self._actions.reshape(self.num_worlds, N, ACTION_DIM))
        self._actions = None
        self.last_result = result
        terminal = result.observations.reshape(self.num_envs, -1)
        terminated = result.terminated.reshape(-1)
        truncated = result.truncated.reshape(-1)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        restarted = reset_ended(self.core, result.observations)
        for b in restarted.env_ids:
            for slot in range(b * N, (b + 1) * N):
                infos[slot]["terminal_observation"] = terminal[slot].copy()
                infos[slot]["TimeLimit.truncated"] = bool(truncated[slot] and not terminated[slot])
        obs = restarted.observations.reshape(self.num_envs, -1)
        return obs, result.rewards.reshape(-1).astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    # The slots are views of one core, not separate gymnasium envs: attributes
    # are read from and written to the core's config-level object.
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> list[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]


def check_num_envs(num_envs: Any) -> None:
    """Raise TypeError / ValueError naming `num_envs` unless it is an integer >= 1."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
        raise TypeError(f"num_envs must be an integer >= 1, got {num_envs!r} ({type(num_envs).__name__})")
    if num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs}")


def make_vec_env(num_envs: int, config: Any = None, **overrides: Any) -> ClimbVecEnv:
    """The SB3 VecEnv of `num_envs` environments (`num_envs * n_agents` slots, flat Box spaces).

    `config` is a scenario YAML path, a mapping or an EnvConfig (None: defaults); a
    wrong-typed argument raises TypeError naming it, a bad value ConfigError naming the key.
    """
    check_num_envs(num_envs)
    return ClimbVecEnv(load_config(config, **overrides), num_envs)
