"""The safety filter's shortcuts change nothing: the nearest rock `post_step` noted equals a fresh
search (bit for bit) and a brute-force distance; a reset forgets it, a moved UAV is searched again;
the projection that clips the acceleration octagon first and skips the rows that cannot cut it
equals the plain one. (Lazy rays, velocity ray and look-ahead: tests/sim/test_safety.py compares
them with casting everything.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from climb_env.config.schema import load_config
from climb_env.sim import kernels, nearest_record, safety
from climb_env.sim.core import ClimbCore
from climb_env.sim.safety_polygon import (
    FACETS,
    HALF_FACETS,
    OCTAGON,
    OCTAGON_STRETCH,
    onto_octagon,
    project,
)

from safety_helpers import commands_at, fresh_step

RUGGED = Path(__file__).resolve().parents[2] / "configs" / "rugged.yaml"
B = 4


@pytest.fixture(scope="module", params=["waypoint", "velocity"])
def core(request) -> ClimbCore:
    core = ClimbCore(load_config(RUGGED, action_type=request.param, wall_pool_size=8), num_envs=B)
    core.reset(np.arange(B), list(range(B)))
    return core


def random_steps(core: ClimbCore, rng: np.random.Generator, steps: int) -> None:
    for _ in range(steps):
        core.step(rng.uniform(-1.0, 1.0, (B, core.n_agents, 4)))
        ended = np.flatnonzero(core.needs_reset)
        if len(ended):
            core.reset(ended, [None] * len(ended))


def filtered(core: ClimbCore, command: np.ndarray, noted: np.ndarray | None) -> tuple[np.ndarray, ...]:
    command = command.copy()
    active, braking = safety.filter_commands(core.run, core.wall_record(), core.coarse_walls(), core.episode,
                                             fresh_step(core, noted=noted), command)
    return command, active, braking


def assert_filters_as_a_fresh_search(core: ClimbCore, rng: np.random.Generator, noted: np.ndarray) -> None:
    """Random commands filtered with the record `noted` give the commands and flags of a fresh search."""
    command = commands_at(core, rng.uniform(-1.0, 1.0, (B, core.n_agents, 4)))
    for a, b in zip(filtered(core, command, noted), filtered(core, command, None)):
        np.testing.assert_array_equal(a, b)


def brute_distance(points: np.ndarray, xy: np.ndarray) -> np.ndarray:
    a, b = points[:-1], points[1:]
    ab = b - a
    t = np.clip(np.einsum("ksd,sd->ks", xy[:, None] - a[None], ab) / np.einsum("sd,sd->s", ab, ab), 0.0, 1.0)
    return np.linalg.norm(xy[:, None] - (a[None] + t[..., None] * ab[None]), axis=2).min(axis=1)


def test_noted_nearest_rock_equals_a_fresh_search(core: ClimbCore) -> None:
    """After random steps the noted record matches every UAV's position and a brute-force distance,
    and filtering with it gives the commands and flags of a fresh search, bit for bit."""
    rng = np.random.default_rng(3)
    N = core.n_agents
    for _ in range(6):
        random_steps(core, rng, 5)
        noted = core.nearest.array
        live = np.repeat(core.step_count > 0, N)  # environments just reset have nothing noted
        assert live.any()
        np.testing.assert_array_equal(noted[live, nearest_record.NR_X], core.state[live, 0])
        np.testing.assert_array_equal(noted[live, nearest_record.NR_Y], core.state[live, 1])
        for b in np.flatnonzero(core.step_count > 0):
            rows = slice(b * N, (b + 1) * N)
            d = brute_distance(core.walls[b].points, core.state[rows, :2])
            np.testing.assert_allclose(np.sqrt(noted[rows, nearest_record.NR_D2]), d, rtol=0, atol=1e-9)
        assert_filters_as_a_fresh_search(core, rng, noted)


def test_a_reset_forgets_and_a_moved_uav_is_searched_again(core: ClimbCore) -> None:
    """A reset clears its environment's record; a record of another point (here: a wrong segment
    noted for a point the UAV is not at) is not used: the result is a fresh search's."""
    rng = np.random.default_rng(4)
    random_steps(core, rng, 3)
    core.reset(np.array([1]), [11])
    N = core.n_agents
    assert np.isnan(core.nearest.for_bank(core.bank, N)[N:2 * N, nearest_record.NR_X]).all()
    stale = core.nearest.for_bank(core.bank, N).copy()
    stale[:, nearest_record.NR_X] += 0.5  # noted elsewhere ...
    stale[:, nearest_record.NR_SEGMENT] = 0  # ... with an answer wrong here
    stale[:, nearest_record.NR_RAYS:] = 0.0  # (range readings of rock touching the UAV)
    assert_filters_as_a_fresh_search(core, rng, stale)


