"""The safety filter called as the step calls it, for the tests of tests/sim (one copy of each helper)."""

from __future__ import annotations

import numpy as np

from climb_env.sim import kernels, nearest_record, safety
from climb_env.sim.core import ClimbCore


def commands_at(core: ClimbCore, actions: np.ndarray) -> np.ndarray:
    """The (B*N, 9) commands the step's pre-step makes of `actions` at the core's state."""
    return kernels.pre_step(actions, core.run, core.episode, core.step_state)[3]


def filter_now(core: ClimbCore, command: np.ndarray, state: np.ndarray | None = None,
               constants: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The core's filter on `command` (in place) at its state (or `state`), as the step calls it, with
    its constants (or `constants`) and no nearest-rock record (a fresh search)."""
    return safety.filter_commands(filter_run(core, constants), core.wall_record(), core.coarse_walls(), core.episode,
                                  fresh_step(core, state), command)


def filter_run(core: ClimbCore, constants: np.ndarray | None = None):  # noqa: ANN201 (a RunConstants)
    """The core's run constants, with the filter's `constants` if given."""
    return core.run if constants is None else core.run._replace(filter=constants)


def fresh_step(core: ClimbCore, state: np.ndarray | None = None, noted: np.ndarray | None = None):  # noqa: ANN201
    """The core's step state with `state` and the record `noted` (None: an empty one, nothing noted)."""
    if noted is None:
        noted = nearest_record.empty_record(len(core.state), len(core.run.uav_rays))
    return core.step_state._replace(state=core.state if state is None else state, noted=noted)
