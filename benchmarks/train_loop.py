"""Where a PPO training run's time goes: env steps, policy forward, updates (the learning issue).

Run: `PYTHONPATH=$PWD .venv/bin/python benchmarks/train_loop.py [--config configs/train/ppo_velocity_filter.yaml]
[--rollouts 3] [--set KEY=VALUE ...]`.

Builds the run exactly as `climb-train` does (`train.session`: the VecEnv, VecNormalize, the SB3
model, torch threads and OMP_WAIT_POLICY as the CLI sets them), then per rollout times
`collect_rollouts` (n_steps vector steps: the env and the policy's forward pass together) and
`train` (the PPO epochs), and separately n_steps env steps with random actions (the env alone);
forward = collection - env. The periodic held-out evaluation is not in it: its cost is
`eval.episodes` episodes every `eval.interval` agent-steps, each the env alone at B = 1 per
episode. Prints medians over the rollouts, in ms per rollout and agent-steps/s. Figures are only
meaningful on an idle machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, default=ROOT / "configs" / "train" / "ppo_velocity_filter.yaml")
    parser.add_argument("--rollouts", type=int, default=3)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as climb-train sets it, before torch loads
    import torch
    from stable_baselines3.common.callbacks import CallbackList

    from train.config import load_train_config
    from train.session import _make_env, _new_model

    config = load_train_config(args.config, args.set)
    torch.set_num_threads(config.torch_threads)
    env = _make_env(config, None)
    with tempfile.TemporaryDirectory() as tb:
        model = _new_model(config, env, Path(tb))
        _, callback = model._setup_learn(10**9, CallbackList([]), reset_num_timesteps=True, tb_log_name="bench")
        callback.on_training_start(locals(), globals())
        per_rollout = config.n_steps * model.env.num_envs
        collect, update, env_only = [], [], []
        rng = np.random.default_rng(0)
        for r in range(args.rollouts + 1):  # the first: warm-up
            t = time.perf_counter()
            model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=config.n_steps)
            t_collect = time.perf_counter() - t
            t = time.perf_counter()
            model.train()
            t_update = time.perf_counter() - t
            shape = (model.env.num_envs,) + model.env.action_space.shape
            t = time.perf_counter()
            for _ in range(config.n_steps):
                model.env.step(rng.uniform(-1.0, 1.0, shape).astype(np.float32))
            t_env = time.perf_counter() - t
            model._last_obs = model.env.reset()
            if r:
                collect.append(t_collect)
                update.append(t_update)
                env_only.append(t_env)
    med = statistics.median
    c, u, e = med(collect), med(update), med(env_only)
    print(f"{args.config.name}: {config.n_envs} envs x {config.env().n_agents} UAVs, n_steps {config.n_steps}, "
          f"{per_rollout} agent-steps a rollout, {args.rollouts} rollouts")
    print(f"env steps (random actions)  : {1e3 * e:9.1f} ms  ({per_rollout / e:9.0f} agent-steps/s)")
    print(f"policy forward (collection - env): {1e3 * max(c - e, 0.0):4.1f} ms")
    print(f"collection (env + forward)  : {1e3 * c:9.1f} ms  ({per_rollout / c:9.0f} agent-steps/s)")
    print(f"updates ({config.n_epochs} epochs)         : {1e3 * u:9.1f} ms")
    print(f"whole loop                  : {1e3 * (c + u):9.1f} ms  ({per_rollout / (c + u):9.0f} agent-steps/s)")


if __name__ == "__main__":
    main()