def test_noted_range_readings_are_the_observed_ones(core: ClimbCore) -> None:
    """The record's range readings (the filter's fixed rays) are the step's observation of them."""
    rng = np.random.default_rng(5)
    random_steps(core, rng, 4)
    result = core.step(rng.uniform(-1.0, 1.0, (B, core.n_agents, 4)))
    reach = core.config.sensors.ray_range
    readings = core.nearest.array[:, nearest_record.NR_RAYS:].reshape(B, core.n_agents, -1)
    observed = result.observations[..., core.obs_slices["uav_ranges"]]
    assert readings.shape[-1] == core.config.sensors.uav_rays
    np.testing.assert_allclose(readings / reach, observed, rtol=1e-6, atol=0)
    assert (readings < reach).any()  # some rays see rock: the comparison is not between two blanks


def test_fewer_sensors_than_filter_rays_cast_rays_of_its_own() -> None:
    cfg = load_config(RUGGED, action_type="velocity", wall_pool_size=8, sensors={"uav_rays": 4})
    small = ClimbCore(cfg, num_envs=B)
    small.reset(np.arange(B), list(range(B)))
    assert small.run.filter[safety.S_SENSOR_RAYS] == 0.0
    assert len(small.run.filter_rays) == cfg.safety.filter_rays
    rng = np.random.default_rng(6)
    random_steps(small, rng, 5)
    assert_filters_as_a_fresh_search(small, rng, small.nearest.array)


def test_a_wall_changed_outside_reset_forgets_its_record(core: ClimbCore) -> None:
    """`WallBank.set_wall` on a slot with its UAVs left where they are (no reset): the record of that
    environment, made against the old wall, is forgotten (the UAVs' x, y still match it), the others
    are kept, and the filter's commands are a fresh search's on the new wall, bit for bit."""
    rng = np.random.default_rng(5)
    N = core.n_agents
    random_steps(core, rng, 3)
    before = core.nearest.for_bank(core.bank, N).copy()
    core.bank.set_wall(2, core.walls[2])  # the same wall again: nothing changed, nothing forgotten
    np.testing.assert_array_equal(core.nearest.for_bank(core.bank, N), before)
    other = next(w for w in (core.wall_of_seed(seed) for seed in range(100)) if w is not core.walls[2])
    core.bank.set_wall(2, other)
    noted = core.nearest.for_bank(core.bank, N)
    assert np.isnan(noted[2 * N:3 * N, nearest_record.NR_X]).all()
    keep = np.r_[0:2 * N, 3 * N:B * N]
    np.testing.assert_array_equal(noted[keep], before[keep])
    assert_filters_as_a_fresh_search(core, rng, noted)
    core.bank.set_wall(2, core.walls[2])
    core.reset(np.array([2]), [2])


def polygon_rows(rng: np.random.Generator, speed: float, v: np.ndarray, accel: float, extra: int):
    """Rows as the filter builds them: the speed octagon, `extra` random rows, the acceleration
    octagon of apothem `accel` around v."""
    angles = rng.uniform(0.0, 2.0 * np.pi, extra)
    g = np.vstack([FACETS, np.c_[np.cos(angles), np.sin(angles)], HALF_FACETS])
    h = np.concatenate([np.full(OCTAGON, speed), rng.uniform(-1.0, 1.5 * speed, extra),
                        HALF_FACETS @ v + accel])
    return g, h


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), extra=st.integers(0, 12))
def test_projection_within_the_acceleration_octagon_equals_the_plain_one(seed: int, extra: int) -> None:
    """Clipping the acceleration octagon first and skipping rows that cannot cut its disc gives the
    plain projection's point (to rounding) and feasibility, for random rows and commands."""
    rng = np.random.default_rng(seed)
    speed, accel = 5.0, rng.uniform(0.2, 2.0)
    v = rng.uniform(-1.2, 1.2, 2) * speed
    g, h = polygon_rows(rng, speed, v, accel, extra)
    m = len(h)
    poly = np.empty((4, m + OCTAGON))
    u = rng.uniform(-3.0, 3.0, 2) * speed
    plain = project(g, h, m, u[0], u[1], poly)
    for start_inside in (False, True):  # the octagon clipped first, or started from (when inside the speed's)
        disc = project(g, h, m, u[0], u[1], poly, m - OCTAGON, v[0], v[1], accel * OCTAGON_STRETCH, start_inside)
        assert plain[2] == disc[2]
        if plain[2]:
            np.testing.assert_allclose(disc[:2], plain[:2], rtol=0, atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(x=st.floats(-40.0, 40.0), y=st.floats(-40.0, 40.0), apothem=st.floats(0.5, 10.0))
def test_closed_form_onto_the_speed_octagon_equals_the_clipped_projection(x: float, y: float, apothem: float) -> None:
    g, h = FACETS, np.full(OCTAGON, apothem)
    if (g @ np.array([x, y]) <= h).all():
        return  # inside: the filter keeps such a command as it is
    poly = np.empty((4, 2 * OCTAGON))
    px, py, feasible = project(g, h, OCTAGON, x, y, poly)
    assert feasible
    np.testing.assert_allclose(onto_octagon(x, y, apothem), (px, py), rtol=0, atol=1e-9 * (1.0 + abs(x) + abs(y)))
