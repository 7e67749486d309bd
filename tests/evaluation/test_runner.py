"""evaluation.runner: one batched episode runner, checked against the ParallelEnv loop."""

from __future__ import annotations

import numpy as np
import pytest

from climb_env.config.schema import load_config
from climb_env.env import ClimbParallelEnv
from climb_env.geometry.shs import compute_shs
from climb_env.sim.task import END_CAUSES
from evaluation.adapters import ArrayPolicy, RandomPolicy
from evaluation.metrics import METRIC_KEYS
from evaluation.registry import make_policy
from evaluation.runner import mean_metrics, metrics_of, run_episodes

CONFIG = load_config("paper", episode_seconds=2.0)
FIELDS = ("positions", "yaws", "body_rates", "climber", "occluded", "in_fov", "rewards", "shs_alpha", "shs_a0",
          "distance", "nearest_uav", "wall_clearance", "contact", "end_cause")


def by_index(config, policy, seeds, **kw):
    return {e.index: e for e in run_episodes(config, policy, seeds, **kw)}


def assert_same_records(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].seed == b[k].seed
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(a[k].record, name), getattr(b[k].record, name), err_msg=name)


def test_random_episodes_do_not_depend_on_the_batch():
    # Five episodes on two slots: slots refill from the queue when their episode ends.
    cfg = load_config("paper", episode_seconds=2.0, action_type="velocity")
    seeds = [11, 12, 13, 14, 15]
    alone = by_index(cfg, RandomPolicy(), seeds, num_envs=1)
    together = by_index(cfg, RandomPolicy(), seeds, num_envs=2)
    assert_same_records(alone, together)
    assert sorted(alone) == list(range(5))


def test_runner_matches_the_parallel_env_loop():
    """An independent loop through the PettingZoo API, with the same per-episode generator."""
    seeds = [3, 4]
    got = by_index(CONFIG, RandomPolicy(), seeds, num_envs=2)
    env = ClimbParallelEnv(CONFIG)
    for k, seed in enumerate(seeds):
        rng = np.random.default_rng(seed)
        obs, _ = env.reset(seed=seed)
        positions, rewards, alphas, clearance = [], [], [], []
        while env.agents:
            actions = {a: rng.uniform(-1.0, 1.0, 4).astype(np.float32) for a in env.possible_agents}
            obs, rew, _, _, info = env.step(actions)
            causes = [END_CAUSES[info[a]["end_cause"]] for a in env.possible_agents]
            positions.append(env.core.state[:, 0:3].copy())
            rewards.append([rew[a] for a in env.possible_agents])
            clearance.append([info[a]["wall_clearance"] for a in env.possible_agents])
            alphas.append(compute_shs(env.core.walls[0], env.core.climber_now()[0][0], CONFIG.geometry.shs_radius).alpha)
        rec = got[k].record
        np.testing.assert_array_equal(rec.positions, np.array(positions))
        np.testing.assert_array_equal(rec.rewards, np.array(rewards))
        np.testing.assert_array_equal(rec.wall_clearance, np.array(clearance))
        np.testing.assert_allclose(rec.shs_alpha, np.array(alphas), rtol=0, atol=1e-12)
        assert [END_CAUSES[c] for c in rec.end_cause] == causes and "none" not in causes
        np.testing.assert_array_equal(rec.contact, np.array(causes) == "rock_contact")


def test_scripted_baseline_in_a_batch_equals_one_at_a_time():
    policy = make_policy("baseline", CONFIG)
    seeds = [0, 1, 2]
    alone = by_index(CONFIG, policy, seeds, num_envs=1)
    together = by_index(CONFIG, policy, seeds, num_envs=3)
    assert_same_records(alone, together)
    for e in together.values():
        assert e.record.set_points is not None and np.isfinite(e.record.set_points).all()


def test_set_points_are_the_climber_plus_the_offsets():
    policy = make_policy("baseline", CONFIG)
    seen = []
    env = ClimbParallelEnv(CONFIG)
    done = list(run_episodes(CONFIG, policy, [7], core=env.core,
                             on_step=lambda steps, sp: seen.append((int(steps[0]), sp[0].copy()))))
    rec = done[0].record
    assert [s for s, _ in seen] == list(range(1, len(rec.positions) + 1))
    np.testing.assert_array_equal(np.array([sp for _, sp in seen]), rec.set_points)
    # The set points' height is the climber's plus the waypoint's z offset (0 for the baseline).
    np.testing.assert_array_equal(rec.set_points[..., 2], CONFIG.geometry.climber_height)


def test_array_policy_sees_every_slot_at_once_and_mean_metrics_has_every_key():
    calls = []

    def act(obs):
        calls.append(obs.shape)
        return np.zeros((len(obs), 4))

    means = mean_metrics(CONFIG, ArrayPolicy("zeros", act), [0, 1, 2])
    assert set(means) == set(METRIC_KEYS) | {"episode_seconds"}
    assert calls[0] == (3 * CONFIG.n_agents, ClimbParallelEnv(CONFIG).core.obs_dim)
    assert 0 < means["episode_seconds"] <= CONFIG.episode_seconds


def test_no_seeds_no_episodes():
    assert list(run_episodes(CONFIG, RandomPolicy(), [])) == []


def test_unknown_policy_lists_the_known_names(tmp_path):
    with pytest.raises(ValueError) as info:
        make_policy("greedy", CONFIG)
    message = str(info.value)
    for name in ("baseline", "baseline-nlp", "random", "ppo_waypoint", "policy file"):
        assert name in message


def test_recorded_reward_terms_agree_with_the_recorded_quantities():
    """The kernel's terms against their definitions (`task.reward_terms`) on the runner's own records."""
    (done,) = run_episodes(CONFIG, RandomPolicy(), [21])
    rec, g = done.record, CONFIG.geometry
    np.testing.assert_array_equal(rec.terms["line_of_sight"], (~rec.occluded).astype(float))
    np.testing.assert_allclose(rec.terms["separation"], -np.clip((g.da - rec.nearest_uav) / g.da, 0, 1), atol=1e-12)
    np.testing.assert_allclose(rec.terms["target_distance"], -np.clip((g.dc - rec.distance) / g.dc, 0, 1), atol=1e-12)
    m = metrics_of(CONFIG, rec)
    assert m["term_line_of_sight"] == pytest.approx(1.0 - m["occlusion_rate"])


def test_filter_activity_is_positive_for_random_flight_and_zero_without_the_filter():
    seeds = [31, 32]
    on = [metrics_of(CONFIG, e.record) for e in run_episodes(CONFIG, RandomPolicy(), seeds)]
    assert all(m["filter_activity"] > 0 for m in on)
    assert all(0 <= m["filter_braking"] <= m["filter_activity"] for m in on)
    off_config = load_config("paper", episode_seconds=2.0, safety__filter=False)
    off = [metrics_of(off_config, e.record) for e in run_episodes(off_config, RandomPolicy(), seeds)]
    assert all(m["filter_activity"] == 0.0 and m["filter_braking"] == 0.0 for m in off)
