"""The PettingZoo ParallelEnv: API conformance, the observation table, reward terms, parity with the core."""

from __future__ import annotations

import re

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test, render_test
from pettingzoo.utils.conversions import parallel_to_aec

import climb_env
from climb_env.flight import dynamics
from climb_env import env as env_module
from climb_env.config.schema import ACTION_TYPE_NAMES, load_config
from climb_env.sim.core import CLIMBER_STANDOFF, ClimbCore
from climb_env.sim.task import observation_slices
from climb_env.sim import reference
from climb_env.sim.task import ACTION_TYPES, REWARD_TERMS, StepQuantities, TermScales, reward_terms
from climb_env.geometry.wall import Wall


def test_metadata(short_env) -> None:
    md = short_env().metadata
    assert re.fullmatch(r"[a-z_]+_v\d+", md["name"])
    assert set(md["render_modes"]) == {"human", "rgb_array"}
    assert md["render_fps"] > 0
    assert md["is_parallelizable"] is True


def test_parallel_api(short_env) -> None:
    parallel_api_test(short_env(action_type="velocity"), num_cycles=60)


def test_parallel_seed(short_env) -> None:
    parallel_seed_test(lambda: short_env(action_type="velocity"), num_cycles=20)


def test_render_through_aec_conversion(short_env) -> None:
    render_test(lambda render_mode=None: parallel_to_aec(short_env(render_mode=render_mode)))


def test_rgb_array_frame(short_env) -> None:
    env = short_env(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # something was drawn
    env.close()


# ------------------------------------------------------------ observation table
def _docstring_rows() -> list[tuple[str, str]]:
    """(what, size) of each row of the observation table in env.py's docstring."""
    return [(r[0], r[1]) for r in _table_rows("Observation space")]


def _table_rows(section: str) -> list[list[str]]:
    """The cells of each row of a table in env.py's docstring section, header and rule skipped."""
    text = env_module.__doc__.split(f"### {section}", 1)[1].split("###", 1)[0]
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in text.splitlines() if line.startswith("|")]
    return rows[2:]


def test_docstring_action_table_matches_the_registry() -> None:
    rows = _table_rows("Action space")
    assert [r[0] for r in rows] == list(ACTION_TYPES)
    for name, *columns in rows:
        assert tuple(columns) == ACTION_TYPES[name].columns, name


def test_the_scenarios_action_names_are_the_action_tables_rows() -> None:
    """config names the action types (to check a scenario without the simulation); task decodes them."""
    assert tuple(ACTION_TYPES) == ACTION_TYPE_NAMES


def test_docstring_table_matches_slices() -> None:
    cfg = load_config("paper", observation__include_shs=True, n_agents=4)
    slices = observation_slices(cfg)
    rows = _docstring_rows()
    assert len(rows) == len(slices)
    scope = {"N": cfg.n_agents, "uav_rays": cfg.sensors.uav_rays, "climber_rays": cfg.sensors.climber_rays}
    for (what, size), (name, sl) in zip(rows, slices.items()):
        assert eval(size.replace("(", "*("), {}, scope) == sl.stop - sl.start, (what, name)
    assert ClimbCore(cfg).obs_dim == slices["shs"].stop


def _brute_ray_cast(points: np.ndarray, origins: np.ndarray, dirs: np.ndarray, reach: float) -> np.ndarray:
    """First hit of each ray against every wall segment (no grid), capped at reach."""
    a, b = points[:-1], points[1:]
    e = b - a
    out = np.full(len(origins), reach)
    for k, (o, d) in enumerate(zip(origins, dirs)):
        denom = d[0] * e[:, 1] - d[1] * e[:, 0]
        w = a - o
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / denom
            u = (w[:, 0] * d[1] - w[:, 1] * d[0]) / denom
        hit = (denom != 0) & (t >= 0) & (u >= 0) & (u <= 1)
        if hit.any():
            out[k] = min(reach, t[hit].min())
    return out


