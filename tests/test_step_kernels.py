"""The fused post-step kernel against the numpy reference (measure, reward_terms, observe)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from climb_env import dynamics, step_kernels
from climb_env.config import load_config
from climb_env.core import ClimbCore
from climb_env.scenario import REWARD_TERMS

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
FAST = {"physics_rate": 100.0, "wall__length": 60.0}


def _scramble(core: ClimbCore, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random UAV states around each climber (some inside the rock, some tilted past MAX_TILT),
    random step indices, last actions and previous positions."""
    B, N = core.num_envs, core.n_agents
    core.step_count[:] = rng.integers(0, core.max_steps + 1, B)
    c = core.climber_xy[np.arange(B), core.step_count]
    s = core.state
    s[:, 0:2] = np.repeat(c, N, axis=0) + rng.uniform(-25.0, 25.0, (B * N, 2))
    s[:, 2] = core.config.geometry.climber_height + rng.uniform(-20.0, 20.0, B * N)
    s[:, dynamics.VEL] = rng.normal(0.0, 3.0, (B * N, 3))
    s[:, dynamics.EULER] = rng.uniform(-1.6, 1.6, (B * N, 3)) * [1.0, 1.0, 2.0]
    s[:, dynamics.RATES] = rng.normal(0.0, 2.0, (B * N, 3))
    core.last_action[:] = rng.uniform(-1.0, 1.0, core.last_action.shape)
    prev_xy = s[:, 0:2] + rng.normal(0.0, 0.5, (B * N, 2))
    change = rng.uniform(-2.0, 2.0, core.last_action.shape)
    diverged = rng.random((B, N)) < 0.1
    return prev_xy, change, diverged


@pytest.mark.parametrize(
    "overrides",
    [{}, {"n_agents": 1}, {"n_agents": 3, "observation__include_shs": True}, {"sensors__uav_rays": 0}],
)
def test_fused_post_step_matches_numpy_reference(overrides: dict) -> None:
    cfg = load_config(CONFIGS / "paper.yaml", **FAST, **overrides)
    core = ClimbCore(cfg, num_envs=4)
    core.reset(np.arange(4), [3, 4, 5, 6])
    rng = np.random.default_rng(len(overrides))
    checked_contact = checked_occluded = 0
    for _ in range(5):
        prev_xy, change, diverged = _scramble(core, rng)
        q, terms, rewards, terminated, obs = core.reference_post_step(prev_xy, change, diverged)
        got_obs, f, flags, got_terms, got_rewards = step_kernels.post_step(
            core.bank._arrays(), core.state, prev_xy, diverged.reshape(-1), core.climber_xy, core.climber_normal,
            core.climber_velocity, core.step_count, core.last_action, change, core._others,
            core._uav_ray_dirs, core._climber_ray_dirs, core._obs_start, core._constants, core.obs_dim,
        )
        np.testing.assert_allclose(f[step_kernels.F_DISTANCE], q.distance_to_climber, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(f[step_kernels.F_NEAREST], q.nearest_uav, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(f[step_kernels.F_CLEARANCE], q.wall_clearance, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(f[step_kernels.F_GAP], q.spread_gap, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(flags[step_kernels.B_OCCLUDED], q.occluded)
        np.testing.assert_array_equal(flags[step_kernels.B_IN_FOV], q.in_fov)
        np.testing.assert_array_equal(flags[step_kernels.B_CONTACT], q.contact)
        np.testing.assert_array_equal(flags[step_kernels.B_LOST], q.lost)
        np.testing.assert_array_equal(flags[step_kernels.B_TERMINATED], terminated)
        for k, name in enumerate(REWARD_TERMS):
            np.testing.assert_allclose(got_terms[k], terms[name], rtol=1e-12, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(got_rewards, rewards, rtol=1e-12, atol=1e-9)
        shs = core.obs_slices["shs"]
        np.testing.assert_allclose(got_obs[..., : shs.start], obs[..., : shs.start], rtol=1e-6, atol=1e-6)
        checked_contact += int(q.contact.sum())
        checked_occluded += int(q.occluded.sum())
    # The random states did exercise both sides of the wall queries.
    assert checked_contact > 0 and checked_occluded > 0


def test_parallel_and_serial_kernels_agree() -> None:
    """B large enough for the parallel kernel: the same results as the serial one, bit for bit."""
    cfg = load_config(CONFIGS / "paper.yaml", **FAST, wall_pool_size=4)
    B = 40
    core = ClimbCore(cfg, num_envs=B)
    core.reset(np.arange(B), list(range(B)))
    prev_xy, change, diverged = _scramble(core, np.random.default_rng(1))
    args = (core.bank._arrays(), core.state, prev_xy, diverged.reshape(-1), core.climber_xy, core.climber_normal,
            core.climber_velocity, core.step_count, core.last_action, change, core._others,
            core._uav_ray_dirs, core._climber_ray_dirs, core._obs_start, core._constants)
    outs = []
    for kernel in (step_kernels._post_step_parallel, step_kernels._post_step_serial):
        obs = np.empty((B, core.n_agents, core.obs_dim), np.float32)
        f, flags = np.empty((4, B, core.n_agents)), np.empty((5, B, core.n_agents), np.bool_)
        terms, rewards = np.empty((len(REWARD_TERMS), B, core.n_agents)), np.empty((B, core.n_agents))
        kernel(*args, obs, f, flags, terms, rewards)
        outs.append((obs, f, flags, terms, rewards))
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("action_type", ["waypoint", "velocity", "attitude", "rotor"])
def test_pre_step_matches_numpy_command(action_type: str) -> None:
    cfg = load_config(CONFIGS / "paper.yaml", **FAST, action_type=action_type)
    core = ClimbCore(cfg, num_envs=3)
    core.reset(np.arange(3), [1, 2, 3])
    rng = np.random.default_rng(2)
    _scramble(core, rng)
    core.step_count[0] = core.max_steps  # the last step: the index stays in range
    actions = rng.uniform(-1.5, 1.5, (3, core.n_agents, 4))
    a, t_next, prev_state, cmd = step_kernels.pre_step(
        actions, core.state, core.climber_xy, core.climber_velocity, core.step_count, core.max_steps,
        core.level, core._command_scales,
    )
    np.testing.assert_array_equal(a, np.clip(actions, -1.0, 1.0))
    np.testing.assert_array_equal(t_next, np.minimum(core.step_count + 1, core.max_steps))
    np.testing.assert_array_equal(prev_state, core.state)
    idx = np.arange(3)
    expected = core._command(a.reshape(-1, 4), core.climber_xy[idx, t_next], core.climber_velocity[idx, t_next])
    np.testing.assert_allclose(cmd, expected, rtol=1e-12, atol=1e-9)
