"""The starting state that `climb_env/env.py`'s docstring states ("### Starting state"), read back
through the public API only (observations, infos, the known map): every UAV hovers at rest at the
climber's height, yaw on the climber's point on the wall, dc + 0.5 to l from it, da + 0.5 from the others and more than
2 (uav_radius + contact_margin) + 0.5 from the rock; the last action is zero; one seed fixes the
whole run, unseeded resets included."""

from __future__ import annotations

import numpy as np
import pytest

import climb_env
from climb_env.sim.task import observation_slices

SEEDS = range(6)
#: The climber's body centre sits 0.05 m into the air from its point on the wall (core.CLIMBER_STANDOFF).
STANDOFF = 0.05
TOL = 1e-6


@pytest.fixture(scope="module", params=["paper", "rugged"])
def env(request):  # noqa: ANN001, ANN201 (pytest's request; a ClimbParallelEnv)
    return climb_env.parallel_env(request.param)


def _stacked(obs: dict, env) -> np.ndarray:  # noqa: ANN001
    return np.stack([obs[a] for a in env.possible_agents])


@pytest.mark.parametrize("seed", SEEDS)
def test_the_uavs_start_hovering_at_rest_facing_the_climber(env, seed: int) -> None:  # noqa: ANN001
    obs = _stacked(env.reset(seed=seed)[0], env)
    rows = observation_slices(env.config)
    for name in ("velocity", "roll_pitch", "body_rates", "last_action"):
        assert np.abs(obs[:, rows[name]]).max() <= TOL, name
    assert np.abs(obs[:, rows["relative_position"]][:, 2]).max() <= TOL  # at the climber's height
    # The yaw is the bearing to the climber's point on the wall; the observed look error is taken to
    # its body centre, STANDOFF into the air: off by at most the angle the standoff subtends.
    sin_look, cos_look = obs[:, rows["sin_cos_look_error"]].T
    nearest = env.config.geometry.dc + 0.5 - STANDOFF
    assert np.abs(np.arctan2(sin_look, cos_look)).max() <= np.arcsin(STANDOFF / nearest) + 1e-5


@pytest.mark.parametrize("seed", SEEDS)
def test_the_start_points_keep_the_stated_distances(env, seed: int) -> None:  # noqa: ANN001
    cfg = env.config
    g, safety = cfg.geometry, cfg.safety
    obs, infos = env.reset(seed=seed)
    rel = _stacked(obs, env)[:, observation_slices(cfg)["relative_position"]] * g.shs_radius
    horizontal = np.hypot(rel[:, 0], rel[:, 1])
    assert horizontal.min() >= g.dc + 0.5 - STANDOFF - TOL
    assert horizontal.max() <= max(g.dc + 1.0, g.shs_radius) + STANDOFF + TOL
    info = [infos[a] for a in env.possible_agents]
    assert min(i["nearest_uav"] for i in info) >= g.da + 0.5 - TOL
    assert min(i["wall_clearance"] for i in info) > 2.0 * (safety.uav_radius + safety.contact_margin) + 0.5
    assert all(i[k] == 0.0 for i in info for k in i if k.startswith("term_"))  # no step yet


def test_one_seed_fixes_the_whole_run_unseeded_resets_included(env) -> None:  # noqa: ANN001
    def run() -> list[np.ndarray]:
        first = _stacked(env.reset(seed=11)[0], env)
        return [first, *(_stacked(env.reset()[0], env) for _ in range(2))]

    a, b = run(), run()
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], a[1])  # an unseeded reset starts a new episode
