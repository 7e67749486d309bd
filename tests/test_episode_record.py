"""scripts/episode_record.py, the recording loop of the figure scripts: one row per step, the set
points in the world, psi* only for a policy that has it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

import climb_env
from agents.baseline import FormationBaseline
from agents.baseline_plus import BaselinePlus

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "episode_record.py"


def _module():
    spec = importlib.util.spec_from_file_location("episode_record", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_record_episode_rows_match_the_env() -> None:
    record_episode = _module().record_episode
    env = climb_env.parallel_env("configs/paper.yaml", episode_seconds=0.4)
    steps = int(round(0.4 / env.config.control_dt))
    for policy_class, has_yaw in ((FormationBaseline, True), (BaselinePlus, False)):
        obs, _ = env.reset(seed=5)
        policy = policy_class(env)
        seen = []
        rec = record_episode(env, policy, obs, lambda step, e, row: seen.append(step))
        assert seen == list(range(1, steps + 1))
        assert rec["pos"].shape == (steps, env.config.n_agents, 3) and rec["rates"].shape == rec["pos"].shape
        np.testing.assert_allclose(rec["t"], np.arange(1, steps + 1) * env.config.control_dt)
        np.testing.assert_array_equal(rec["pos"][-1], env.core.state[:, :3])
        # The last set points: the climber now plus the policy's last offsets.
        km = env.known_map()
        np.testing.assert_allclose(rec["set"][-1, :, :2], km.climber + policy.offsets[:, :2])
        assert ("psi_star" in rec) == has_yaw
