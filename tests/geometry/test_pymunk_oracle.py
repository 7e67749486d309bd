"""Chipmunk2D (pymunk) as an independent oracle for the WallBank queries on the same walls:
ray casts (segment_query_first), the nearest-rock distance (point_query_nearest) and contact
(shape_query with the UAV's disc)."""

from __future__ import annotations

import numpy as np
import pytest

pymunk = pytest.importorskip("pymunk")

from climb_env.geometry.generator import generate_wall  # noqa: E402
from climb_env.geometry.queries import ray_cast, segment_blocked, signed_distance  # noqa: E402
from climb_env.geometry.wall_bank import WallBank  # noqa: E402

MAX_RANGE = 20.0
#: Distances within this of a decision threshold are left out: both libraries round there.
TIE = 1e-6


def chipmunk_wall(points: np.ndarray) -> pymunk.Space:
    """A Chipmunk space holding the wall polyline as zero-radius static segments."""
    space = pymunk.Space()
    body = space.static_body
    space.add(*[pymunk.Segment(body, tuple(a), tuple(b), 0.0) for a, b in zip(points[:-1], points[1:])])
    return space


@pytest.fixture(scope="module", params=[0, 7])
def scene(request):
    wall = generate_wall(request.param, length=60.0, e=0.1)
    bank = WallBank(1, len(wall))
    bank.set_wall(0, wall)
    rng = np.random.default_rng(request.param)
    # Points in the air, 0.05-12 m off the wall (the UAVs' envelope), away from its ends.
    base = wall.point_at(rng.uniform(10.0, 50.0, 300))
    normal_ish = np.c_[rng.uniform(-3.0, 3.0, 300), rng.uniform(0.05, 12.0, 300)]
    pts = base + normal_ish
    air = signed_distance(bank, np.zeros(len(pts), np.int64), pts, MAX_RANGE) > 0
    return wall, bank, chipmunk_wall(wall.points), pts[air]


def test_ray_casts_match_chipmunks_first_hit(scene) -> None:
    wall, bank, space, pts = scene
    rng = np.random.default_rng(1)
    ang = rng.uniform(0.0, 2.0 * np.pi, len(pts))
    dirs = np.c_[np.cos(ang), np.sin(ang)]
    got = ray_cast(bank, np.zeros(len(pts), np.int64), pts, dirs, MAX_RANGE)
    expected = np.full(len(pts), MAX_RANGE)
    for k, (p, d) in enumerate(zip(pts, dirs)):
        hit = space.segment_query_first(tuple(p), tuple(p + MAX_RANGE * d), 0.0, pymunk.ShapeFilter())
        if hit is not None:
            expected[k] = hit.alpha * MAX_RANGE
    assert (expected < MAX_RANGE).sum() > len(pts) // 4  # many rays do hit rock
    np.testing.assert_allclose(got, expected, atol=1e-6)


def test_sight_lines_blocked_as_chipmunk_sees_them(scene) -> None:
    wall, bank, space, pts = scene
    rng = np.random.default_rng(2)
    targets = pts[rng.permutation(len(pts))]
    got = segment_blocked(bank, np.zeros(len(pts), np.int64), pts, targets)
    expected = np.zeros(len(pts), bool)
    for k, (p, q) in enumerate(zip(pts, targets)):
        length = np.linalg.norm(q - p)
        hit = space.segment_query_first(tuple(p), tuple(q), 0.0, pymunk.ShapeFilter())
        expected[k] = hit is not None and hit.alpha * length < length - TIE
    assert 0 < expected.sum() < len(pts)  # both kinds occur
    np.testing.assert_array_equal(got, expected)


def test_nearest_rock_distance_matches_chipmunk(scene) -> None:
    wall, bank, space, pts = scene
    got = signed_distance(bank, np.zeros(len(pts), np.int64), pts, MAX_RANGE)
    expected = np.array([space.point_query_nearest(tuple(p), MAX_RANGE, pymunk.ShapeFilter()).distance
                         for p in pts])
    np.testing.assert_allclose(got, np.minimum(expected, MAX_RANGE), atol=1e-9)


@pytest.mark.parametrize("touch", [0.3, 1.0])
def test_contact_matches_chipmunks_disc_overlap(scene, touch: float) -> None:
    # The env's contact: clearance below the UAV's radius plus margin; Chipmunk's: its disc overlaps a segment.
    wall, bank, space, pts = scene
    clearance = signed_distance(bank, np.zeros(len(pts), np.int64), pts, MAX_RANGE)
    keep = np.abs(clearance - touch) > TIE
    got = clearance[keep] < touch
    expected = []
    for p in pts[keep]:
        disc = pymunk.Circle(pymunk.Body(body_type=pymunk.Body.KINEMATIC), touch, offset=tuple(p))
        disc.cache_bb()
        expected.append(bool(space.shape_query(disc)))
    assert 0 < got.sum() < got.size  # contacts and clear points both occur
    np.testing.assert_array_equal(got, np.array(expected))
