"""Thread settings that keep numba's and torch's OpenMP pools from spinning against each other.

On a few cores, an RL client steps this env (numba kernels) and runs its
network (torch) in turns. Each library's OpenMP runtime busy-waits after its
parallel regions by default (GNU `OMP_WAIT_POLICY=ACTIVE`-like spinning, Intel
`KMP_BLOCKTIME=200` ms), so each burns the cores the other needs, slowing env
steps several-fold. `arrange()` asks both runtimes to sleep when idle instead.

OpenMP reads these variables when its library loads, so `climb_env` calls
`arrange()` on import: import it before torch (or before `ray.init()`, whose
workers inherit the driver's environment). A variable the user already set is
kept. Opt out with `CLIMB_ENV_THREADS=keep` in the environment.
"""

from __future__ import annotations

import os

#: The environment variable that opts out of `arrange()` when set to OPT_OUT_VALUE.
OPT_OUT_VARIABLE = "CLIMB_ENV_THREADS"
OPT_OUT_VALUE = "keep"
#: The settings `arrange()` makes unless the user set them: idle OpenMP threads sleep.
IDLE_THREADS_SLEEP = {
    "OMP_WAIT_POLICY": "PASSIVE",  # GNU libgomp (torch's CPU wheels, numba's omp layer)
    "KMP_BLOCKTIME": "0",  # Intel OpenMP (MKL builds)
}


def opted_out() -> bool:
    """True when the user asked climb_env to leave the thread settings alone."""
    return os.environ.get(OPT_OUT_VARIABLE, "").strip().lower() == OPT_OUT_VALUE


def arrange() -> dict[str, str]:
    """Set the idle-threads-sleep variables not already set (unless opted out); returns those set."""
    if opted_out():
        return {}
    added = {k: v for k, v in IDLE_THREADS_SLEEP.items() if k not in os.environ}
    os.environ.update(added)
    return added
