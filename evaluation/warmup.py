"""`python -m evaluation.warmup`: compile the numba kernels now and cache them on disk.

A fresh install compiles every kernel the first time it runs (one to four minutes
on two cores: 206 s measured on a slow day of the shared host), so the first episode of `make demo` or the first step of a
training run would wait without a word. `make setup` runs this once instead;
later processes load the kernels from numba's cache (`__pycache__`, or
`NUMBA_CACHE_DIR`) in seconds. It runs one short episode of the paper's
scenario through the ParallelEnv with the scripted baseline (the serial
kernels), one step of a batched core large enough for the parallel ones, and a short
episode through climb-eval's loop (`evaluation.runner`).
"""

from __future__ import annotations

import sys
import time

import numpy as np

#: Environments of the batched core: its UAVs and queries exceed the parallel kernels' thresholds.
BATCHED_ENVS = 128
WARMUP_STEPS = 3


def warm_up(scenario: str = "paper") -> float:
    """Compile (and cache) the env's, the baseline's and the batched core's kernels; returns seconds."""
    import climb_env
    from agents.baseline import FormationBaseline
    from climb_env.sim.core import ACTION_DIM, ClimbCore
    from evaluation.registry import make_policy
    from evaluation.runner import run_episodes

    t0 = time.perf_counter()
    env = climb_env.parallel_env(scenario, wall_pool_size=1)
    obs, _ = env.reset(seed=0)
    baseline = FormationBaseline(env)
    for _ in range(WARMUP_STEPS):
        obs, *_ = env.step(baseline.act(obs))
    core = ClimbCore(env.config, num_envs=BATCHED_ENVS)
    core.reset(np.arange(BATCHED_ENVS), [0] * BATCHED_ENVS)
    core.step(np.zeros((BATCHED_ENVS, core.n_agents, ACTION_DIM)))
    # climb-eval's own loop: its measurements take the SHS from the wall bank, whose arrays have
    # other types than a Wall's (numba compiles each set of types apart).
    short = climb_env.load_config(scenario, wall_pool_size=1, episode_seconds=WARMUP_STEPS / env.config.control_rate)
    for _ in run_episodes(short, make_policy("random", short, {}), [0], num_envs=1):
        pass
    return time.perf_counter() - t0


def main() -> int:
    print("Compiling the simulation kernels once (numba, cached on disk for every later run; "
          "one to four minutes on two cores)...", flush=True)
    seconds = warm_up()
    print(f"Kernels compiled and cached in {seconds:.0f} s.", file=sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
