"""RLlib throughput: env-steps/s of PPO on the env (collection + updates), by env-runner count and
with or without climb_env's thread settings.

Run: `.venv/bin/python benchmarks/rllib.py [--runners 0 1 2] [--iterations 3] [--repeats 2]`.
Each figure comes from a fresh process starting its own local Ray; the configurations are
interleaved across repeats. `runners 0` samples in the driver (RLlib in-process); "threads kept"
is the same with `CLIMB_ENV_THREADS=keep` (OpenMP's default busy-waiting), the state before
climb_env arranged the thread settings.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
#: env steps per iteration: 2 paper-length episodes at 25 Hz is 3,000; keep iterations short.
BATCH = 1000


def measure_here(runners: int, iterations: int) -> float:
    """env-steps/s over `iterations` PPO iterations after a warm-up one, in this process."""
    import climb_env.rllib  # noqa: F401  (first: the thread settings precede torch)
    from train import rllib_backend
    from train.config import load_train_config

    sets = [f"env_config={ROOT / 'configs' / 'paper.yaml'}", f"rllib.num_env_runners={runners}",
            f"rllib.train_batch_size={BATCH}", f"rllib.minibatch_size={BATCH // 4}", "n_epochs=2",
            "rllib.num_cpus=2"]
    config = load_train_config(ROOT / "configs" / "train" / "rllib_ppo.yaml", sets)
    rllib_backend.connect(config.rllib)
    algo = rllib_backend.build_algorithm(config)
    algo.train()  # warm-up: kernels, actors
    start = rllib_backend.sampled_steps(algo.train())[0]
    t = time.perf_counter()
    for _ in range(iterations - 1):
        end = rllib_backend.sampled_steps(algo.train())[0]
    rate = (end - start) / (time.perf_counter() - t)
    algo.stop()
    return rate


def measure(runners: int, iterations: int, keep_threads: bool) -> float:
    env = dict(os.environ)
    env.pop("OMP_WAIT_POLICY", None)
    env.pop("KMP_BLOCKTIME", None)
    if keep_threads:
        env["CLIMB_ENV_THREADS"] = "keep"
    cmd = [sys.executable, __file__, "--child", str(runners), "--iterations", str(iterations)]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return float(json.loads(out.strip().splitlines()[-1])["rate"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runners", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child is not None:
        print(json.dumps({"rate": measure_here(args.child, args.iterations)}))
        return
    cases = [(r, False) for r in args.runners] + [(0, True)]
    rates: dict[tuple[int, bool], list[float]] = {c: [] for c in cases}
    print(f"RLlib PPO, paper scenario, {BATCH} env steps per iteration (env-steps/s incl. updates)", flush=True)
    for k in range(args.repeats):
        for case in cases if k % 2 == 0 else cases[::-1]:
            rates[case].append(measure(case[0], args.iterations, case[1]))
            print(f"  repeat {k}: {label(*case):58s} {rates[case][-1]:8.0f}", flush=True)
    print("medians")
    for case, values in rates.items():
        print(f"  {label(*case):58s} {statistics.median(values):8.0f}")


def label(runners: int, keep: bool) -> str:
    text = f"{runners} env runner{'s' if runners != 1 else ''}" + (" (in-process)" if runners == 0 else "")
    return text + (", threads kept (CLIMB_ENV_THREADS=keep)" if keep else "")


if __name__ == "__main__":
    main()
