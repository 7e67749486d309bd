"""The safety filter's coarse copy of a wall (`geometry.coarse`): distances to it within the tolerance
of the distances to the wall, measured by shapely, an independent method; its search over circles
answers as the grid search does."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

import climb_env
from climb_env.geometry.bank_queries import nearest_segment_pruned
from climb_env.geometry.coarse import CHUNK_SEGMENTS, chunk_circles, coarse_wall, nearest_by_chunks, subdivide
from climb_env.geometry.generator import generate_wall
from climb_env.geometry.wall import Wall
from climb_env.geometry.wall_bank import WallBank

WALLS = {name: climb_env.load_config(name).wall for name in ("paper", "rugged")}


def _wall(name: str, seed: int) -> Wall:
    return generate_wall(seed, WALLS[name])


@settings(max_examples=12, deadline=None)
@given(name=st.sampled_from(sorted(WALLS)), seed=st.integers(0, 10**6),
       tolerance=st.sampled_from([0.005, 0.02, 0.1]), max_segment=st.sampled_from([0.5, 0.99, 1.98]))
def test_every_distance_to_the_copy_is_within_the_tolerance_of_the_distance_to_the_wall(
        name: str, seed: int, tolerance: float, max_segment: float) -> None:
    wall = _wall(name, seed)
    copy = coarse_wall(wall, tolerance, max_segment)
    assert len(copy) < len(wall)
    assert copy.segment_lengths.max() <= max_segment * (1 + 1e-12)
    np.testing.assert_array_equal(copy.points[[0, -1]], wall.points[[0, -1]])
    real, coarse = shapely.LineString(wall.points), shapely.LineString(copy.points)
    # Both ways, at every vertex of each (the two-sided bound the filter's margin rests on)...
    assert shapely.distance(shapely.points(wall.points), coarse).max() <= tolerance * (1 + 1e-9)
    assert shapely.distance(shapely.points(copy.points), real).max() <= tolerance * (1 + 1e-9)
    # ...and at points in the air and in the rock around it.
    rng = np.random.default_rng(seed)
    lo, hi = wall.points.min(axis=0) - 5.0, wall.points.max(axis=0) + 5.0
    query = shapely.points(rng.uniform(lo, hi, (400, 2)))
    gap = np.abs(shapely.distance(query, coarse) - shapely.distance(query, real))
    assert gap.max() <= tolerance * (1 + 1e-9)


def test_a_densely_sampled_smooth_wall_keeps_a_small_fraction_of_its_vertices() -> None:
    wall = _wall("paper", 3)
    assert len(coarse_wall(wall, 0.02, 0.99)) < 0.2 * len(wall)


def test_tolerance_zero_is_the_wall_itself() -> None:
    wall = _wall("rugged", 1)
    assert coarse_wall(wall, 0.0, 0.99) is wall


@pytest.mark.parametrize("tolerance, max_segment, culprit", [
    (-0.01, 1.0, "tolerance"), (float("nan"), 1.0, "tolerance"), (0.02, 0.0, "max_segment"),
    (0.02, float("inf"), "max_segment"),
])
def test_bad_arguments_name_the_culprit(tolerance: float, max_segment: float, culprit: str) -> None:
    with pytest.raises(ValueError, match=culprit):
        coarse_wall(_wall("paper", 0), tolerance, max_segment)


@settings(max_examples=30, deadline=None)
@given(points=st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=2, max_size=12, unique=True),
       max_segment=st.floats(0.1, 10.0))
def test_subdivide_keeps_the_curve_and_bounds_the_segments(points: list, max_segment: float) -> None:
    pts = np.array(points, dtype=float)
    out = subdivide(pts, max_segment)
    assert np.hypot(*np.diff(out, axis=0).T).max() <= max_segment * (1 + 1e-9)
    np.testing.assert_array_equal(out[[0, -1]], pts[[0, -1]])
    # Every new vertex lies on the polyline, and every old one is still a vertex.
    assert shapely.distance(shapely.points(out), shapely.LineString(pts)).max() <= 1e-9 * (1 + np.abs(pts).max())
    assert all(np.isclose(out, p, rtol=0, atol=1e-9).all(axis=1).any() for p in pts)


@settings(max_examples=10, deadline=None)
@given(name=st.sampled_from(sorted(WALLS)), seed=st.integers(0, 10**6))
def test_the_search_over_circles_gives_the_grid_search_answer(name: str, seed: int) -> None:
    """`nearest_by_chunks` equals `nearest_segment_pruned` on the copy, bit for bit, at points near
    the wall and far from it; every circle holds its run's vertices."""
    copy = coarse_wall(_wall(name, seed), 0.02, 1.98)
    circles = chunk_circles(copy.points)
    for c, (cx, cy, radius) in enumerate(circles):
        run = copy.points[c * CHUNK_SEGMENTS: (c + 1) * CHUNK_SEGMENTS + 1]
        assert np.hypot(run[:, 0] - cx, run[:, 1] - cy).max() <= radius
    bank = WallBank(1, len(copy), cell=2.0)
    bank.set_wall(0, copy)
    points, n_points, origin, cells, shape, start, items, skip, np_, nc_, ni_, nk_, slot_row = bank.arrays()
    rng = np.random.default_rng(seed)
    near = copy.points[rng.integers(0, len(copy), 150)] + rng.normal(0.0, 1.5, (150, 2))
    far = rng.uniform(copy.points.min(axis=0) - 30.0, copy.points.max(axis=0) + 30.0, (150, 2))
    for x, y in np.vstack([near, far, copy.points[:20]]):
        grid = nearest_segment_pruned(points, origin[0], cells[0], shape[0, 0], shape[0, 1], start, items, x, y,
                                      0, 0, 0, skip, 0)
        assert nearest_by_chunks(points, 0, n_points[0], circles[None], 0, len(circles), x, y) == grid
