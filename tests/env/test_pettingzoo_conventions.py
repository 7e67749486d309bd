"""PettingZoo conventions beyond `parallel_api_test`: spaces per agent, errors naming the culprit,
flat numeric infos with the same keys at reset and step, and the render calls RLlib makes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import climb_env
from climb_env.env import MEASUREMENT_KEYS
from climb_env.sim import reference
from climb_env.sim.task import END_CAUSES, REWARD_TERMS

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
FAST = {"episode_seconds": 2.0, "wall_pool_size": 4}


def make(**overrides):
    return climb_env.parallel_env(CONFIGS / "paper.yaml", **{**FAST, **overrides})


def test_state_before_reset_is_a_clear_error() -> None:
    with pytest.raises(RuntimeError, match=r"state\(\) before reset\(\)"):
        make().state()


def test_space_dicts_cover_every_agent_and_match_the_methods() -> None:
    env = make()
    assert list(env.observation_spaces) == env.possible_agents == list(env.action_spaces)
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_spaces[a]
        assert env.action_space(a) is env.action_spaces[a]
    obs, _ = env.reset(seed=0)
    for a, o in obs.items():
        assert env.observation_spaces[a].contains(o)


def test_seeding_one_agents_sampler_leaves_anothers_alone() -> None:
    env = make()
    first, second = env.possible_agents[:2]
    env.action_space(second).seed(7)
    expected = env.action_space(second).sample()
    env.action_space(second).seed(7)
    env.action_space(first).seed(123)  # must not touch `second`'s generator
    env.action_space(first).sample()
    np.testing.assert_array_equal(env.action_space(second).sample(), expected)
    assert len({id(env.action_space(a)) for a in env.possible_agents}) == len(env.possible_agents)
    assert len({id(env.observation_space(a)) for a in env.possible_agents}) == len(env.possible_agents)


@pytest.mark.parametrize("method", ["observation_space", "action_space"])
def test_space_of_unknown_agent_names_it(method: str) -> None:
    with pytest.raises(KeyError, match="nonexistent"):
        getattr(make(), method)("nonexistent")


def test_action_for_unknown_agent_names_it_and_leaves_the_episode_running() -> None:
    env = make()
    env.reset(seed=0)
    actions = {a: np.zeros(4, np.float32) for a in env.agents}
    before = env.core.step_count.copy()
    with pytest.raises(ValueError, match="uav_99"):
        env.step({**actions, "uav_99": np.zeros(4, np.float32)})
    np.testing.assert_array_equal(env.core.step_count, before)
    env.step(actions)  # the valid dict still steps
    assert env.core.step_count[0] == before[0] + 1


def test_infos_are_flat_numeric_with_the_same_keys_at_reset_and_step() -> None:
    env = make()
    _, reset_infos = env.reset(seed=3)
    expected = {f"term_{k}" for k in REWARD_TERMS} | set(MEASUREMENT_KEYS) | {"end_cause"}
    actions = {a: np.zeros(4, np.float32) for a in env.agents}
    _, rewards, *_, step_infos = env.step(actions)
    for infos in (reset_infos, step_infos):
        assert set(infos) == set(env.possible_agents)
        for info in infos.values():
            assert set(info) == expected
            assert all(isinstance(v, (bool, int, float)) for v in info.values())
    # No step yet: every term is zero at reset.
    assert all(reset_infos[a][f"term_{k}"] == 0.0 for a in env.possible_agents for k in REWARD_TERMS)
    # The reported terms, weighted by the config, sum to the reward (an independent recombination).
    weights = env.config.reward
    for a in env.possible_agents:
        total = sum(getattr(weights, k) * step_infos[a][f"term_{k}"] for k in REWARD_TERMS)
        assert total == pytest.approx(rewards[a], rel=1e-9, abs=1e-9)


def test_reset_measurements_match_the_numpy_oracle() -> None:
    # Reset reports what the step kernel would measure in that state: sim.reference.measure spells it out.
    env = make()
    for seed in (5, 6):
        _, infos = env.reset(seed=seed)
        oracle = reference.measure(env.core)
        for key in MEASUREMENT_KEYS:
            got = np.array([infos[a][key] for a in env.possible_agents])
            np.testing.assert_allclose(got, getattr(oracle, key)[0], rtol=1e-12, err_msg=key)
        assert all(infos[a]["end_cause"] == END_CAUSES.index("none") for a in env.possible_agents)


def test_end_cause_is_a_number_naming_the_cause() -> None:
    env = make(episode_seconds=0.2)
    env.reset(seed=0)
    while env.agents:
        *_, infos = env.step({a: np.zeros(4, np.float32) for a in env.agents})
    assert {END_CAUSES[infos[a]["end_cause"]] for a in env.possible_agents} == {"time_limit"}


def test_render_takes_the_mode_rllib_passes() -> None:
    env = make()  # RLlib's wrapper calls par_env.render(self.render_mode), None by default
    env.reset(seed=0)
    assert env.render(None) is None
    frame = env.render("rgb_array")
    assert frame.dtype == np.uint8 and frame.ndim == 3
    with pytest.raises(ValueError, match="ascii"):
        env.render("ascii")
    env.close()
