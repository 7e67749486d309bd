"""The training and evaluation environments, with a guard for resets the core cannot place.

`ClimbCore._reset_one` raises RuntimeError when it cannot place the UAVs in
the air around the climber (a narrow spot of a wall: reported to the env's
owner). One such reset would kill a 30-minute run, so here a failed reset is
retried from the environment's next seed (up to MAX_RESET_TRIES times).
"""

from __future__ import annotations

import types

from climb_env.config import EnvConfig
from climb_env.core import ClimbCore
from climb_env.vec_env import ClimbVecEnv

MAX_RESET_TRIES = 20


def guard_resets(core: ClimbCore) -> ClimbCore:
    """Make `core`'s resets retry from the env's own next seed when placement fails."""
    original = core._reset_one

    def reset_one(self: ClimbCore, b: int, seed: int | None) -> None:
        for _ in range(MAX_RESET_TRIES - 1):
            try:
                return original(b, seed)
            except RuntimeError:
                # The failed attempt left env b's generator at that seed's stream: None draws a new one.
                seed = None
        return original(b, seed)

    core._reset_one = types.MethodType(reset_one, core)
    return core


def make_core(config: EnvConfig, num_envs: int) -> ClimbCore:
    """A `ClimbCore` with guarded resets."""
    return guard_resets(ClimbCore(config, num_envs))


def make_training_vec_env(config: EnvConfig, num_envs: int) -> ClimbVecEnv:
    """The env's native VecEnv (one slot per UAV) with guarded resets."""
    venv = ClimbVecEnv(config, num_envs)
    guard_resets(venv.core)
    return venv
