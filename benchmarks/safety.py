"""The safety filter's cost: the batched step with the filter on and off (issue 11: <= 15 % at B = 1,024).

Run: `PYTHONPATH=$PWD .venv/bin/python benchmarks/safety.py [--envs 1024] [--steps 50] [--repeats 5]
[--config configs/paper.yaml] [--level waypoint]`.

`ClimbCore` as in benchmarks/env.py (a pool of 64 walls, random actions, ended environments
reset in place); each repeat times the filtered core then the unfiltered one (interleaved, so a
change in the machine's load hits both), and the filter kernel alone on the filtered core's
commands, lazily casting its rays (the default) and casting all of them (`S_ALL_RAYS`, the
reference the lazy casting equals). Prints the median seconds per step and the median of the
per-repeat ratios. Figures are only meaningful on an idle machine.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def make_core(config: Path, level: str, envs: int, filtered: bool):
    from climb_env.config.schema import load_config
    from climb_env.sim.core import ClimbCore

    cfg = load_config(config, wall_pool_size=64, action_type=level, safety={"filter": filtered})
    core = ClimbCore(cfg, num_envs=envs)
    core.reset(np.arange(envs), list(range(envs)))
    return core


def seconds_per_step(core, steps: int, rng: np.random.Generator) -> float:
    """Mean seconds of `core.step` over `steps` random-action steps (resets excluded)."""
    shape = (core.num_envs, core.n_agents, 4)
    spent = 0.0
    for _ in range(steps):
        ended = np.flatnonzero(core.needs_reset)
        if len(ended):
            core.reset(ended, [None] * len(ended))
        actions = rng.uniform(-1.0, 1.0, shape)
        t = time.perf_counter()
        core.step(actions)
        spent += time.perf_counter() - t
    return spent / steps


def filter_seconds(core, steps: int, rng: np.random.Generator, all_rays: bool = False) -> float:
    """Mean seconds of the filter kernel alone, on the commands of random actions at the core's state
    (`all_rays`: every ray cast, not only those that can bind)."""
    from climb_env.sim import kernels, safety

    constants = core._filter_constants.copy()
    constants[safety.S_ALL_RAYS] = float(all_rays)
    shape = (core.num_envs, core.n_agents, 4)
    spent = 0.0
    for _ in range(steps):
        _, _, _, command = kernels.pre_step(rng.uniform(-1.0, 1.0, shape), core.state, core.climber_xy,
                                            core.climber_velocity, core.step_count, core.max_steps, core.level,
                                            core._command_scales)
        t = time.perf_counter()
        safety.filter_commands(core.bank.arrays(), core.state, core.integral, command, constants, core._filter_rays,
                               core.climber_xy, core.step_count, core.climber_reserve)
        spent += time.perf_counter() - t
    return spent / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, default=ROOT / "configs" / "paper.yaml")
    parser.add_argument("--level", choices=("waypoint", "velocity"), default="waypoint")
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    on = make_core(args.config, args.level, args.envs, True)
    off = make_core(args.config, args.level, args.envs, False)
    rng = np.random.default_rng(0)
    for core in (on, off):  # warm-up: JIT compilation, caches
        seconds_per_step(core, 3, rng)
    filter_seconds(on, 3, rng, all_rays=True)
    t_on, t_off, t_filter, t_all, ratios = [], [], [], [], []
    for _ in range(args.repeats):
        a = seconds_per_step(on, args.steps, rng)
        b = seconds_per_step(off, args.steps, rng)
        t_on.append(a)
        t_off.append(b)
        ratios.append(a / b)
        t_filter.append(filter_seconds(on, args.steps, rng))
        t_all.append(filter_seconds(on, args.steps, rng, all_rays=True))
    med = statistics.median
    print(f"{args.config.name}, {args.level}, B = {args.envs}, {args.steps} steps x {args.repeats} repeats")
    print(f"step, filter on : {1e3 * med(t_on):8.2f} ms")
    print(f"step, filter off: {1e3 * med(t_off):8.2f} ms")
    print(f"filter kernel   : {1e3 * med(t_filter):8.2f} ms ({100 * med(t_filter) / med(t_off):.1f} % of the "
          f"unfiltered step)")
    print(f"  all rays cast : {1e3 * med(t_all):8.2f} ms")
    print(f"on / off        : {med(ratios):8.3f} (median of per-repeat ratios)")


if __name__ == "__main__":
    main()
