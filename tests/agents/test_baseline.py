"""Tests of the scripted baseline (SHS -> formation -> eq. 17 yaws -> actions)."""

from __future__ import annotations

import itertools

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import climb_env
from agents import baseline as bl
from agents.baseline import BaselineParams, FormationBaseline, assign_slots, reconstruct_state
from agents.formation import plan_formation
from climb_env.geometry.angles import wrap_angle
from climb_env.sim.task import bearing

numba.set_num_threads(1)  # one small env: threads only contend


def paper_env(**overrides):
    return climb_env.parallel_env("paper", **overrides)


def test_params_are_checked():
    with pytest.raises(ValueError, match="assignment"):
        BaselineParams(assignment="nearest")
    with pytest.raises(ValueError, match="buffer"):
        BaselineParams(buffer=-0.5)
    with pytest.raises(ValueError, match="velocity"):
        FormationBaseline(paper_env(action_type="velocity"))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-10, 10), st.floats(-10, 10)), min_size=8, max_size=8))
def test_assignment_is_the_minimum_squared_cost(coords):
    pts = np.array(coords).reshape(2, 4, 2)
    perm = assign_slots(pts[0], pts[1])
    assert sorted(perm.tolist()) == [0, 1, 2, 3]
    cost = lambda p: ((pts[0] - pts[1][list(p)]) ** 2).sum()  # noqa: E731
    assert cost(perm) <= min(cost(p) for p in itertools.permutations(range(4))) + 1e-9


def test_state_reconstruction_matches_the_simulator():
    env = paper_env()
    obs, _ = env.reset(seed=2)
    pol = FormationBaseline(env)
    for _ in range(30):  # let the UAVs move and tilt
        obs, *_ = env.step(pol.act(obs))
    km = env.known_map()
    stacked = np.stack([obs[a] for a in env.possible_agents])
    cfg = env.config
    est = reconstruct_state(stacked, np.r_[km.climber, km.climber_height], cfg.geometry.shs_radius,
                            cfg.action.max_speed, pol.quad.w_max, pol.obs_slices, rotor_level=False)
    true = env.core.state
    np.testing.assert_allclose(est[:, :12], true[:, :12], atol=2e-5 * cfg.geometry.shs_radius)


def test_actions_encode_the_formation_and_eq17_yaws():
    env = paper_env()
    obs, _ = env.reset(seed=0)
    pol = FormationBaseline(env)
    act = np.stack([pol.act(obs)[a] for a in env.possible_agents]).astype(float)
    cfg = env.config
    km = env.known_map()
    shs = pol.shs
    form = plan_formation(shs, cfg.n_agents, cfg.geometry.dc, cfg.geometry.da)
    assert form.feasible
    # Each UAV's waypoint is one of the formation's slots, each slot taken once.
    targets = km.climber + act[:, :2] * cfg.action.waypoint_range
    match = np.linalg.norm(targets[:, None] - form.positions[None], axis=-1).argmin(axis=1)
    np.testing.assert_allclose(targets, form.positions[match], atol=1e-5)
    assert sorted(match.tolist()) == list(range(cfg.n_agents))
    # The env's yaw: bearing to the next climber position plus the offset = psi* of eq. 17.
    xy = env.core.state[:, :2]
    c_next = km.climber + km.climber_velocity * cfg.control_dt
    yaw = bearing(xy, c_next) + act[:, 3] * np.deg2rad(cfg.action.max_yaw_offset_deg)
    np.testing.assert_allclose(wrap_angle(yaw - form.yaws[match]), 0.0, atol=1e-5)
    assert np.all(act[:, 2] == 0.0)


@pytest.mark.parametrize("seed", [0, 1])
def test_no_collision_on_the_paper_scenario(seed):
    env = paper_env()
    pol = FormationBaseline(env)
    obs, _ = env.reset(seed=seed)
    steps, worst_clearance = 0, np.inf
    while env.agents:
        obs, _, term, trunc, info = env.step(pol.act(obs))
        steps += 1
        assert not any(term.values()), f"a UAV was terminated at step {steps}"
        worst_clearance = min(worst_clearance, min(i["wall_clearance"] for i in info.values()))
    assert steps == env.config.max_steps
    assert worst_clearance > env.config.safety.uav_radius + env.config.safety.contact_margin


