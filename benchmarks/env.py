"""Environment throughput, side by side with PettingZoo's MPE and VMAS in one run.

1. env-steps/s of the ParallelEnv (paper scenario, random actions from the
   action spaces, resets when an episode ends) and of MPE's `simple_spread`
   with N = 5 (package `mpe2`) under the same loop. Target: >= 3x MPE.
2. agent-steps/s of the batched `ClimbCore` at B = 256 and 1,024 (random
   actions, ended environments reset in place) and of VMAS's `navigation`
   with 5 agents at the same B on CPU. Target: >= VMAS at B = 1,024.

mpe2 and vmas are benchmark-only extras (`pip install mpe2 vmas`).
Run: `.venv/bin/python benchmarks/env.py [--repeats 5] [--quick] [--physics-rate HZ] [--breakdown]`.
Each repeat runs ours then theirs (interleaved); ratios are medians of per-repeat ratios.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Callable

import numpy as np

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "paper.yaml"


def median_rate(run: Callable[[], int], repeats: int) -> float:
    """Median over `repeats` of (units done by `run`) / seconds."""
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        units = run()
        rates.append(units / (time.perf_counter() - t))
    return statistics.median(rates)


def parallel_loop(env, steps: int) -> Callable[[], int]:
    """The same loop for any ParallelEnv: sample every live agent's action, reset on episode end."""
    spaces = {a: env.action_space(a) for a in env.possible_agents}

    def run() -> int:
        for _ in range(steps):
            if not env.agents:
                env.reset()
            env.step({a: spaces[a].sample() for a in env.agents})
        return steps

    env.reset(seed=0)
    run()  # warm-up: JIT compilation, caches
    return run


def climb_parallel(steps: int, **overrides: float) -> Callable[[], int]:
    import climb_env

    return parallel_loop(climb_env.parallel_env(CONFIG, **overrides), steps)


def mpe_parallel(steps: int) -> Callable[[], int]:
    from mpe2 import simple_spread_v3

    return parallel_loop(simple_spread_v3.parallel_env(N=5, continuous_actions=True, max_cycles=25), steps)


def climb_batched(B: int, steps: int, **overrides: float) -> Callable[[], int]:
    from climb_env.config.schema import load_config
    from climb_env.sim.core import ClimbCore

    core = ClimbCore(load_config(CONFIG, wall_pool_size=64, **overrides), num_envs=B)
    core.reset(np.arange(B), list(range(B)))
    rng = np.random.default_rng(0)
    shape = (B, core.n_agents, 4)

    def run() -> int:
        for _ in range(steps):
            ended = np.flatnonzero(core.needs_reset)
            if len(ended):
                core.reset(ended, [None] * len(ended))
            core.step(rng.uniform(-1.0, 1.0, shape))
        return steps * B * core.n_agents

    run()
    return run


def vmas_batched(B: int, steps: int) -> Callable[[], int]:
    import torch
    import vmas

    env = vmas.make_env("navigation", num_envs=B, device="cpu", continuous_actions=True, n_agents=5, seed=0)
    env.reset()

    def run() -> int:
        for _ in range(steps):
            env.step([env.get_random_action(a) for a in env.agents])
        return steps * B * len(env.agents)

    with torch.no_grad():
        run()
    return run


