"""The readable numpy versions of the batched core's fused kernels, kept as the references the
tests compare the kernels with (tests/test_step_kernels.py):

- `reference_post_step`: `step_kernels.post_step` from `ClimbCore.measure`, `scenario.reward_terms`,
  `scenario.total_reward` and `ClimbCore.observe`;
- `reference_commands`: `step_kernels.pre_step`'s action scalings (the env's action table);
- `reference_air_normals`: `reset_kernels.air_normals`.
"""

from __future__ import annotations

import numpy as np

from climb_env.flight import cascade
from climb_env.flight import dynamics
from climb_env.sim.core import MAX_TILT, NORMAL_SMOOTHING, ClimbCore, StepResult
from climb_env.sim.task import bearing, reward_terms, total_reward
from climb_env.geometry.wall import Wall


def reference_post_step(core: ClimbCore, prev_state: np.ndarray, action: np.ndarray) -> tuple[StepResult, np.ndarray]:
    """The numpy reference of the fused `step_kernels.post_step`, from the state the dynamics
    reached (restoring diverged rows in place, as step does), the step index already advanced.

    Returns the step's result and the (B, N) environments' ends; `needs_reset` is not touched.
    """
    B, N = core.num_envs, core.n_agents
    diverged = ~(np.isfinite(core.state).all(axis=1) & np.isfinite(core.integral).all(axis=1))
    core.state[diverged] = prev_state[diverged]
    core.integral[diverged] = 0.0
    diverged = diverged.reshape(B, N)
    q = core.measure(prev_state[:, 0:2])
    rates = core.state[:, dynamics.RATES].reshape(B, N, 3)[..., :2]
    terms = reward_terms(q, rates, action - core.last_action, core.config)
    rewards = total_reward(terms, core.config)
    euler = core.state[:, dynamics.EULER].reshape(B, N, 3)
    flipped = (np.abs(euler[..., 0]) > MAX_TILT) | (np.abs(euler[..., 1]) > MAX_TILT)
    terminated = q.contact | q.lost | flipped | diverged
    env_failed = terminated.any(axis=1)
    time_up = (core.step_count >= core.max_steps) & ~env_failed
    truncated = (env_failed[:, None] & ~terminated) | time_up[:, None]
    saved, core.last_action = core.last_action, action
    obs = core.observe()
    core.last_action = saved
    return StepResult(obs, rewards, terminated, truncated, terms, q), env_failed | time_up


def reference_commands(core: ClimbCore, a: np.ndarray, c_next: np.ndarray, v_next: np.ndarray) -> np.ndarray:
    """Physical commands (B*N, C) for the controller from normalised actions (B*N, 4).

    The numpy reference of `step_kernels.pre_step` (tested against it)."""
    cfg, act = core.config, core.config.action
    N = core.n_agents
    c = np.repeat(c_next, N, axis=0)
    xy = core.state[:, 0:2]
    yaw = bearing(xy, c) + a[:, 3] * np.deg2rad(act.max_yaw_offset_deg)
    z_c = cfg.geometry.climber_height
    if core.level == cascade.LEVEL_POSITION:
        cmd = np.zeros((len(a), 7))  # target xyz, feed-forward velocity xyz, yaw
        cmd[:, 0:2] = c + act.waypoint_range * a[:, :2]
        cmd[:, 2] = z_c + act.altitude_range * a[:, 2]
        cmd[:, 3:5] = np.repeat(v_next, N, axis=0)
        cmd[:, 6] = yaw
        return cmd
    cmd = np.empty((len(a), 4))
    cmd[:, 3] = yaw
    if core.level == cascade.LEVEL_VELOCITY:
        cmd[:, :3] = act.max_speed * a[:, :3]
        return cmd
    if core.level == cascade.LEVEL_ATTITUDE:
        tilt = np.deg2rad(act.max_tilt_deg)
        cmd[:, 0] = core.params.mass * core.params.g * (1.0 + act.thrust_range * a[:, 0])
        cmd[:, 1:3] = tilt * a[:, 1:3]
        return cmd
    return 0.5 * (a + 1.0) * core.params.w_max


def reference_air_normals(wall: Wall, s: np.ndarray) -> np.ndarray:
    """Unit normals into the air at arc lengths s, from a chord of +-NORMAL_SMOOTHING m.

    The numpy reference of `reset_kernels.air_normals` (tested against it)."""
    ends = wall.point_at(np.concatenate([s + NORMAL_SMOOTHING, s - NORMAL_SMOOTHING]))  # one batched lookup
    chord = ends[: len(s)] - ends[len(s):]
    chord /= np.maximum(np.linalg.norm(chord, axis=1, keepdims=True), 1e-12)
    return np.c_[-chord[:, 1], chord[:, 0]]
