"""The safety filter's cost: the batched step with the filter on and off (issue 11: <= 15 % at B = 1,024).

Run: `PYTHONPATH=$PWD .venv/bin/python benchmarks/safety.py [--envs 1024] [--steps 50] [--repeats 5]
[--config configs/paper.yaml] [--level waypoint]`.

`ClimbCore` as in benchmarks/env.py (a pool of 64 walls, random actions, ended environments
reset in place, resets not timed). Like is compared with like: one core (the filter configured)
runs the episodes, and each step is timed twice from the same state, with the filter switched off
(then the state put back) and on (the step kept), in alternating order. Two separate cores would
not compare like with like: without the filter random actions crash within seconds, so the
unfiltered core's UAVs sit mostly at fresh starts, away from the rock, where the step's own
queries (clearance, rays) are cheaper, and that core resets many more environments. Also timed:
the filter kernel alone on the core's commands, lazily casting its rays (the default) and casting
all of them (`S_ALL_RAYS`, the reference the lazy casting equals). Prints the medians over the
repeats of the mean seconds per step and of the kernel's per-call median, the median of the
per-repeat ratios, and the median over all steps of each pair's ratio (the two halves of a pair
run back to back, so it is the figure least moved by the machine's load). Figures are only
meaningful on an idle machine.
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


def _snapshot(core) -> dict:
    """The core's mutable step state (what a step reads and writes), copied."""
    return {name: value.copy() for name, value in core.step_state._asdict().items()}


def _restore(core, snapshot: dict) -> None:
    for name, value in snapshot.items():
        getattr(core.step_state, name)[...] = value


def paired_seconds_per_step(core, steps: int, rng: np.random.Generator) -> tuple[list[float], list[float]]:
    """Seconds of each of `steps` random-action `core.step`s with the filter on and off, both from the
    same state (resets excluded); the run continues from the filtered step."""
    from climb_env.sim.autoreset import reset_ended

    shape = (core.num_envs, core.n_agents, 4)
    spent: dict[bool, list[float]] = {True: [], False: []}
    for n in range(steps):
        reset_ended(core)
        actions = rng.uniform(-1.0, 1.0, shape)
        before = _snapshot(core)
        for filtered in ((False, True) if n % 2 else (True, False)):
            _restore(core, before)
            core.filter_on = filtered
            t = time.perf_counter()
            core.step(actions)
            spent[filtered].append(time.perf_counter() - t)
            if filtered:
                after = _snapshot(core)
        _restore(core, after)
        core.filter_on = True  # a reset computes the climber's reserve only with the filter on
    return spent[True], spent[False]


def filter_seconds(core, steps: int, rng: np.random.Generator, all_rays: bool = False) -> list[float]:
    """Seconds of each of `steps` calls of the filter kernel alone, on the commands of random actions
    at the core's state (`all_rays`: every ray cast, not only those that can bind)."""
    from climb_env.sim import kernels, safety

    constants = core.run.filter.copy()
    constants[safety.S_ALL_RAYS] = float(all_rays)
    shape = (core.num_envs, core.n_agents, 4)
    spent = []
    for _ in range(steps):
        _, _, _, command = kernels.pre_step(rng.uniform(-1.0, 1.0, shape), core.run, core.episode, core.step_state)
        t = time.perf_counter()
        safety.filter_commands(core.run._replace(filter=constants), core.wall_record(), core.coarse_walls(),
                               core.episode, core.step_state, command)
        spent.append(time.perf_counter() - t)
    return spent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, default=ROOT / "configs" / "paper.yaml")
    parser.add_argument("--level", choices=("waypoint", "velocity"), default="waypoint")
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    core = make_core(args.config, args.level, args.envs, True)
    rng = np.random.default_rng(0)
    paired_seconds_per_step(core, 3, rng)  # warm-up: JIT compilation, caches
    filter_seconds(core, 3, rng, all_rays=True)
    t_on, t_off, t_filter, t_all, ratios, step_ratios = [], [], [], [], [], []
    mean, med = statistics.mean, statistics.median
    for _ in range(args.repeats):
        a, b = paired_seconds_per_step(core, args.steps, rng)
        t_on.append(mean(a))
        t_off.append(mean(b))
        ratios.append(mean(a) / mean(b))
        step_ratios += [x / y for x, y in zip(a, b)]
        t_filter.append(med(filter_seconds(core, args.steps, rng)))
        t_all.append(med(filter_seconds(core, args.steps, rng, all_rays=True)))
    print(f"{args.config.name}, {args.level}, B = {args.envs}, {args.steps} steps x {args.repeats} repeats")
    print(f"step, filter on : {1e3 * med(t_on):8.2f} ms")
    print(f"step, filter off: {1e3 * med(t_off):8.2f} ms")
    print(f"filter kernel   : {1e3 * med(t_filter):8.2f} ms ({100 * med(t_filter) / med(t_off):.1f} % of the "
          f"unfiltered step)")
    print(f"  all rays cast : {1e3 * med(t_all):8.2f} ms")
    print(f"on / off        : {med(ratios):8.3f} (median of per-repeat ratios of the mean step)")
    print(f"on / off, paired: {med(step_ratios):8.3f} (median over the steps of on / off from the same state)")


if __name__ == "__main__":
    main()
