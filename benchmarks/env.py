"""Environment throughput, side by side with PettingZoo's MPE and VMAS in one run.

1. env-steps/s of the ParallelEnv (paper scenario, random actions from the
   action spaces, resets when an episode ends) and of MPE's `simple_spread`
   with N = 5 (package `mpe2`) under the same loop. Target: >= 3x MPE.
2. agent-steps/s of the batched `ClimbCore` at B = 256 and 1,024 (random
   actions, ended environments reset in place) and of VMAS's `navigation`
   with 5 agents at the same B on CPU. Target: >= VMAS at B = 1,024.

mpe2 (>= 1.2: `simple_spread_v4`) and vmas are the `bench` extra (`pip install -e .[bench]`).
Run: `.venv/bin/python benchmarks/env.py [--repeats 5] [--quick] [--physics-rate HZ] [--breakdown]`.
Every measurement runs in a fresh process of its own (one library's threads, caches and
allocator never touch another's), and the peers are interleaved: each repeat measures ours and
theirs in turn, alternating who goes first. Ratios are medians of per-repeat ratios.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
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
    from mpe2 import simple_spread_v4

    return parallel_loop(simple_spread_v4.parallel_env(N=5, continuous_actions=True, max_cycles=25), steps)


def climb_batched(B: int, steps: int, pool: int = 256, **overrides: float) -> Callable[[], int]:
    """`pool` walls drawn from seeds 0..pool-1; 0: a fresh wall every episode."""
    from climb_env.config.schema import load_config
    from climb_env.sim.autoreset import reset_ended
    from climb_env.sim.core import ClimbCore

    core = ClimbCore(load_config(CONFIG, wall_pool_size=pool, **overrides), num_envs=B)
    core.reset(np.arange(B), list(range(B)))
    rng = np.random.default_rng(0)
    shape = (B, core.n_agents, 4)

    def run() -> int:
        for _ in range(steps):
            reset_ended(core)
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
    """Print where a batched step's time goes: resets, the decode, the safety filter, the flight kernel,
    the post-step kernel (measure, rewards, ends, observe)."""
    from climb_env.flight import cascade
    from climb_env.sim import kernels, safety
    from climb_env.config.schema import load_config
    from climb_env.sim.autoreset import reset_ended
    from climb_env.sim.core import ClimbCore

    spent = {"resets": 0.0, "decode kernel": 0.0, "safety filter": 0.0, "flight kernel": 0.0, "post-step kernel": 0.0}

    def timed(name: str, fn: Callable) -> Callable:
        def call(*args: object, **kwargs: object) -> object:
            t = time.perf_counter()
            out = fn(*args, **kwargs)
            spent[name] += time.perf_counter() - t
            return out
        return call

    core = ClimbCore(load_config(CONFIG, wall_pool_size=64, **overrides), num_envs=B)
    core.reset(np.arange(B), list(range(B)))
    rng = np.random.default_rng(0)
    patched = ((cascade, "advance", "flight kernel"), (kernels, "post_step", "post-step kernel"),
               (kernels, "pre_step", "decode kernel"), (safety, "filter_commands", "safety filter"))
    originals = [getattr(module, name) for module, name, _ in patched]
    for (module, name, label), fn in zip(patched, originals):
        setattr(module, name, timed(label, fn))
    n_resets = 0
    try:
        for warm in (True, False):
            spent.update(dict.fromkeys(spent, 0.0))
            t = time.perf_counter()
            for _ in range(steps):
                t_reset = time.perf_counter()
                ended = reset_ended(core).env_ids
                spent["resets"] += time.perf_counter() - t_reset
                n_resets += len(ended) * (not warm)
                core.step(rng.uniform(-1.0, 1.0, (B, core.n_agents, 4)))
            total = time.perf_counter() - t
    finally:
        for (module, name, _), fn in zip(patched, originals):
            setattr(module, name, fn)
    print(f"\n== where a step goes, B = {B}, {steps} steps after as many to warm up ==")
    for name, seconds in spent.items():
        print(f"{name:18s} {seconds / steps * 1e3:7.2f} ms/step  {seconds / total:5.0%}")
    rest = total - sum(spent.values())
    print(f"{'the rest':18s} {rest / steps * 1e3:7.2f} ms/step  {rest / total:5.0%}")
    print(f"{n_resets / steps:.1f} environments reset per step, {spent['resets'] / max(n_resets, 1) * 1e3:.2f} ms "
          f"each (walls from a pool of 64)")


PEERS = ("climb_parallel", "mpe_parallel", "climb_batched", "vmas_batched")


def measure_here(peer: str, B: int, steps: int, pool: int, overrides: dict[str, float]) -> float:
    """One rate of one peer, in this process (the child side of `measure`)."""
    if peer == "climb_parallel":
        run = climb_parallel(steps, **overrides)
    elif peer == "mpe_parallel":
        run = mpe_parallel(steps)
    elif peer == "climb_batched":
        run = climb_batched(B, steps, pool, **overrides)
    else:
        import torch

        torch.set_grad_enabled(False)
        run = vmas_batched(B, steps)
    return median_rate(run, 1)


def measure(peer: str, B: int, steps: int, pool: int, overrides: dict[str, float]) -> float:
    """One rate of `peer`, measured in a fresh Python process."""
    cmd = [sys.executable, __file__, "--child", peer, "--B", str(B), "--steps", str(steps), "--pool", str(pool)]
    if "physics_rate" in overrides:
        cmd += ["--physics-rate", str(overrides["physics_rate"])]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return float(json.loads(out.strip().splitlines()[-1])["rate"])


def interleaved(ours: tuple, theirs: tuple, repeats: int) -> list[tuple[float, float]]:
    """(ours, theirs) rates per repeat, each in its own process; odd repeats measure theirs first."""
    pairs = []
    for r in range(repeats):
        if r % 2:
            b = measure(*theirs)
            a = measure(*ours)
        else:
            a = measure(*ours)
            b = measure(*theirs)
        pairs.append((a, b))
    return pairs


def report(label_ours: str, label_theirs: str, pairs: list[tuple[float, float]], target: str) -> None:
    ratios = [a / b for a, b in pairs]
    print(f"  {label_ours:28s} {statistics.median(p[0] for p in pairs):10.0f}")
    print(f"  {label_theirs:28s} {statistics.median(p[1] for p in pairs):10.0f}")
    print(f"  {'ratio':28s} {statistics.median(ratios):10.2f}   (per repeat {min(ratios):.2f}-{max(ratios):.2f}; {target})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="fewer steps per repeat")
    parser.add_argument("--physics-rate", type=float, default=None, help="override the config's physics_rate (Hz)")
    parser.add_argument("--breakdown", action="store_true", help="only print where a batched step's time goes")
    parser.add_argument("--child", choices=PEERS, help=argparse.SUPPRESS)
    parser.add_argument("--B", type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--pool", type=int, default=256, help=argparse.SUPPRESS)
    args = parser.parse_args()
    k = 4 if args.quick else 1
    overrides = {} if args.physics_rate is None else {"physics_rate": args.physics_rate}
    if args.child:
        print(json.dumps({"rate": measure_here(args.child, args.B, args.steps, args.pool, overrides)}))
        return
    if args.breakdown:
        breakdown(1024, 40 // k, **overrides)
        return
    print("each figure from its own process, peers interleaved"
          + (f"; physics_rate {args.physics_rate:g} Hz" if overrides else ""))
    print("\n== single environment, ParallelEnv API, random actions (env-steps/s, median) ==")
    steps = 1000 // k
    pairs = interleaved(("climb_parallel", 1, steps, 256, overrides), ("mpe_parallel", 1, steps, 0, {}), args.repeats)
    report("climb-formation paper", "MPE simple_spread_v4 N=5", pairs, "target >= 3")
    print("\n== batched, CPU, random actions (agent-steps/s, median) ==")
    steps = max(40 // k, 5)
    for B in (256, 1024):
        theirs = ("vmas_batched", B, steps, 0, {})
        for pool, label in ((256, "a 256-wall pool"), (0, "fresh walls")):
            print(f"B = {B}, ClimbCore with {label}")
            pairs = interleaved(("climb_batched", B, steps, pool, overrides), theirs, args.repeats)
            report(f"ClimbCore ({label})", "VMAS navigation, 5 agents", pairs,
                   "target >= 1" if B == 1024 else "no target")


if __name__ == "__main__":
    main()