def narrowed(real, alpha):
    """compute_shs with the sector narrowed to alpha (clockwise from a0), as in a chimney."""

    def shs(wall, c, radius):
        s = real(wall, c, radius)
        u = (s.a0 - s.climber) / radius
        rot = np.array([[np.cos(alpha), np.sin(alpha)], [-np.sin(alpha), np.cos(alpha)]])
        return type(s)(s.climber, radius, alpha, s.a0, s.climber + radius * rot @ u, s.v_r, s.v_l, alpha <= 0)

    return shs


def test_infeasible_formation_is_clipped_to_the_radius(monkeypatch):
    # A 20-degree sector: the heuristic needs far more than l = 20 m for five agents.
    monkeypatch.setattr(bl, "compute_shs", narrowed(bl.compute_shs, np.deg2rad(20.0)))
    env = paper_env()
    obs, _ = env.reset(seed=0)
    pol = FormationBaseline(env)
    pol.act(obs)
    assert not pol.formation.feasible and pol.formation.distances.max() > 20.0
    r = np.linalg.norm(pol.offsets[:, :2], axis=1)
    assert r.max() <= 20.0 + 1e-9 and r.min() >= 5.0 - 1e-9
    np.testing.assert_allclose(np.sort(r), np.sort(np.minimum(pol.formation.distances, 20.0)))


def test_empty_shs_holds_the_last_set_points_in_the_world(monkeypatch):
    env = paper_env()
    obs, _ = env.reset(seed=0)
    pol = FormationBaseline(env)
    pol.act(obs)
    held = env.known_map().climber + pol.offsets[:, :2]
    real = bl.compute_shs

    def empty(wall, c, radius):
        s = real(wall, c, radius)
        return type(s)(s.climber, s.radius, 0.0, s.a0, s.a_end, s.v_r, s.v_l, True)

    monkeypatch.setattr(bl, "compute_shs", empty)
    for _ in range(10):  # the climber moves on; the set points stay put
        obs, *_ = env.step(pol.act(obs))
    pol.act(obs)
    km = env.known_map()
    np.testing.assert_allclose(km.climber + pol.offsets[:, :2], held, atol=1e-9)
    np.testing.assert_allclose(pol.yaw_set_points, bearing(held, km.climber))
    # Before any formation exists, each UAV holds its position.
    pol.reset()
    pol.act(obs)
    np.testing.assert_allclose(pol.offsets[:, :2], env.core.state[:, :2] - km.climber, atol=1e-4)


def test_rotor_level_variant_tracks_the_formation():
    env = paper_env(action_type="rotor", episode_seconds=12.0)
    pol = FormationBaseline(env)
    obs, _ = env.reset(seed=1)
    while env.agents:
        obs, _, term, _, _ = env.step(pol.act(obs))
        assert not any(term.values())
    km = env.known_map()
    err = np.linalg.norm(env.core.state[:, :2] - (km.climber + pol.offsets[:, :2]), axis=1)
    assert err.max() < 0.5
    assert np.abs(env.core.state[:, 2] - km.climber_height).max() < 0.2


def test_buffer_widens_the_formation_by_the_margin():
    env = paper_env()
    obs, _ = env.reset(seed=0)
    plain, padded = FormationBaseline(env), FormationBaseline(env, BaselineParams(buffer=0.5))
    plain.act(obs)
    padded.act(obs)
    r = np.linalg.norm(padded.offsets[:, :2], axis=1)
    assert r.min() >= env.config.geometry.dc + 0.5 - 1e-9
    d = np.linalg.norm(padded.offsets[:, None, :2] - padded.offsets[None, :, :2], axis=-1)
    assert d[np.triu_indices(5, 1)].min() >= env.config.geometry.da + 0.5 - 1e-6
    assert np.linalg.norm(plain.offsets[:, :2], axis=1).sum() < r.sum()
