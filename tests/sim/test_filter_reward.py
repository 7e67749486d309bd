"""The `filter_activity` reward term: -1 exactly where the safety filter changed a UAV's command,
weighted into the reward like every other term."""

from __future__ import annotations

import numpy as np

from climb_env.sim.core import ClimbCore
from climb_env.sim.task import REWARD_TERMS


def test_the_term_marks_the_filtered_uavs_and_enters_the_reward(coarse_config):
    cfg = coarse_config(wall_pool_size=2, reward__filter_activity=2.0)
    core = ClimbCore(cfg, num_envs=6)
    core.reset(np.arange(6), list(range(6)))
    rng = np.random.default_rng(5)
    seen = {True: 0, False: 0}
    for _ in range(40):
        ended = np.flatnonzero(core.needs_reset)
        if len(ended):
            core.reset(ended, [None] * len(ended))
        result = core.step(rng.uniform(-1.0, 1.0, (6, core.n_agents, 4)))
        np.testing.assert_array_equal(result.terms["filter_activity"], -result.filter_active.astype(float))
        total = sum(getattr(cfg.reward, name) * result.terms[name] for name in REWARD_TERMS)
        np.testing.assert_allclose(result.rewards, total, rtol=1e-12, atol=1e-12)
        for value in (True, False):
            seen[value] += int((result.filter_active == value).sum())
    assert seen[True] and seen[False], seen  # random actions met both cases


def test_without_the_filter_the_term_is_zero(coarse_config):
    cfg = coarse_config(wall_pool_size=2, reward__filter_activity=2.0, safety__filter=False)
    core = ClimbCore(cfg, num_envs=3)
    core.reset(np.arange(3), [0, 1, 2])
    result = core.step(np.random.default_rng(0).uniform(-1.0, 1.0, (3, core.n_agents, 4)))
    assert not result.filter_active.any()
    assert np.all(result.terms["filter_activity"] == 0.0)
