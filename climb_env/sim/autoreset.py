"""Auto-reset: start new episodes in the environments whose episode ended, keeping their terminal observations.

The one spelling of the loop every batched client of `ClimbCore` runs after a step (the SB3 VecEnv, the
episode runner, the benchmarks, the scripts): the environments flagged in `core.needs_reset` are reset
(each from the seed `seeds` gives it, or continuing its own stream), and the observations handed back
are the step's with those environments' rows replaced by the new episodes' first observations. The
step's own array is left as it was: its rows of the ended environments are the terminal observations
(what SB3's `terminal_observation` and a value bootstrap need).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from climb_env.sim.core import ClimbCore

#: The seeds of the environments about to be reset, given their ids (None: each continues its own stream).
SeedsFor = Callable[[np.ndarray], Sequence[int | None]]


@dataclass(frozen=True)
class Restarted:
    """What `reset_ended` did."""

    env_ids: np.ndarray  #: (E,) the environments that had ended and were reset, ascending
    #: (B, N, obs_dim) the observations to act on: a copy of the step's with the `env_ids` rows the new
    #: episodes' first (the step's own array itself when none ended); None when none were passed
    observations: np.ndarray | None


def reset_ended(core: ClimbCore, observations: np.ndarray | None = None, seeds: SeedsFor | None = None) -> Restarted:
    """Reset the environments of `core` whose episode ended (`core.needs_reset`).

    `observations` are the step's (B, N, obs_dim) (None: the caller acts on none, e.g. a benchmark).
    `seeds(env_ids)` gives the new episodes' seeds; it is called before the reset, once, and only when
    some environment ended. Without it each environment continues its own random stream (`ClimbCore.reset`
    with None), so one seed at the first reset fixes a whole run.
    """
    ended = np.flatnonzero(core.needs_reset)
    if ended.size == 0:
        return Restarted(ended, observations)
    core.reset(ended, list(seeds(ended)) if seeds is not None else [None] * len(ended))
    if observations is None:
        return Restarted(ended, None)
    fresh = observations.copy()
    fresh[ended] = core.observe(ended)
    return Restarted(ended, fresh)