def breakdown(B: int, steps: int, **overrides: float) -> None:
    """Print where a batched step's time goes: resets, the flight kernel, the post-step kernel."""
    from climb_env.flight import cascade
    from climb_env.sim import kernels
    from climb_env.config.schema import load_config
    from climb_env.sim.core import ClimbCore

    spent = {"resets": 0.0, "flight kernel": 0.0, "post-step kernel": 0.0}

    def timed(name: str, fn: Callable) -> Callable:
        def call(*args: object) -> object:
            t = time.perf_counter()
            out = fn(*args)
            spent[name] += time.perf_counter() - t
            return out
        return call

    core = ClimbCore(load_config(CONFIG, wall_pool_size=64, **overrides), num_envs=B)
    core.reset(np.arange(B), list(range(B)))
    rng = np.random.default_rng(0)
    advance, post_step = cascade.advance, kernels.post_step
    cascade.advance, kernels.post_step = timed("flight kernel", advance), timed("post-step kernel", post_step)
    n_resets = 0
    try:
        for warm in (True, False):
            spent.update(dict.fromkeys(spent, 0.0))
            t = time.perf_counter()
            for _ in range(steps):
                ended = np.flatnonzero(core.needs_reset)
                t_reset = time.perf_counter()
                if len(ended):
                    core.reset(ended, [None] * len(ended))
                spent["resets"] += time.perf_counter() - t_reset
                n_resets += len(ended) * (not warm)
                core.step(rng.uniform(-1.0, 1.0, (B, core.n_agents, 4)))
            total = time.perf_counter() - t
    finally:
        cascade.advance, kernels.post_step = advance, post_step
    print(f"\n== where a step goes, B = {B}, {steps} steps after as many to warm up ==")
    for name, seconds in spent.items():
        print(f"{name:18s} {seconds / steps * 1e3:7.2f} ms/step  {seconds / total:5.0%}")
    rest = total - sum(spent.values())
    print(f"{'the rest':18s} {rest / steps * 1e3:7.2f} ms/step  {rest / total:5.0%}")
    print(f"{n_resets / steps:.1f} environments reset per step, {spent['resets'] / max(n_resets, 1) * 1e3:.2f} ms "
          f"each (walls from a pool of 64)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="fewer steps per repeat")
    parser.add_argument("--physics-rate", type=float, default=None, help="override the config's physics_rate (Hz)")
    parser.add_argument("--breakdown", action="store_true", help="only print where a batched step's time goes")
    args = parser.parse_args()
    k = 4 if args.quick else 1
    overrides = {} if args.physics_rate is None else {"physics_rate": args.physics_rate}
    if args.breakdown:
        breakdown(1024, 40 // k, **overrides)
        return
    import torch

    print(f"threads: torch {torch.get_num_threads()}, numba {__import__('numba').get_num_threads()}"
          + (f"; physics_rate {args.physics_rate:g} Hz" if overrides else ""))
    print("\n== single environment, ParallelEnv API, random actions (env-steps/s, median) ==")
    # Interleaved repeats, so that a loaded machine slows both alike; the ratio is the median of ratios.
    ours_run, mpe_run = climb_parallel(1000 // k, **overrides), mpe_parallel(1000 // k)
    pairs = [(median_rate(ours_run, 1), median_rate(mpe_run, 1)) for _ in range(args.repeats)]
    ours = statistics.median(p[0] for p in pairs)
    mpe = statistics.median(p[1] for p in pairs)
    print(f"climb-formation paper  {ours:10.0f}")
    print(f"MPE simple_spread N=5  {mpe:10.0f}")
    ratios = [a / b for a, b in pairs]
    print(f"ratio                  {statistics.median(ratios):10.2f}   (target >= 3; "
          f"per repeat {min(ratios):.2f}-{max(ratios):.2f})")

    print("\n== batched, CPU, random actions (agent-steps/s, median) ==")
    print(f"{'B':>6} {'ClimbCore':>12} {'VMAS nav':>12} {'ratio':>7}   (median of the interleaved repeats' ratios)")
    with torch.no_grad():
        for B in (256, 1024):
            steps = max(40 // k, 5)
            core_run, vmas_run = climb_batched(B, steps, **overrides), vmas_batched(B, steps)
            pairs = [(median_rate(core_run, 1), median_rate(vmas_run, 1)) for _ in range(args.repeats)]
            core = statistics.median(p[0] for p in pairs)
            vm = statistics.median(p[1] for p in pairs)
            ratios = [a / b for a, b in pairs]
            print(f"{B:>6} {core:12.0f} {vm:12.0f} {statistics.median(ratios):7.2f}   per repeat "
                  f"{min(ratios):.2f}-{max(ratios):.2f}" + ("   (target >= 1)" if B == 1024 else ""))


if __name__ == "__main__":
    main()
