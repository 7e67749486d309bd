"""The step as data: the named groups of arrays `ClimbCore` hands to its kernels (Brax-style).

Three groups, by how long they live, each a flat `typing.NamedTuple` (numba reads its fields by
name; its `parallel=True` kernels take flat records, not nested ones):

- `RunConstants`: fixed for a run (the action scales, the task's and the filter's constants, the
  ray tables, the observation layout);
- `Episode`: an episode's data, written at reset (the climber's trajectory and reserve);
  the walls travel beside it as `geometry.wall_bank.BankArrays` and `geometry.coarse.CoarseWalls`;
- `StepState`: what a step reads and writes (flight state, integrators, step counts, the last
  action, reset flags, the nearest-rock record of `nearest_record`).

The records are immutable; the arrays in them are updated in place by the kernels, so a record
built once stays the live view of the core. `check_groups` is the entry points' guard: a field of
the wrong dtype, rank or row count fails in Python naming it, never inside numba.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from climb_env.geometry.records import check_record


class RunConstants(NamedTuple):
    """A run's constants."""

    level: int  #: the cascade level the actions command (`cascade.LEVEL_*`)
    max_steps: int  #: control steps of an episode
    obs_dim: int  #: length of an observation vector
    command_scales: np.ndarray  #: `task.ActionScales.pack()` (S_* of task)
    task: np.ndarray  #: `kernels.pack_constants` (K_*): sensing, contact, reward scales and weights
    filter: np.ndarray  #: `safety.pack_filter` (safety_kernels.S_*); zeros without the filter
    uav_rays: np.ndarray  #: (R, 4) the UAVs' range sensors (`bank_queries.ray_table`)
    climber_rays: np.ndarray  #: (Rc, 4) the climber's range sensors
    filter_rays: np.ndarray  #: (Rf, 4) the filter's fixed rays (`safety.filter_rays`)
    others: np.ndarray  #: (N, N - 1) intp: the other UAVs of each, in observation order
    obs_start: np.ndarray  #: (len(task.OBSERVED_BY_KERNEL),) int64 starts of the observation's slices

    SPEC = {"level": int, "max_steps": int, "obs_dim": int, "command_scales": (np.float64, 1),
            "task": (np.float64, 1), "filter": (np.float64, 1), "uav_rays": (np.float64, 2),
            "climber_rays": (np.float64, 2), "filter_rays": (np.float64, 2), "others": (np.intp, 2),
            "obs_start": (np.int64, 1)}
    ROWS = {"others": "agents"}


class Episode(NamedTuple):
    """Each environment's episode: the climber at every control step t = 0..T."""

    climber_xy: np.ndarray  #: (B, T + 1, 2) its wall point c
    climber_velocity: np.ndarray  #: (B, T + 1, 2)
    climber_normal: np.ndarray  #: (B, T + 1, 2) the smoothed normal into the air
    climber_reserve: np.ndarray  #: (B,) r_c of `safety.climber_reserve`, m/s

    SPEC = {"climber_xy": (np.float64, 3), "climber_velocity": (np.float64, 3), "climber_normal": (np.float64, 3),
            "climber_reserve": (np.float64, 1)}
    ROWS = {"climber_xy": "envs", "climber_velocity": "envs", "climber_normal": "envs", "climber_reserve": "envs"}


class StepState(NamedTuple):
    """What a step reads and writes."""

    state: np.ndarray  #: (B*N, dynamics.STATE_DIM) flight state
    integral: np.ndarray  #: (B*N, 3) the position loop's integrators
    step_count: np.ndarray  #: (B,) int64 control steps taken
    last_action: np.ndarray  #: (B, N, 4) the previous clipped action
    needs_reset: np.ndarray  #: (B,) bool: ended (or never started)
    noted: np.ndarray  #: (B*N, nearest_record.noted_width(R)) the nearest-rock record

    SPEC = {"state": (np.float64, 2), "integral": (np.float64, 2), "step_count": (np.int64, 1),
            "last_action": (np.float64, 3), "needs_reset": (np.bool_, 1), "noted": (np.float64, 2)}
    ROWS = {"state": "uavs", "integral": "uavs", "step_count": "envs", "last_action": "envs",
            "needs_reset": "envs", "noted": "uavs"}


class Moved(NamedTuple):
    """A step's inputs to the measurement, after the dynamics: the clipped actions (B, N, 4), the
    state before the step (B*N, STATE_DIM), the step indices it ends at (B,) and whether the safety
    filter changed each command (B, N)."""

    action: np.ndarray
    prev_state: np.ndarray
    t: np.ndarray
    filtered: np.ndarray

    SPEC = {"action": (np.float64, 3), "prev_state": (np.float64, 2), "t": (np.int64, 1), "filtered": (np.bool_, 2)}
    ROWS = {"action": "envs", "prev_state": "uavs", "t": "envs", "filtered": "envs"}


def check_groups(envs: int, agents: int, **groups: NamedTuple) -> None:
    """ValueError naming `group.field` for a field of the wrong kind or row count among `groups`
    (name -> record) for `envs` environments of `agents` UAVs."""
    for name, group in groups.items():
        if group is not None:
            check_record(group, name, envs=envs, agents=agents, uavs=envs * agents, slots=envs)
