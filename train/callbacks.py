"""SB3 callbacks: reward-term and episode-return logging, held-out evaluation, checkpoints.

All per-step work is array arithmetic over the VecEnv's slots (no Python loop
over UAVs or environments); the raw (unnormalised) rewards and terms come from
the env's `last_result`, so logged returns are in the env's own units.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from climb_env.config.schema import EnvConfig
from climb_env.vec_env import ClimbVecEnv
from evaluation.adapters import ArrayPolicy
from evaluation.runner import mean_metrics

if TYPE_CHECKING:
    from train.run_store import CurveLog


def climb_venv(env: VecEnv) -> ClimbVecEnv:
    """The ClimbVecEnv under any SB3 VecEnv wrappers."""
    while not isinstance(env, ClimbVecEnv):
        env = env.venv
    return env


class RewardTermsCallback(BaseCallback):
    """Logs each reward term's mean per rollout and the per-UAV episode return (raw reward).

    Episode returns also go to `curve` (curve.csv: timesteps, mean return) for the training-curve plot.
    """

    def __init__(self, curve: "CurveLog", window: int = 200) -> None:
        super().__init__()
        self.curve = curve
        self.window = window
        self._sums: dict[str, float] = {}
        self._count = 0
        self._returns: np.ndarray | None = None
        self._lengths: np.ndarray | None = None
        self._done_returns: list[float] = []
        self._done_lengths: list[float] = []

    def _on_training_start(self) -> None:
        n = self.training_env.num_envs
        self._returns = np.zeros(n)
        self._lengths = np.zeros(n)

    def _on_step(self) -> bool:
        result = climb_venv(self.training_env).last_result
        for name, value in result.terms.items():
            self._sums[name] = self._sums.get(name, 0.0) + float(value.mean())
        self._count += 1
        self._returns += result.rewards.reshape(-1)
        self._lengths += 1
        dones = self.locals["dones"]
        if dones.any():
            # Keep one return per environment (its UAVs' mean), not one per slot.
            n_agents = climb_venv(self.training_env).n_agents
            ended = dones.reshape(-1, n_agents).all(axis=1)
            per_env = self._returns.reshape(-1, n_agents).mean(axis=1)[ended]
            self._done_returns.extend(per_env.tolist())
            self._done_lengths.extend(self._lengths.reshape(-1, n_agents)[ended, 0].tolist())
            self._done_returns = self._done_returns[-self.window:]
            self._done_lengths = self._done_lengths[-self.window:]
            self._returns[dones] = 0.0
            self._lengths[dones] = 0.0
        return True

    def _on_rollout_end(self) -> None:
        for name, total in self._sums.items():
            self.logger.record(f"reward_terms/{name}", total / max(self._count, 1))
        self._sums, self._count = {}, 0
        if self._done_returns:
            mean_return = float(np.mean(self._done_returns))
            mean_length = float(np.mean(self._done_lengths))
            self.logger.record("rollout/ep_return_mean", mean_return)
            self.logger.record("rollout/ep_len_mean", mean_length)
            self.curve.append(self.num_timesteps, mean_return, mean_length)


class SafePointCallback(BaseCallback):
    """Calls `check()` after every env step: where a noted Ctrl-C / SIGTERM is raised
    (`evaluation.interrupts.interrupts_at_safe_points`)."""

    def __init__(self, check: Callable[[], None]) -> None:
        super().__init__()
        self.check = check

    def _on_step(self) -> bool:
        self.check()
        return True


class PeriodicCallback(BaseCallback):
    """Calls `action(num_timesteps)` every `interval` agent-steps (checked at rollout ends)."""

    def __init__(self, interval: int, action: Callable[[int], None], start: int = 0) -> None:
        super().__init__()
        self.interval = interval
        self.action = action
        self._next = (start // interval + 1) * interval if interval > 0 else None

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        if self._next is not None and self.num_timesteps >= self._next:
            self.action(self.num_timesteps)
            self._next = (self.num_timesteps // self.interval + 1) * self.interval


class EvalCallback(PeriodicCallback):
    """Evaluates the current deterministic policy on held-out walls; logs `eval/*`."""

    def __init__(
        self,
        interval: int,
        eval_config: EnvConfig,
        episodes: int,
        make_policy: Callable[[], Callable[[np.ndarray], np.ndarray]],
        metrics_path: Path,
        start: int = 0,
    ) -> None:
        super().__init__(interval, self._evaluate, start)
        self.eval_config = eval_config
        self.episodes = episodes
        self.make_policy = make_policy
        self.metrics_path = metrics_path

    def _evaluate(self, timesteps: int) -> None:
        policy = ArrayPolicy("current", self.make_policy())
        metrics = mean_metrics(self.eval_config, policy, range(self.episodes))
        for name, value in metrics.items():
            self.logger.record(f"eval/{name}", value)
        self.logger.dump(timesteps)
        header = ["timesteps", *metrics]
        if self.metrics_path.exists():
            with open(self.metrics_path, newline="") as f:
                old = next(csv.reader(f), None)
            if old != header:
                # A resumed run whose metrics changed: keep the old rows under their own header.
                self.metrics_path.replace(self.metrics_path.with_suffix(f".before_{timesteps}.csv"))
        new = not self.metrics_path.exists()
        with open(self.metrics_path, "a", newline="") as f:
            writer = csv.writer(f)
            if new:
                writer.writerow(header)
            writer.writerow([timesteps, *metrics.values()])


def vecnormalize_of(env: VecEnv) -> VecNormalize | None:
    """The VecNormalize wrapper in `env`'s chain, if any."""
    while isinstance(env, VecEnv) and not isinstance(env, ClimbVecEnv):
        if isinstance(env, VecNormalize):
            return env
        env = env.venv
    return None
