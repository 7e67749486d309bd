"""`climb_env.sim.autoreset.reset_ended`: only the ended environments restart, from the seeds given,
and the step's observations stay the terminal ones."""

from __future__ import annotations

import numpy as np

from climb_env.config.schema import load_config
from climb_env.sim.autoreset import reset_ended
from climb_env.sim.core import ClimbCore

#: 0.4 s at 25 Hz: a 10-step episode.
SHORT = load_config("paper", episode_seconds=0.4, wall_pool_size=4, action_type="velocity")


def _hover(core: ClimbCore) -> np.ndarray:
    return np.zeros((core.num_envs, core.n_agents, 4))


def test_only_the_ended_environment_restarts_and_the_step_keeps_its_terminal_observations() -> None:
    core = ClimbCore(SHORT, 3)
    core.reset(np.arange(3), [0, 1, 2])
    for _ in range(5):
        core.step(_hover(core))
    core.reset(np.array([0, 2]), [3, 4])  # environments 0 and 2 are 5 steps behind environment 1
    asked = []

    def seeds(ended: np.ndarray) -> list[int]:
        asked.append(ended.tolist())
        return [10 + int(b) for b in ended]

    for _ in range(4):
        result = core.step(_hover(core))
        nothing = reset_ended(core, result.observations, seeds)
        assert nothing.env_ids.size == 0 and nothing.observations is result.observations
    assert asked == []
    result = core.step(_hover(core))  # environment 1's 10th step: its time limit
    terminal = result.observations.copy()
    restarted = reset_ended(core, result.observations, seeds)
    assert asked == [[1]]
    assert restarted.env_ids.tolist() == [1]
    np.testing.assert_array_equal(result.observations, terminal)  # the step's array is not touched
    np.testing.assert_array_equal(restarted.observations[[0, 2]], terminal[[0, 2]])
    np.testing.assert_array_equal(restarted.observations[1], core.observe(np.array([1]))[0])
    assert core.step_count.tolist() == [5, 0, 5] and not core.needs_reset.any()
    # The new episode is the one its seed starts anywhere.
    alone = ClimbCore(SHORT, 1)
    alone.reset(np.array([0]), [11])
    np.testing.assert_array_equal(restarted.observations[1], alone.observe()[0])


def test_without_seeds_each_environment_continues_its_own_stream() -> None:
    def run() -> tuple[np.ndarray, np.ndarray]:
        core = ClimbCore(SHORT, 2)
        core.reset(np.arange(2), [0, 1])
        first = core.observe()
        for _ in range(SHORT.max_steps):
            core.step(_hover(core))
        restarted = reset_ended(core)
        assert restarted.env_ids.tolist() == [0, 1] and restarted.observations is None
        return first, core.observe()

    first, second = run()
    np.testing.assert_array_equal(run()[1], second)  # one seed at the first reset fixes the run
    assert not np.array_equal(first, second)  # a new episode, not the seeded one again
