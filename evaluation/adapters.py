"""Policies behind the runner's `BatchPolicy` interface: array policies, random, scripted planners.

- `ArrayPolicy`: a function of stacked observations (n, obs_dim) -> (n, 4), e.g. a trained
  `evaluation.policy_file.Policy.act`; every slot in one call.
- `RandomPolicy`: uniform actions in [-1, 1], one generator per slot seeded by its episode's seed.
- `ScriptedPolicy`: one planner per slot over a `SlotView` (the ParallelEnv API a planner
  such as `agents.baseline.FormationBaseline` reads: `config`, `possible_agents`, `core`,
  `known_map()`); a planner has `reset()`, `act_array(obs (N, obs_dim)) -> (N, 4)` and
  `offsets` (N, 3), its set points relative to the climber.

Actions pass through float32, as through the ParallelEnv's action space, so a policy gives
the same episode here as through `ClimbParallelEnv.step`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from climb_env.sim.known_map import KnownMap
from climb_env.sim.core import ClimbCore
from climb_env.sim.task import ACTION_DIM


class ArrayPolicy:
    """`act(obs (n, obs_dim)) -> (n, 4)` over all slots at once (no set points)."""

    def __init__(self, name: str, act: Callable[[np.ndarray], np.ndarray]) -> None:
        self.name = name
        self._act = act

    def bind(self, core: ClimbCore) -> None:
        self._shape = (core.num_envs, core.n_agents, ACTION_DIM)

    def reset(self, slots: np.ndarray, seeds: Sequence[int]) -> None:
        """Stateless: nothing to forget."""

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        out = np.asarray(self._act(obs.reshape(-1, obs.shape[-1])), dtype=np.float32)
        return out.reshape(self._shape)

    def offsets(self) -> None:
        return None


class RandomPolicy:
    """Uniform random actions; slot b's generator restarts from its episode's seed."""

    name = "random"

    def bind(self, core: ClimbCore) -> None:
        self._n = core.n_agents
        self._rngs = [np.random.default_rng(0) for _ in range(core.num_envs)]

    def reset(self, slots: np.ndarray, seeds: Sequence[int]) -> None:
        for b, seed in zip(slots, seeds):
            self._rngs[b] = np.random.default_rng(seed)

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        out = np.zeros((len(self._rngs), self._n, ACTION_DIM), dtype=np.float32)
        for b in np.flatnonzero(active):  # one generator per episode: a seed gives its episode, whatever B is
            out[b] = self._rngs[b].uniform(-1.0, 1.0, (self._n, ACTION_DIM))
        return out

    def offsets(self) -> None:
        return None


class SlotView:
    """Slot b of a core seen as a one-environment ParallelEnv, for a planner."""

    def __init__(self, core: ClimbCore, b: int) -> None:
        self.core = core
        self.config = core.config
        self.slot = b
        self.possible_agents = [f"uav_{i}" for i in range(core.n_agents)]

    def known_map(self) -> KnownMap:
        """The slot's wall and climber now (`ClimbParallelEnv.known_map` of this slot)."""
        return self.core.known_map(self.slot)


class ScriptedPolicy:
    """One planner per slot, `make_planner(SlotView)`; idle slots hold their last actions."""

    def __init__(self, name: str, make_planner: Callable[[SlotView], Any]) -> None:
        self.name = name
        self._make = make_planner

    def bind(self, core: ClimbCore) -> None:
        self._planners = [self._make(SlotView(core, b)) for b in range(core.num_envs)]
        self._last = np.zeros((core.num_envs, core.n_agents, ACTION_DIM), dtype=np.float32)
        self._offsets = np.zeros((core.num_envs, core.n_agents, 3))

    def reset(self, slots: np.ndarray, seeds: Sequence[int]) -> None:
        for b in slots:
            self._planners[b].reset()

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        for b in np.flatnonzero(active):  # a planner is Python per environment (the SHS, the formation)
            planner = self._planners[b]
            self._last[b] = planner.act_array(obs[b])
            self._offsets[b] = planner.offsets
        return self._last.copy()

    def offsets(self) -> np.ndarray:
        return self._offsets.copy()
