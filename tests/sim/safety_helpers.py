"""The safety filter called as the step calls it, for the tests of tests/sim (one copy of each helper)."""

from __future__ import annotations

import numpy as np

from climb_env.sim import kernels, safety
from climb_env.sim.core import ClimbCore


def commands_at(core: ClimbCore, actions: np.ndarray) -> np.ndarray:
    """The (B*N, 9) commands the step's pre-step makes of `actions` at the core's state."""
    return kernels.pre_step(actions, core.state, core.climber_xy, core.climber_velocity, core.step_count,
                            core.max_steps, core.level, core._command_scales)[3]


def filter_now(core: ClimbCore, command: np.ndarray, state: np.ndarray | None = None,
               constants: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The core's filter on `command` (in place) at its state (or `state`), as the step calls it."""
    return safety.filter_commands(core.bank.arrays(), core.coarse_walls(),
                                  core.state if state is None else state, core.integral, command,
                                  core._filter_constants if constants is None else constants, core._filter_rays,
                                  core.climber_xy, core.step_count, core.climber_reserve)
