"""Bad input fails clearly; random input never produces a non-finite state, observation or reward."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import climb_env
from climb_env.config.schema import load_config
from climb_env.sim.core import ClimbCore

ACTION_TYPES = ["waypoint", "velocity", "attitude", "rotor"]


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_out_of_range_actions_are_clipped(action_type: str, short_env) -> None:
    rng = np.random.default_rng(1)
    raw = rng.uniform(-4, 4, (5, 5, 4))
    runs = []
    for actions in (raw, np.clip(raw, -1, 1)):
        env = short_env(action_type=action_type)
        env.reset(seed=2)
        out = []
        for a in actions:
            if not env.agents:
                break
            obs, rew, *_ = env.step({name: a[i] for i, name in enumerate(env.agents)})
            out.append((np.stack(list(obs.values())), list(rew.values())))
        runs.append(out)
    assert len(runs[0]) == len(runs[1]) > 0
    for (o1, r1), (o2, r2) in zip(*runs):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


@pytest.mark.parametrize("action_type", ACTION_TYPES)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_names_the_agent(action_type: str, bad: float, short_env) -> None:
    env = short_env(action_type=action_type)
    env.reset(seed=0)
    actions = {a: np.zeros(4) for a in env.agents}
    actions["uav_3"] = np.array([0.0, bad, 0.0, 0.0])
    with pytest.raises(ValueError, match="uav_3"):
        env.step(actions)


@pytest.mark.parametrize("shape", [(3,), (4, 1), (5,), ()])
def test_wrong_action_shape_names_the_agent(shape: tuple, short_env) -> None:
    env = short_env()
    env.reset(seed=0)
    actions = {a: np.zeros(4) for a in env.agents}
    actions["uav_1"] = np.zeros(shape)
    with pytest.raises(ValueError, match="uav_1"):
        env.step(actions)


def test_missing_agent_is_named(short_env) -> None:
    env = short_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="uav_4"):
        env.step({a: np.zeros(4) for a in env.agents[:4]})


def test_step_before_reset_and_after_end(short_env) -> None:
    env = short_env(episode_seconds=0.2)
    with pytest.raises(RuntimeError, match=r"^step\(\) before reset\(\): call reset\(\) first$"):
        env.step({a: np.zeros(4) for a in env.possible_agents})
    env.reset(seed=0)
    while env.agents:
        env.step({a: np.zeros(4) for a in env.agents})
    with pytest.raises(RuntimeError, match="after the episode ended: call reset"):
        env.step({a: np.zeros(4) for a in env.possible_agents})
    core = env.core
    with pytest.raises(RuntimeError, match="environment 0"):
        core.step(np.zeros((1, 5, 4)))


@pytest.mark.parametrize(("actions", "kind"), [(np.zeros((5, 4)), "ndarray"), ([np.zeros(4)] * 5, "list"),
                                             (None, "NoneType")])
def test_step_takes_a_dict_and_names_what_it_got(actions: object, kind: str, short_env) -> None:
    env = short_env()
    env.reset(seed=0)
    with pytest.raises(TypeError, match=rf"^step\(\) takes a dict {{agent: action}}, got {kind}$"):
        env.step(actions)


@pytest.mark.parametrize(("seed", "error", "shown"), [(True, TypeError, "True (bool)"), (1.0, TypeError, "1.0 (float)"),
                                                      ("3", TypeError, "'3' (str)"), (-1, ValueError, "-1")])
def test_reset_refuses_a_seed_that_is_not_an_integer_from_0(seed: object, error: type, shown: str, short_env) -> None:
    env = short_env()
    with pytest.raises(error, match=re.escape(f"reset(seed=...) must be an integer >= 0 or None, got {shown}")):
        env.reset(seed=seed)


@pytest.mark.parametrize("seed", [0, np.int64(7), np.uint64(2**64 - 1), 2**64, 10**30])
def test_reset_takes_any_integer_from_0(seed: object, short_env) -> None:
    env = short_env()
    obs, _ = env.reset(seed=seed)
    again, _ = short_env().reset(seed=int(seed))  # the same episode as its Python int
    for name in obs:
        np.testing.assert_array_equal(obs[name], again[name])


def test_core_checks_actions(short_config) -> None:
    core = ClimbCore(short_config(), num_envs=2)
    core.reset(np.arange(2), [0, 1])
    with pytest.raises(ValueError, match="shape"):
        core.step(np.zeros((2, 4, 4)))
    a = np.zeros((2, 5, 4))
    a[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="environment 1, uav_2"):
        core.step(a)


@pytest.mark.parametrize(
    "overrides, key",
    [
        ({"geometry__dcc": 4.0}, "geometry.dcc"),
        ({"n_agents": 0}, "n_agents"),
        ({"geometry__da": -3.0}, "geometry.da"),
        ({"geometry__dc": -1.0}, "geometry.dc"),
        ({"safety__lost_distance": -5.0}, "safety.lost_distance"),
        ({"physics_rate": 510.0}, "physics_rate"),
        ({"action_type": "teleport"}, "action_type"),
    ],
)
def test_bad_config_fails_at_construction(overrides: dict, key: str) -> None:
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        climb_env.parallel_env("paper", **overrides)


def test_bad_wall_file_is_named(tmp_path: Path) -> None:
    path = tmp_path / "face.csv"
    path.write_text("x,y\n0,0\n0.05,0\nzero,1\n")
    with pytest.raises(ValueError, match=r"face\.csv:4"):
        climb_env.parallel_env("paper", wall_file=str(path))


def test_wall_file_is_used(tmp_path: Path) -> None:
    path = tmp_path / "face.csv"
    xs = np.linspace(0, 100, 201)  # 0.5 m spacing: resampled to wall.e
    path.write_text("x,y\n" + "\n".join(f"{x},{0.1 * np.sin(x)}" for x in xs))
    env = climb_env.parallel_env("paper", wall_file=str(path), episode_seconds=1.0)
    env.reset(seed=0)
    wall = env.known_map().wall
    assert wall.points[0, 0] == 0 and wall.points[-1, 0] == 100
    assert wall.max_segment_length <= env.config.wall.e + 1e-9


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_random_steps_stay_finite(action_type: str) -> None:
    """25,600 random env-steps per action type (10^5 in all), B = 64, actions beyond [-1, 1]."""
    cfg = load_config("paper", action_type=action_type, wall_pool_size=8, episode_seconds=4.0)
    B = 64
    core = ClimbCore(cfg, num_envs=B)
    core.reset(np.arange(B), list(range(B)))
    rng = np.random.default_rng(ACTION_TYPES.index(action_type))
    ended = 0
    for _ in range(400):
        if core.needs_reset.any():
            ids = np.flatnonzero(core.needs_reset)
            ended += len(ids)
            core.reset(ids, [None] * len(ids))
        r = core.step(rng.uniform(-1.5, 1.5, (B, 5, 4)))
        assert np.isfinite(r.observations).all()
        assert np.isfinite(r.rewards).all()
        assert all(np.isfinite(t).all() for t in r.terms.values())
    assert np.isfinite(core.state).all() and np.isfinite(core.global_state()).all()
    assert ended > 0  # episodes did end (and reset) along the way
