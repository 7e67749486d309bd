"""Test oracles: the readable numpy spelling of the simulation wing's kernels, each named after the
kernel it checks (tests/sim/test_step_kernels.py compares them).

- `measure` and `observe`: the step kernel's `_measure` (task.py's `measure` on a core) and
  `_observe` (with task.py's `reward_terms`, `total_reward` and `episode_ends`, `post_step` is the
  whole `kernels.post_step`);
- `air_normals`: `reset_kernels.air_normals`.

Nothing outside the tests calls them.
"""

from __future__ import annotations

import numpy as np

from climb_env.flight import dynamics
from climb_env.geometry.queries import ray_cast
from climb_env.geometry.wall import Wall
from climb_env.sim.core import MAX_TILT, NORMAL_SMOOTHING, ClimbCore, StepResult
from climb_env.sim.task import (
    TermScales, StepQuantities, bearing, episode_ends, reward_terms, total_reward,
)
from climb_env.sim.task import measure as task_measure


def measure(core: ClimbCore, prev_xy: np.ndarray | None = None) -> StepQuantities:
    """`task.measure` on the core's current state (`kernels._measure`'s oracle)."""
    return task_measure(core.bank, core.state, core.climber_eye(), core.config, prev_xy)


def observe(core: ClimbCore) -> np.ndarray:
    """(B, N, obs_dim) float32 observations of every environment (the table of `env.py`)."""
    cfg = core.config
    B, N = core.num_envs, core.n_agents
    l = cfg.geometry.shs_radius
    rows = core.state.reshape(B, N, dynamics.STATE_DIM)
    pos, vel = rows[..., dynamics.POS], rows[..., dynamics.VEL]
    euler, rates = rows[..., dynamics.EULER], rows[..., dynamics.RATES]
    c, vc = core.climber_now()
    eye = core.climber_eye()
    c3 = np.c_[c, np.full(B, cfg.geometry.climber_height)]
    yaw = euler[..., 2]
    look_error = bearing(pos[..., :2], eye[:, None, :]) - yaw
    sl = core.obs_slices
    out = np.zeros((B, N, core.obs_dim), dtype=np.float32)
    out[..., sl["relative_position"]] = (pos - c3[:, None, :]) / l
    out[..., sl["velocity"]] = vel / cfg.action.max_speed
    out[..., sl["roll_pitch"]] = euler[..., :2]
    out[..., sl["sin_cos_yaw"]] = np.stack([np.sin(yaw), np.cos(yaw)], axis=-1)
    out[..., sl["body_rates"]] = rates / np.pi
    out[..., sl["sin_cos_look_error"]] = np.stack([np.sin(look_error), np.cos(look_error)], axis=-1)
    out[..., sl["climber_velocity"]] = (vc / cfg.action.max_speed)[:, None, :]
    others = pos[:, core.run.others, :] - pos[:, :, None, :]
    out[..., sl["other_uavs"]] = (others / l).reshape(B, N, 3 * (N - 1))
    reach = cfg.sensors.ray_range
    for name, origins, dirs in (("uav_ranges", pos[..., :2].reshape(B * N, 2), core.uav_ray_dirs),
                                ("climber_ranges", eye, core.climber_ray_dirs)):
        k, R = len(origins), len(dirs)
        if R == 0:
            continue
        slots = np.repeat(np.arange(B), k // B * R)
        hits = ray_cast(core.bank, slots, np.repeat(origins, R, axis=0), np.tile(dirs, (k, 1)), reach) / reach
        hits = hits.reshape(B, -1, R)
        out[..., sl[name]] = hits if name == "uav_ranges" else hits.reshape(B, 1, R)
    out[..., sl["last_action"]] = core.last_action
    if cfg.observation.include_shs:
        out[..., sl["shs"]] = core.shs_features(np.arange(B))[:, None, :]
    return out


def post_step(core: ClimbCore, prev_state: np.ndarray, action: np.ndarray,
              filter_active: np.ndarray | None = None) -> tuple[StepResult, np.ndarray]:
    """`kernels.post_step` in numpy, from the state the dynamics reached (restoring diverged rows in
    place, as the step does), the step index already advanced, under the clipped `action`;
    `filter_active` (B, N) bool: the safety filter changed the command (None: it did not).

    Returns the step's result and the (B,) environments that ended; `needs_reset` is not touched.
    """
    B, N = core.num_envs, core.n_agents
    diverged = ~(np.isfinite(core.state).all(axis=1) & np.isfinite(core.integral).all(axis=1))
    core.state[diverged] = prev_state[diverged]
    core.integral[diverged] = 0.0
    q = measure(core, prev_state[:, 0:2])
    rates = core.state[:, dynamics.RATES].reshape(B, N, 3)[..., :2]
    terms = reward_terms(q, rates, action - core.last_action, TermScales.of(core.config), filter_active)
    rewards = total_reward(terms, core.config.reward)
    euler = core.state[:, dynamics.EULER].reshape(B, N, 3)
    flipped = (np.abs(euler[..., 0]) > MAX_TILT) | (np.abs(euler[..., 1]) > MAX_TILT) | diverged.reshape(B, N)
    terminated, truncated, cause = episode_ends(q, flipped, core.step_count >= core.max_steps)
    saved = core.last_action.copy()
    core.last_action[:] = action
    obs = observe(core)
    core.last_action[:] = saved
    return StepResult(obs, rewards, terminated, truncated, cause, terms, q), (terminated | truncated).any(axis=1)


def air_normals(wall: Wall, s: np.ndarray) -> np.ndarray:
    """Unit normals into the air at arc lengths s, from a chord of +-NORMAL_SMOOTHING m."""
    ends = wall.point_at(np.concatenate([s + NORMAL_SMOOTHING, s - NORMAL_SMOOTHING]))  # one batched lookup
    chord = ends[: len(s)] - ends[len(s):]
    chord /= np.maximum(np.linalg.norm(chord, axis=1, keepdims=True), 1e-12)
    return np.c_[-chord[:, 1], chord[:, 0]]