def test_observation_slices_hold_what_the_table_says(short_env) -> None:
    env = short_env(action_type="velocity", sensors={"uav_rays": 8, "climber_rays": 6, "ray_range": 15.0})
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, *_ = env.step({a: rng.uniform(-0.3, 0.3, 4) for a in env.agents})
    core, cfg = env.core, env.config
    sl = core.obs_slices
    l = cfg.geometry.shs_radius
    pos = core.state[:, dynamics.POS]
    c, vc = core.climber_now()
    c3 = np.r_[c[0], cfg.geometry.climber_height]
    eye = core.climber_eye()[0]
    wall = core.walls[0].points
    reach = cfg.sensors.ray_range
    rows = np.stack([obs[a] for a in env.possible_agents])
    np.testing.assert_allclose(rows[:, sl["relative_position"]], (pos - c3) / l, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(rows[:, sl["velocity"]], core.state[:, dynamics.VEL] / cfg.action.max_speed, atol=1e-6)
    yaw = core.state[:, dynamics.EULER][:, 2]
    np.testing.assert_allclose(rows[:, sl["sin_cos_yaw"]], np.c_[np.sin(yaw), np.cos(yaw)], atol=1e-6)
    look = np.arctan2(eye[1] - pos[:, 1], eye[0] - pos[:, 0]) - yaw
    np.testing.assert_allclose(rows[:, sl["sin_cos_look_error"]], np.c_[np.sin(look), np.cos(look)], atol=1e-5)
    np.testing.assert_allclose(rows[:, sl["climber_velocity"]], np.tile(vc[0] / cfg.action.max_speed, (5, 1)), atol=1e-6)
    # UAV 0's other UAVs in cyclic order: 1, 2, 3, 4
    others = rows[0, sl["other_uavs"]].reshape(4, 3)
    np.testing.assert_allclose(others, (pos[1:] - pos[0]) / l, rtol=1e-5, atol=1e-6)
    dirs = np.c_[np.cos(2 * np.pi * np.arange(8) / 8), np.sin(2 * np.pi * np.arange(8) / 8)]
    for i in range(5):
        expected = _brute_ray_cast(wall, np.tile(pos[i, :2], (8, 1)), dirs, reach) / reach
        np.testing.assert_allclose(rows[i, sl["uav_ranges"]], expected, atol=1e-5)
    dirs6 = np.c_[np.cos(2 * np.pi * np.arange(6) / 6), np.sin(2 * np.pi * np.arange(6) / 6)]
    expected = _brute_ray_cast(wall, np.tile(eye, (6, 1)), dirs6, reach) / reach
    np.testing.assert_allclose(rows[2, sl["climber_ranges"]], expected, atol=1e-5)
    assert expected.min() < 1.0  # the climber's rays do see the rock
    assert sl["shs"].stop - sl["shs"].start == 0 and rows.shape[1] == sl["shs"].stop


def test_include_shs_appends_five_features(short_env) -> None:
    plain = short_env(action_type="velocity")
    with_shs = short_env(action_type="velocity", observation__include_shs=True)
    a, _ = plain.reset(seed=5)
    b, _ = with_shs.reset(seed=5)
    assert b["uav_0"].shape[0] == a["uav_0"].shape[0] + 5
    np.testing.assert_array_equal(b["uav_0"][:-5], a["uav_0"])
    s = with_shs.core.shs(0)
    l = with_shs.config.geometry.shs_radius
    expected = [s.alpha / (2 * np.pi), *((s.a0 - s.climber) / l), *((s.a_end - s.climber) / l)]
    np.testing.assert_allclose(b["uav_3"][-5:], expected, atol=1e-6)
    assert 0 < b["uav_3"][-5] < 1


def test_state_shape(short_env) -> None:
    env = short_env()
    env.reset(seed=0)
    assert env.state().shape == env.state_space.shape
    assert env.state().dtype == np.float32


# -------------------------------------------------------------- reward terms
def _quantities(**values) -> StepQuantities:
    base = dict(
        distance_to_climber=np.array([[6.0]]), occluded=np.array([[False]]), in_fov=np.array([[True]]),
        nearest_uav=np.array([[np.inf]]), wall_clearance=np.array([[5.0]]), contact=np.array([[False]]),
        lost=np.array([[False]]), spread_gap=np.array([[np.pi]]), uav_contact=np.array([[False]]),
        climber_contact=np.array([[False]]),
    )
    base.update({k: np.array([[v]]) for k, v in values.items()})
    return StepQuantities(**base)


@pytest.mark.parametrize(
    "values, term, expected",
    [
        ({"nearest_uav": 1.5}, "separation", -0.5),  # da = 3
        ({"nearest_uav": 3.5}, "separation", 0.0),
        ({"distance_to_climber": 2.5}, "target_distance", -0.5),  # dc = 5
        ({"distance_to_climber": 12.5}, "compactness", -0.5),  # (12.5 - 5) / (20 - 5)
        ({"distance_to_climber": 30.0}, "compactness", -1.0),
        ({"occluded": True}, "line_of_sight", 0.0),
        ({"occluded": False}, "line_of_sight", 1.0),
        ({"in_fov": False}, "field_of_view", 0.0),
        ({"contact": True}, "wall_contact", -1.0),
        ({"spread_gap": np.pi / 12}, "spread", 0.5),  # n = 5: pi / 6 is the even split
    ],
)
def test_reward_term_known_answers(values: dict, term: str, expected: float) -> None:
    cfg = load_config("paper")
    terms = reward_terms(_quantities(**values), np.zeros((1, 1, 2)), np.zeros((1, 1, 4)), TermScales.of(cfg))
    assert set(terms) == set(REWARD_TERMS)
    assert terms[term][0, 0] == pytest.approx(expected)


def test_smoothness_term() -> None:
    cfg = load_config("paper")
    terms = reward_terms(_quantities(), np.array([[[0.3, -0.4]]]), np.array([[[1.0, 0, 0, -1.0]]]), TermScales.of(cfg))
    assert terms["smoothness"][0, 0] == pytest.approx(-(0.25 + 2.0))


def _scene(core: ClimbCore, wall: np.ndarray, climber: np.ndarray, uav_xy: np.ndarray) -> None:
    """Put a hand-made wall, climber and hovering UAVs into environment 0 of the core."""
    core.walls[0] = Wall(wall)
    core.bank.set_wall(0, core.walls[0])
    core.climber_xy[0] = climber
    core.climber_velocity[0] = 0.0
    core.climber_normal[0] = [0.0, 1.0]
    z = np.full((len(uav_xy), 1), core.config.geometry.climber_height)
    core.state[: len(uav_xy)] = dynamics.hover_state(np.hstack([uav_xy, z]), np.full(len(uav_xy), np.pi / 2), core.params)


def _fin_wall() -> np.ndarray:
    """A straight wall along +x (air at +y) with a thin rock fin 4 m tall at x = 5."""
    xs = np.linspace(-20, 4.95, 250)
    up = np.linspace(0, 4, 41)
    fin = np.r_[np.c_[np.full(41, 4.95), up], np.c_[np.full(41, 5.05), up[::-1]]]
    return np.r_[np.c_[xs, np.zeros(250)][:-1], fin, np.c_[np.linspace(5.05, 30, 250), np.zeros(250)][1:]]


def test_measured_occlusion_separation_and_contact(short_config) -> None:
    cfg = short_config(n_agents=3)
    core = ClimbCore(cfg)
    core.reset(np.array([0]), [0])
    # UAV 0 behind the fin (climber at x = 0, UAV at x = 10, both low); 1 and 2 in the open, 1.5 m apart.
    _scene(core, _fin_wall(), np.array([0.0, 0.0]), np.array([[10.0, 1.0], [-3.0, 6.0], [-1.5, 6.0]]))
    q = reference.measure(core)
    assert q.occluded[0].tolist() == [True, False, False]
    np.testing.assert_allclose(q.nearest_uav[0, 1:], 1.5)
    terms = reward_terms(q, np.zeros((1, 3, 2)), np.zeros((1, 3, 4)), TermScales.of(cfg))
    np.testing.assert_allclose(terms["separation"][0, 1:], -0.5)
    assert terms["line_of_sight"][0].tolist() == [0.0, 1.0, 1.0]
    eye = np.array([0.0, CLIMBER_STANDOFF])
    np.testing.assert_allclose(q.wall_clearance[0], [1.0, 6.0, 6.0], atol=1e-9)
    expected_d = np.hypot(*(np.array([[10.0, 1.0], [-3.0, 6.0], [-1.5, 6.0]]) - eye).T)
    np.testing.assert_allclose(q.distance_to_climber[0], expected_d)
    assert not q.contact.any()


def test_uav_driven_into_rock_is_terminated_and_mates_truncated(short_env) -> None:
    # The safety filter off: with it, the UAV would stop short of the rock.
    env = short_env(action_type="velocity", episode_seconds=20.0, safety__filter=False)
    env.reset(seed=1)
    core = env.core
    c = core.climber_xy[0, 0]
    # The climber sits on the wall: flying from UAV 2 straight at it reaches the rock.
    toward = c - core.state[2, :2]
    toward /= np.linalg.norm(toward)
    for _ in range(400):
        actions = {a: np.zeros(4) for a in env.agents}
        actions["uav_2"] = np.r_[toward, 0.0, 0.0]
        _, _, term, trunc, infos = env.step(actions)
        if not env.agents:
            break
    assert term == {"uav_0": False, "uav_1": False, "uav_2": True, "uav_3": False, "uav_4": False}
    assert trunc == {"uav_0": True, "uav_1": True, "uav_2": False, "uav_3": True, "uav_4": True}
    assert infos["uav_2"]["term_wall_contact"] == -1.0
    with pytest.raises(RuntimeError, match="reset"):
        env.step({a: np.zeros(4) for a in env.possible_agents})


# -------------------------------------------------------------------- parity
@pytest.mark.parametrize("action_type", ["waypoint", "attitude"])
def test_parallel_env_matches_batched_core(action_type: str, short_config) -> None:
    seeds = [11, 12, 13]
    cfg = short_config(action_type=action_type)
    core = ClimbCore(cfg, num_envs=3)
    core.reset(np.arange(3), seeds)
    envs = [climb_env.parallel_env(cfg) for _ in seeds]
    obs = [e.reset(seed=s)[0] for e, s in zip(envs, seeds)]
    rng = np.random.default_rng(7)
    for _ in range(20):
        for b, e in enumerate(envs):
            np.testing.assert_array_equal(np.stack([obs[b][a] for a in e.possible_agents]), core.observe()[b])
        if core.needs_reset.any():
            break
        actions = rng.uniform(-0.5, 0.5, (3, 5, 4))
        result = core.step(actions)
        for b, e in enumerate(envs):
            obs[b], rew, term, trunc, _ = e.step({a: actions[b, i] for i, a in enumerate(e.possible_agents)})
            np.testing.assert_array_equal(list(rew.values()), result.rewards[b])
            assert list(term.values()) == result.terminated[b].tolist()
            assert list(trunc.values()) == result.truncated[b].tolist()
