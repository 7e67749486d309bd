"""Held-out evaluation during training, with `climb-eval`'s metrics (`evaluation.metrics`).

One episode per environment, all run together in one `ClimbCore`; an
environment that ends early (a contact, a lost UAV) is cut at that step, as
`climb-eval` ends the episode there. The SHS-based metrics (shs_containment,
angular_coverage) are left to `climb-eval`: they need a per-step SHS sweep.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from evaluation.metrics import attitude_rate_rms, reconstruction_quality, separation_violation_rate, target_violation_rate
from climb_env.flight import dynamics
from climb_env.config.schema import EnvConfig
from climb_env.sim.core import ClimbCore


def evaluate_policy_fn(
    act: Callable[[np.ndarray], np.ndarray], config: EnvConfig, episodes: int, seed: int = 0
) -> dict[str, float]:
    """The mean over `episodes` held-out episodes (seeds seed..seed+episodes-1) of the
    per-episode metrics of `evaluation.metrics` under the deterministic `act`:
    occlusion_rate, out_of_fov_rate, collision_rate (UAV-episodes with a contact),
    separation_violation_rate (pair-steps < da), target_violation_rate (UAV-steps
    < dc), attitude_rate_rms (rad/s), reconstruction_error (m), episode_return, episode_seconds.
    """
    core = ClimbCore(config, episodes)
    core.reset(np.arange(episodes), [seed + k for k in range(episodes)])
    N, T = config.n_agents, core.max_steps
    z_c = config.geometry.climber_height
    positions = np.zeros((T, episodes, N, 3))
    rates = np.zeros((T, episodes, N, 3))
    climber = np.zeros((T, episodes, 3))
    occluded = np.zeros((T, episodes, N), dtype=bool)
    in_fov = np.zeros((T, episodes, N), dtype=bool)
    rewards = np.zeros((T, episodes, N))
    contact = np.zeros((episodes, N), dtype=bool)
    length = np.full(episodes, T)
    active = np.ones(episodes, dtype=bool)
    obs = core.observe()
    for t in range(T):
        result = core.step(act(obs.reshape(episodes * N, -1)).reshape(episodes, N, -1))
        q = result.quantities
        state = core.state.reshape(episodes, N, dynamics.STATE_DIM)
        positions[t], rates[t] = state[..., dynamics.POS], state[..., dynamics.RATES]
        climber[t] = np.c_[core.climber_eye(), np.full(episodes, z_c)]
        occluded[t], in_fov[t], rewards[t] = q.occluded, q.in_fov, result.rewards
        contact |= active[:, None] & q.contact
        ended = np.flatnonzero(core.needs_reset & active)
        length[ended] = t + 1
        active[ended] = False
        if not active.any():
            break
        if core.needs_reset.any():
            # The core steps every environment together: finished ones restart, their steps are not recorded.
            core.reset(np.flatnonzero(core.needs_reset), [None] * int(core.needs_reset.sum()))
        obs = core.observe()
    g, cam = config.geometry, config.camera
    per_episode = []
    for b in range(episodes):  # a handful of episodes, once per evaluation: not a hot path
        n = length[b]
        distance = np.linalg.norm(positions[:n, b] - climber[:n, b, None, :], axis=-1)
        sees = ~occluded[:n, b] & in_fov[:n, b]
        recon, _ = reconstruction_quality(positions[:n, b], climber[:n, b], sees, cam.focal_px, cam.pixel_noise)
        per_episode.append({
            "episode_return": float(rewards[:n, b].sum(axis=0).mean()),
            "episode_seconds": n * config.control_dt,
            "occlusion_rate": float(occluded[:n, b].mean()),
            "out_of_fov_rate": float(1.0 - in_fov[:n, b].mean()),
            "collision_rate": float(contact[b].mean()),
            "separation_violation_rate": separation_violation_rate(positions[:n, b], g.da),
            "target_violation_rate": target_violation_rate(distance, g.dc),
            "attitude_rate_rms": attitude_rate_rms(rates[:n, b]),
            "reconstruction_error": np.nan if recon is None else recon,
        })
    return {k: float(np.nanmean([e[k] for e in per_episode])) for k in per_episode[0]}
