"""RLlib throughput against the SB3 loop: PPO agent-steps/s (collection + updates) of `climb-train`'s two
backends, and RLlib's sampling alone by env-runner count.

Run: `.venv/bin/python benchmarks/rllib.py [--runners 1 2] [--agent-steps 200000] [--repeats 2]`.

Every figure comes from a fresh process (RLlib's with its own local Ray); the configurations are
interleaved across repeats (reversed order on odd repeats). The training figures are
`climb-train`'s own line (`python -m train.cli`, agent-steps/s over the training loop, Ray's
start and the algorithm's build not counted): `configs/train/ppo.yaml` for SB3 (the native
VecEnv) and `configs/train/rllib_ppo.yaml` for RLlib at each runner count. Sampling alone is
RLlib's `synchronous_parallel_sample` over the env runners, `--sample-rounds` rounds after a
warm-up one. Figures are only meaningful on an idle machine: the host's load is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TRAIN_CONFIGS = {"sb3": ROOT / "configs" / "train" / "ppo.yaml", "rllib": ROOT / "configs" / "train" / "rllib_ppo.yaml"}
RATE = re.compile(r"([0-9.]+) agent-steps/s")


def train_rate(backend: str, runners: int, agent_steps: int) -> tuple[float, float]:
    """climb-train's agent-steps/s for `agent_steps` agent-steps, in a fresh process, and (RLlib) the
    rate after its first iteration (the runners' first resets and warm-up), from curve.csv (else nan)."""
    sets = [f"total_timesteps={agent_steps}"]
    sets += ["progress_bar=false"] if backend == "sb3" else [f"rllib.num_env_runners={runners}"]
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "train.cli", "--config", str(TRAIN_CONFIGS[backend]), "--out", f"{tmp}/run"]
        for item in sets:
            cmd += ["--set", item]
        out = _run(cmd)
        steady = float("nan")
        curve = Path(tmp) / "run" / "curve.csv"
        if backend == "rllib":
            rows = [line.split(",") for line in curve.read_text().splitlines()[1:]]
            if len(rows) >= 2:
                steady = (int(rows[-1][1]) - int(rows[0][1])) / (float(rows[-1][4]) - float(rows[0][4]))
    return float(RATE.findall(out)[-1]), steady


def sample_rate_here(runners: int, rounds: int) -> float:
    """Agent-steps/s of RLlib's sampling alone over `runners` env runners (0: the driver), in this process."""
    import climb_env.rllib  # noqa: F401  (first: the thread settings precede torch)
    from ray.rllib.execution.rollout_ops import synchronous_parallel_sample

    from train import rllib_backend
    from train.config import load_train_config

    config = load_train_config(TRAIN_CONFIGS["rllib"], [f"rllib.num_env_runners={runners}"])
    rllib_backend.connect(config.rllib)
    algo = rllib_backend.build_algorithm(config)
    group = algo.env_runner_group
    batch = config.rllib.train_batch_size * config.env().n_agents
    sample = {"worker_set": group, "max_env_steps": batch, "_uses_new_env_runners": True}
    synchronous_parallel_sample(**sample)  # warm-up: kernels, actors
    t, steps = time.perf_counter(), 0
    for _ in range(rounds):
        episodes = synchronous_parallel_sample(**sample)
        steps += sum(len(e) for e in episodes)
    seconds = time.perf_counter() - t
    print(f"sampled {steps} agent-steps in {seconds:.2f} s", file=sys.stderr)
    rate = steps / seconds
    algo.stop()
    return rate


def sample_rate(runners: int, rounds: int) -> float:
    cmd = [sys.executable, __file__, "--child-sample", str(runners), "--sample-rounds", str(rounds)]
    return float(json.loads(_run(cmd).strip().splitlines()[-1])["rate"])


def _run(cmd: list[str]) -> str:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return done.stdout


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runners", type=int, nargs="+", default=[1, 2])
    p.add_argument("--agent-steps", type=int, default=200_000, help="per training figure")
    p.add_argument("--sample-rounds", type=int, default=3)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--child-sample", type=int, default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child_sample is not None:
        print(json.dumps({"rate": sample_rate_here(args.child_sample, args.sample_rounds)}))
        return
    cases = [("train", "sb3", 0)] + [("train", "rllib", r) for r in args.runners]
    cases += [("sample", "rllib", r) for r in args.runners]
    rates: dict[tuple[str, str, int], list[float]] = {c: [] for c in cases}
    steadies: dict[tuple[str, str, int], list[float]] = {}
    print(f"load before: {os.getloadavg()}; PPO on the paper scenario, agent-steps/s", flush=True)
    for k in range(args.repeats):
        for case in cases if k % 2 == 0 else cases[::-1]:
            kind, backend, runners = case
            steady = float("nan")
            if kind == "train":
                rate, steady = train_rate(backend, runners, args.agent_steps)
                steadies.setdefault(case, []).append(steady)
            else:
                rate = sample_rate(runners, args.sample_rounds)
            rates[case].append(rate)
            after = f"  after the 1st iteration {steady:8.0f}" if steady == steady else ""
            print(f"  repeat {k}: {label(*case):48s} {rate:8.0f}{after}   (load {os.getloadavg()[0]:.2f})", flush=True)
    medians = {case: statistics.median(values) for case, values in rates.items()}
    print(f"medians of {args.repeats}")
    for case, value in medians.items():
        print(f"  {label(*case):48s} {value:8.0f}")
    sb3 = medians[("train", "sb3", 0)]
    for r in args.runners:
        steady = statistics.median(steadies[("train", "rllib", r)])
        print(f"  RLlib / SB3, {r} runner(s): {medians[('train', 'rllib', r)] / sb3:.2f}x "
              f"(after RLlib's first iteration: {steady:.0f} agent-steps/s, {steady / sb3:.2f}x)")
    if len(args.runners) > 1:
        low, high = args.runners[0], args.runners[-1]
        ratio = medians[("sample", "rllib", high)] / medians[("sample", "rllib", low)]
        print(f"  sampling, {high} runners / {low}: {ratio:.2f}x")


def label(kind: str, backend: str, runners: int) -> str:
    if backend == "sb3":
        return "SB3 on the native VecEnv (ppo.yaml)"
    what = "PPO training (rllib_ppo.yaml)" if kind == "train" else "sampling alone"
    return f"RLlib {what}, {runners} env runner{'s' if runners != 1 else ''}"


if __name__ == "__main__":
    main()
