"""Held-out evaluation during training, from the env's own per-step quantities.

One episode per environment, all run together in one `ClimbCore`; an
environment that ends early (a contact, a lost UAV) stops contributing. The
metric names follow `climb-eval` where they overlap (occlusion_rate,
separation_violation_rate, target_violation_rate, collision_rate,
attitude_rate_rms, mean_return).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from climb_env import dynamics
from climb_env.config import EnvConfig
from train.envs import make_core


def evaluate_policy_fn(
    act: Callable[[np.ndarray], np.ndarray], config: EnvConfig, episodes: int, seed: int = 0
) -> dict[str, float]:
    """Per-step rates over `episodes` held-out episodes under the deterministic `act`.

    occlusion_rate: fraction of UAV-steps whose sight line meets the rock;
    separation / target violation: nearest UAV < da, climber distance < dc;
    collision_rate: fraction of episodes with a wall contact; attitude_rate_rms:
    RMS roll/pitch rate, rad/s (camera shake); mean_return: per-UAV return.
    """
    core = make_core(config, episodes)
    ids = np.arange(episodes)
    core.reset(ids, [seed + k for k in range(episodes)])
    N = config.n_agents
    active = np.ones(episodes, dtype=bool)
    collided = np.zeros(episodes, dtype=bool)
    lost = np.zeros(episodes, dtype=bool)
    sums = {"occluded": 0.0, "separation": 0.0, "target": 0.0, "rates2": 0.0, "fov": 0.0}
    count = 0
    returns = np.zeros(episodes)
    obs = core.observe()
    g = config.geometry
    for _ in range(core.max_steps):
        actions = act(obs.reshape(episodes * N, -1)).reshape(episodes, N, -1)
        result = core.step(actions)
        q = result.quantities
        w = active[:, None]
        count += int(active.sum()) * N
        sums["occluded"] += float((q.occluded & w).sum())
        sums["fov"] += float((q.in_fov & w).sum())
        sums["separation"] += float(((q.nearest_uav < g.da) & w).sum())
        sums["target"] += float(((q.distance_to_climber < g.dc) & w).sum())
        rates = core.state[:, dynamics.RATES].reshape(episodes, N, 3)[..., :2]
        sums["rates2"] += float((np.sum(rates**2, axis=-1) * w).sum())
        returns += np.where(active, result.rewards.mean(axis=1), 0.0)
        collided |= active & result.quantities.contact.any(axis=1)
        lost |= active & result.quantities.lost.any(axis=1)
        ended = np.flatnonzero(core.needs_reset)
        active[ended] = False
        if not active.any():
            break
        if len(ended):
            # The core steps all environments together; finished ones are restarted and ignored.
            core.reset(ended, [None] * len(ended))
        obs = result.observations
        if len(ended):
            obs = core.observe()
    count = max(count, 1)
    return {
        "mean_return": float(returns.mean()),
        "occlusion_rate": sums["occluded"] / count,
        "fov_rate": sums["fov"] / count,
        "separation_violation_rate": sums["separation"] / count,
        "target_violation_rate": sums["target"] / count,
        "collision_rate": float(collided.mean()),
        "lost_rate": float(lost.mean()),
        "attitude_rate_rms": float(np.sqrt(sums["rates2"] / (2 * count))),
    }
