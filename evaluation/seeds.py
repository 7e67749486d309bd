"""The seeds of a `climb-eval` run: episode k runs with seed `seed + k`.

The range is the API's: `ClimbParallelEnv.reset(seed=s)` (and the core's reset) seed numpy's
`SeedSequence`, which takes any integer >= 0, of any size (2**64 and beyond); a negative one
it refuses. The runner keeps seeds as Python integers, so `seed + k` never overflows. The
seeds are a `range`, never a list: a billion episodes cost no memory before they run. Its
length must fit a C ssize_t (`len(range)`), hence `MAX_EPISODES`.
"""

from __future__ import annotations

import sys

from climb_env.config.limits import MIN_SEED  # the API's range: numpy's SeedSequence has no largest
#: The most episodes one run can ask for (the largest length of a Python range).
MAX_EPISODES = sys.maxsize
SEED_RANGE = f"an integer >= {MIN_SEED} (any size: numpy's SeedSequence)"


def episode_seeds(seed: int, episodes: int) -> range:
    """The seeds of episodes 0 .. episodes - 1, lazily; ValueError naming --seed or --episodes."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < MIN_SEED:
        raise ValueError(f"--seed must be {SEED_RANGE}, got {seed!r}")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= MAX_EPISODES:
        raise ValueError(f"--episodes must be between 1 and {MAX_EPISODES}, got {episodes!r}")
    return range(seed, seed + episodes)
