"""The fused kernels against their numpy spelling (task.py and sim/reference.py): decode, measure,
reward terms, episode ends, observe."""

from __future__ import annotations


import numpy as np
import pytest

from climb_env.flight import dynamics
from climb_env.sim import reset_kernels
from climb_env.sim import kernels, nearest_record
from climb_env.geometry import bank_queries
from climb_env.sim.core import ClimbCore
from climb_env.sim import reference
from climb_env.sim.step_data import Moved
from climb_env.sim.task import ACTION_TYPES, END_CAUSES, REWARD_TERMS, ActionContext, decode_actions

pytestmark = pytest.mark.reference


def _scramble(core: ClimbCore, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random UAV states around each climber (some inside the rock, some tilted past MAX_TILT, some
    diverged to NaN), random step indices and last actions: (the state before the step, the actions)."""
    B, N = core.num_envs, core.n_agents
    core.step_count[:] = rng.integers(0, core.max_steps + 1, B)
    core.step_count[0] = core.max_steps  # the time limit
    c = core.climber_xy[np.arange(B), core.step_count]
    s = core.state
    s[:, 0:2] = np.repeat(c, N, axis=0) + rng.uniform(-25.0, 25.0, (B * N, 2))
    s[:, 2] = core.config.geometry.climber_height + rng.uniform(-20.0, 20.0, B * N)
    s[:, dynamics.VEL] = rng.normal(0.0, 3.0, (B * N, 3))
    s[:, dynamics.EULER] = rng.uniform(-1.6, 1.6, (B * N, 3)) * [1.0, 1.0, 2.0]
    s[:, dynamics.RATES] = rng.normal(0.0, 2.0, (B * N, 3))
    core.integral[:] = rng.normal(0.0, 1.0, core.integral.shape)
    core.last_action[:] = rng.uniform(-1.0, 1.0, core.last_action.shape)
    prev_state = s.copy()
    prev_state[:, 0:2] += rng.normal(0.0, 0.5, (B * N, 2))
    bad = rng.random(B * N) < 0.1
    bad[rng.integers(B * N)] = True
    s[bad, rng.integers(0, dynamics.STATE_DIM)] = np.nan
    return prev_state, rng.uniform(-1.0, 1.0, core.last_action.shape)


def _post_step(core: ClimbCore, prev_state: np.ndarray, action: np.ndarray, needs_reset: np.ndarray,
               filtered: np.ndarray) -> tuple:
    step = core.step_state._replace(needs_reset=needs_reset)
    return kernels.post_step(core.run, core.wall_record(), core.episode, step,
                             Moved(action, prev_state, core.step_count.copy(), filtered))


@pytest.mark.parametrize(
    "overrides",
    [{}, {"n_agents": 1}, {"n_agents": 3, "observation__include_shs": True}, {"sensors__uav_rays": 0}],
)
def test_fused_post_step_matches_numpy_reference(overrides: dict, coarse_config) -> None:
    cfg = coarse_config(**overrides, reward__filter_activity=0.7)  # every term weighs in the reward
    core = ClimbCore(cfg, num_envs=4)
    core.reset(np.arange(4), [3, 4, 5, 6])
    rng = np.random.default_rng(len(overrides))
    seen = dict.fromkeys(["contact", "occluded", "diverged", "truncated", "ended"], 0)
    for _ in range(6):
        prev_state, action = _scramble(core, rng)
        before = (core.state.copy(), core.integral.copy())
        needs_reset = np.zeros(core.num_envs, dtype=bool)
        filtered = rng.random(needs_reset.shape + (core.n_agents,)) < 0.5
        obs, f, flags, cause, got_terms, rewards = _post_step(core, prev_state, action, needs_reset, filtered)
        after = (core.state.copy(), core.integral.copy())
        core.state[:], core.integral[:] = before
        ref, ended = reference.post_step(core, prev_state, action, filtered)
        np.testing.assert_array_equal(after[0], core.state)  # the same rows restored
        np.testing.assert_array_equal(after[1], core.integral)
        q = ref.quantities
        np.testing.assert_allclose(f[kernels.F_DISTANCE], q.distance_to_climber, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(f[kernels.F_NEAREST], q.nearest_uav, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(f[kernels.F_CLEARANCE], q.wall_clearance, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(f[kernels.F_GAP], q.spread_gap, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(flags[kernels.B_OCCLUDED], q.occluded)
        np.testing.assert_array_equal(flags[kernels.B_IN_FOV], q.in_fov)
        np.testing.assert_array_equal(flags[kernels.B_CONTACT], q.contact)
        np.testing.assert_array_equal(flags[kernels.B_LOST], q.lost)
        np.testing.assert_array_equal(flags[kernels.B_UAV_CONTACT], q.uav_contact)
        np.testing.assert_array_equal(flags[kernels.B_CLIMBER_CONTACT], q.climber_contact)
        np.testing.assert_array_equal(cause, ref.end_cause)
        np.testing.assert_array_equal(flags[kernels.B_TERMINATED], ref.terminated)
        np.testing.assert_array_equal(flags[kernels.B_TRUNCATED], ref.truncated)
        np.testing.assert_array_equal(needs_reset, ended)
        for k, name in enumerate(REWARD_TERMS):
            np.testing.assert_allclose(got_terms[k], ref.terms[name], rtol=1e-12, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(rewards, ref.rewards, rtol=1e-12, atol=1e-9)
        shs = core.obs_slices["shs"]
        np.testing.assert_allclose(obs[..., : shs.start], ref.observations[..., : shs.start], rtol=1e-6, atol=1e-6)
        seen["contact"] += int(q.contact.sum())
        seen["occluded"] += int(q.occluded.sum())
        seen["diverged"] += int(flags[kernels.B_DIVERGED].sum())
        seen["truncated"] += int(ref.truncated.sum())
        seen["ended"] += int(ended.sum())
        for name in END_CAUSES:
            seen.setdefault(f"cause {name}", 0)
            seen[f"cause {name}"] += int((cause == END_CAUSES.index(name)).sum())
    # The random states did exercise both sides of every branch (alone, a UAV is never truncated
    # by another's failure, and rarely survives to the time limit).
    # The random states are too far apart for UAV-UAV and UAV-climber contact, which
    # test_contact_causes_end_the_episode drives directly.
    # ("time_limit" too: test_hovering_to_the_time_limit.)
    for name in ("none", "uav_contact", "climber_contact", "time_limit"):
        del seen[f"cause {name}"]
    if cfg.n_agents == 1:
        del seen["truncated"], seen["cause mate_ended"]
    assert all(seen.values()), seen


def test_parallel_and_serial_kernels_agree(coarse_config) -> None:
    """B large enough for the parallel kernel: the same results as the serial one, bit for bit."""
    cfg = coarse_config(wall_pool_size=4)
    B = 40
    core = ClimbCore(cfg, num_envs=B)
    core.reset(np.arange(B), list(range(B)))
    prev_state, action = _scramble(core, np.random.default_rng(1))
    before = (core.state.copy(), core.integral.copy())
    filtered = np.arange(B * core.n_agents).reshape(B, core.n_agents) % 3 == 0
    moved = Moved(action, prev_state, core.step_count.copy(), filtered)
    outs = []
    for kernel in (kernels._post_step_parallel, kernels._post_step_serial):
        core.state[:], core.integral[:] = before
        out = kernels.StepOutputs(
            np.empty((B, core.n_agents, core.obs_dim), np.float32), np.empty((kernels.N_FLOATS, B, core.n_agents)),
            np.empty((kernels.N_FLAGS, B, core.n_agents), np.bool_), np.empty((B, core.n_agents), np.int8),
            np.empty((len(REWARD_TERMS), B, core.n_agents)), np.empty((B, core.n_agents)))
        step = core.step_state._replace(
            needs_reset=np.zeros(B, dtype=bool),
            noted=np.empty((B * core.n_agents, nearest_record.noted_width(len(core.uav_ray_dirs)))))
        kernel(core.run, core.wall_record(), core.episode, step, moved, out)
        outs.append((*out, step.needs_reset, core.state.copy(), step.noted))
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("action_type", ["waypoint", "velocity", "attitude", "rotor"])
def test_pre_step_matches_numpy_command(action_type: str, coarse_config) -> None:
    cfg = coarse_config(action_type=action_type)
    core = ClimbCore(cfg, num_envs=3)
    core.reset(np.arange(3), [1, 2, 3])
    rng = np.random.default_rng(2)
    _scramble(core, rng)
    core.step_count[0] = core.max_steps  # the last step: the index stays in range
    actions = rng.uniform(-1.5, 1.5, (3, core.n_agents, 4))
    a, t_next, prev_state, cmd = kernels.pre_step(actions, core.run, core.episode, core.step_state)
    np.testing.assert_array_equal(a, np.clip(actions, -1.0, 1.0))
    np.testing.assert_array_equal(t_next, np.minimum(core.step_count + 1, core.max_steps))
    np.testing.assert_array_equal(prev_state, core.state)
    idx = np.repeat(np.arange(3), core.n_agents)
    ctx = ActionContext(core.state[:, 0:2], core.climber_xy[idx, t_next[idx]], core.climber_velocity[idx, t_next[idx]])
    expected = decode_actions(action_type, a.reshape(-1, 4), ctx, _scales(core))
    np.testing.assert_allclose(cmd, expected, rtol=1e-12, atol=1e-9)


def _scales(core: ClimbCore):  # noqa: ANN202
    from climb_env.sim.task import ActionScales

    return ActionScales.of(core.config, core.params)


@pytest.mark.parametrize("action_type", list(ACTION_TYPES))
def test_encode_inverts_decode(action_type: str, coarse_config) -> None:
    """Each action type's encode (the baseline's way back from a command) undoes its decode."""
    cfg = coarse_config(action_type=action_type)
    core = ClimbCore(cfg, num_envs=1)
    rng = np.random.default_rng(7)
    K = 50
    ctx = ActionContext(rng.uniform(-20, 20, (K, 2)), rng.uniform(-5, 5, (K, 2)), rng.normal(0, 1, (K, 2)))
    # Inside the range, and yaw offsets short of +-180 deg (where the wrap makes the sign ambiguous).
    a = rng.uniform(-0.95, 0.95, (K, 4))
    kind = ACTION_TYPES[action_type]
    cmd = kind.decode(a, ctx, _scales(core))
    assert cmd.shape == (K, kind.command_width)
    np.testing.assert_allclose(kind.encode(cmd, ctx, _scales(core)), a, atol=1e-12)


def test_reset_observation_is_the_step_kernels(coarse_config) -> None:
    """The first observation after a reset (kernels.observe) equals the numpy spelling, and a step's."""
    cfg = coarse_config(n_agents=3, observation__include_shs=True)
    core = ClimbCore(cfg, num_envs=3)
    core.reset(np.arange(3), [11, 12, 13])
    np.testing.assert_allclose(core.observe(), reference.observe(core), rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(core.observe([2, 0]), core.observe()[[2, 0]])
    result = core.step(np.zeros((3, 3, 4)))
    np.testing.assert_array_equal(result.observations, core.observe())


def test_contact_causes_end_the_episode(coarse_config) -> None:
    """Two UAVs driven together end the episode with "uav_contact"; one flown onto the climber,
    with "climber_contact"; their mates with "mate_ended"."""
    cfg = coarse_config(n_agents=3, action_type="velocity")
    core = ClimbCore(cfg, num_envs=2)
    core.reset(np.arange(2), [5, 6])
    eye = core.climber_eye()
    z = cfg.geometry.climber_height
    # Env 0: UAVs 0 and 1 almost on top of each other; env 1: UAV 2 0.7 m out from the climber's
    # body (closer than the radii's 0.8 m) and 0.75 m from the rock (clear of the 0.5 m contact).
    core.state[0, 0:3] = core.state[1, 0:3] + [0.1, 0.0, 0.0]
    out = eye[1] + 0.7 * core.climber_normal[1, 0]
    core.state[5, 0:3] = [out[0], out[1], z]
    result = core.step(np.zeros((2, 3, 4)))
    names = [[END_CAUSES[c] for c in row] for row in result.end_cause]
    assert names[0] == ["uav_contact", "uav_contact", "mate_ended"]
    assert names[1] == ["mate_ended", "mate_ended", "climber_contact"]
    assert result.terminated.tolist() == [[True, True, False], [False, False, True]]
    assert core.needs_reset.all()


def test_air_normals_match_numpy_reference() -> None:
    from climb_env.sim.core import NORMAL_SMOOTHING
    from climb_env.geometry.generator import generate_wall

    wall = generate_wall(5, length=60.0)
    rng = np.random.default_rng(3)
    # Inside, at and beyond both ends (clamped), and exactly on vertices.
    s = np.concatenate([rng.uniform(-2.0, wall.length + 2.0, 500), [0.0, wall.length], wall.cumulative_length[::50]])
    got = reset_kernels.air_normals(wall, s, NORMAL_SMOOTHING)
    np.testing.assert_allclose(got, reference.air_normals(wall, s), rtol=0, atol=1e-12)
    on_wall = (s >= 0.0) & (s <= wall.length)  # beyond an end by > 1 m the chord is a point
    np.testing.assert_allclose(np.hypot(*got[on_wall].T), 1.0, atol=1e-12)


def test_spaced_clear_points_match_a_python_loop(coarse_config) -> None:
    from climb_env.geometry.queries import signed_distance

    cfg = coarse_config(wall_pool_size=8)
    core = ClimbCore(cfg, num_envs=2)
    core.reset(np.arange(2), [1, 2])
    rng = np.random.default_rng(4)
    for trial in range(20):
        b = trial % 2
        c = core.climber_xy[b, 0]
        pts = c + rng.uniform(-12.0, 12.0, (rng.integers(0, 60), 2))
        n, gap, need = int(rng.integers(1, 8)), float(rng.uniform(1.0, 6.0)), float(rng.uniform(0.5, 3.0))
        clear = signed_distance(core.bank, np.full(len(pts), b), pts, 20.0) > need
        expected: list[np.ndarray] = []
        for p, ok in zip(pts, clear):
            if ok and len(expected) < n and all(np.hypot(*(p - q)) >= gap for q in expected):
                expected.append(p)
        got = reset_kernels.spaced_clear_points(core.bank.arrays(), b, pts, n, gap, need, 20.0)
        np.testing.assert_array_equal(got, np.array(expected).reshape(-1, 2))


def test_pruned_nearest_segment_gives_the_reference_answer(coarse_config) -> None:
    """Same (segment, t, squared distance) as spatial.nearest_segment, bit for bit, near and far."""
    from climb_env.geometry.segment_grid import nearest_segment

    cfg = coarse_config(wall_pool_size=8)
    core = ClimbCore(cfg, num_envs=3)
    core.reset(np.arange(3), [0, 1, 2])
    points, _, origin, cells, shape, start, items, skip, np_, nc_, ni_, nk_, slot_row = core.bank.arrays()
    rng = np.random.default_rng(5)
    for b in range(3):
        wall, s = core.walls[b], slot_row[b]
        lo, hi = wall.points.min(axis=0) - 30.0, wall.points.max(axis=0) + 30.0
        near = wall.points[rng.integers(0, len(wall), 300)] + rng.normal(0.0, 0.3, (300, 2))
        on = wall.points[rng.integers(0, len(wall), 50)]  # exactly on vertices: ties between two segments
        for x, y in np.concatenate([rng.uniform(lo, hi, (700, 2)), near, on]):
            args = (points, origin[s], cells[s], shape[s, 0], shape[s, 1], start, items, x, y,
                    s * np_, s * nc_, s * ni_, skip, s * nk_)
            assert bank_queries.nearest_segment_pruned(*args) == nearest_segment(*args)


def test_hovering_to_the_time_limit(coarse_config) -> None:
    """UAVs holding still (zero velocity commands) end by the time limit, every one "time_limit"."""
    cfg = coarse_config(n_agents=3, action_type="velocity", episode_seconds=0.4)
    core = ClimbCore(cfg, num_envs=2)
    core.reset(np.arange(2), [5, 6])
    for _ in range(core.max_steps):
        result = core.step(np.zeros((2, 3, 4)))
    assert result.truncated.all() and not result.terminated.any()
    assert {END_CAUSES[c] for c in result.end_cause.ravel()} == {"time_limit"}
