"""The same two loops timed on two source trees of this project, interleaved, each run in its own
process: is one commit slower than another?

1. one environment through the ParallelEnv API, env-steps/s (paper scenario; random actions drawn
   once in advance so that the loop times the env, not `Box.sample`);
2. the batched core at B = 1,024 through the SB3 VecEnv, agent-steps/s (random actions, a
   64-wall pool as in training, ended environments reset in place).

Both use only the public API (`climb_env.parallel_env`, `climb_env.make_vec_env`), which a tree
before and after a refactor share. Make a tree of an older commit with
`git worktree add --detach /tmp/old <commit>`, then:

    .venv/bin/python benchmarks/compare_trees.py /tmp/old . [--repeats 7] [--b-set safety__filter=false]

Each repeat runs tree A then tree B (alternating which goes first); the ratio B / A is the median
of the per-repeat ratios, with their range. Run it on an idle machine: a loaded host slows the
two trees differently from minute to minute.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

#: Run inside the child process: prints one JSON line {"single": env-steps/s, "batched": agent-steps/s}.
CHILD = r"""
import json, sys, time
import numpy as np
import climb_env

config, single_steps, batched_steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
overrides = json.loads(sys.argv[4])
rng = np.random.default_rng(0)

env = climb_env.parallel_env(config, **overrides)
env.reset(seed=0)
actions = rng.uniform(-1, 1, (single_steps, len(env.possible_agents), 4)).astype(np.float32)

def single():
    for k in range(single_steps):
        if not env.agents:
            env.reset()
        env.step({a: actions[k, i] for i, a in enumerate(env.agents)})

venv = climb_env.make_vec_env(1024, config, wall_pool_size=64, **overrides)
venv.seed(0)
venv.reset()
batched_actions = rng.uniform(-1, 1, (8, venv.num_envs, 4))

def batched():
    for k in range(batched_steps):
        venv.step(batched_actions[k % 8])

out = {}
for name, run, units in (("single", single, single_steps), ("batched", batched, batched_steps * venv.num_envs)):
    run()  # warm-up: numba caches, the wall pool
    t = time.perf_counter()
    run()
    out[name] = units / (time.perf_counter() - t)
print(json.dumps(out))
"""


def run_tree(tree: Path, single_steps: int, batched_steps: int, overrides: dict[str, object]) -> dict[str, float]:
    """The child's figures on `tree` (imported first through PYTHONPATH), in a fresh process."""
    config = str(tree / "configs" / "paper.yaml")
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.run([sys.executable, "-c", CHILD, config, str(single_steps), str(batched_steps),
                           json.dumps(overrides)],
                          cwd=tree, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"the benchmark failed in {tree}:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _overrides(parser: argparse.ArgumentParser, items: list[str], flag: str) -> dict[str, object]:
    """KEY=JSON items as a dict; a malformed one is a usage error naming it."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        try:
            if not sep or not key:
                raise ValueError
            out[key] = json.loads(value)
        except ValueError:
            parser.error(f"{flag} {item!r}: expected KEY=JSON, e.g. safety__filter=false")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("tree_a", type=Path, help="the reference tree (e.g. the older commit)")
    p.add_argument("tree_b", type=Path, help="the tree to compare with it")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--single-steps", type=int, default=3000)
    p.add_argument("--batched-steps", type=int, default=30)
    p.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                   help="a scenario override for both trees, e.g. safety__filter=false")
    p.add_argument("--b-set", action="append", default=[], metavar="KEY=JSON",
                   help="a scenario override for tree B only (a key tree A lacks)")
    args = p.parse_args()
    both = _overrides(p, args.set, "--set")
    b_overrides = {**both, **_overrides(p, args.b_set, "--b-set")}
    a_runs: list[dict[str, float]] = []
    b_runs: list[dict[str, float]] = []
    for r in range(args.repeats):
        order = [(args.tree_a, a_runs, both), (args.tree_b, b_runs, b_overrides)]
        for tree, runs, overrides in order if r % 2 == 0 else order[::-1]:
            runs.append(run_tree(tree.resolve(), args.single_steps, args.batched_steps, overrides))
    print(f"{args.repeats} interleaved repeats; A = {args.tree_a} {both or ''}, B = {args.tree_b} {b_overrides or ''}")
    for key, unit in (("single", "env-steps/s, one env, ParallelEnv"), ("batched", "agent-steps/s, B = 1,024")):
        a = [run[key] for run in a_runs]
        b = [run[key] for run in b_runs]
        ratios = [y / x for x, y in zip(a, b)]
        print(f"  {unit:36s} A {statistics.median(a):10,.0f}   B {statistics.median(b):10,.0f}   "
              f"B/A {statistics.median(ratios):.3f} ({min(ratios):.3f}-{max(ratios):.3f})")


if __name__ == "__main__":
    main()
