"""Batched wall queries (climb_env.geometry.queries) against brute-force numpy and shapely."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from climb_env.geometry.segment_grid import build_grid
from climb_env.geometry.queries import ray_cast, segment_blocked, signed_distance
from climb_env.geometry.wall_bank import WallBank
from climb_env.geometry.wall import Wall, resample_polyline
from climb_env.geometry.generator import generate_wall

GENERATED = [generate_wall(seed, length=60.0, e=0.1) for seed in range(4)]


def random_wall(seed: int) -> Wall:
    """A random smooth simple polyline (integrated random heading), 30 m at 0.1 m."""
    rng = np.random.default_rng(seed)
    for _ in range(50):
        s = np.arange(0.0, 30.0, 0.1)
        a, f, p = rng.uniform(0.1, 1.5, 3), rng.uniform(0.05, 0.8, 3), rng.uniform(0, 2 * np.pi, 3)
        heading = (a[:, None] * np.sin(f[:, None] * s + p[:, None])).sum(0)
        try:
            return Wall(np.cumsum(0.1 * np.c_[np.cos(heading), np.sin(heading)], axis=0))
        except ValueError:
            continue
    raise AssertionError("no simple random wall")


def brute_hits(w: Wall, o: np.ndarray, d: np.ndarray):
    """Ray parameters t (o + t d) and segment parameters u of every ray-segment pair."""
    a, v = w.points[:-1], w.segment_vectors
    den = d[:, None, 0] * v[None, :, 1] - d[:, None, 1] * v[None, :, 0]
    ao = a[None] - o[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ao[..., 0] * v[None, :, 1] - ao[..., 1] * v[None, :, 0]) / den
        u = (ao[..., 0] * d[:, None, 1] - ao[..., 1] * d[:, None, 0]) / den
    ok = (den != 0) & (u >= 0) & (u <= 1)
    return np.where(ok, t, np.nan)


def bank_of(walls) -> WallBank:
    bank = WallBank(len(walls), max(len(w) for w in walls))
    for k, w in enumerate(walls):
        bank.set_wall(k, w)
    return bank


def queries(rng, walls, n, margin=8.0):
    slots = rng.integers(0, len(walls), n)
    lo = np.array([w.points.min(0) for w in walls])[slots] - margin
    hi = np.array([w.points.max(0) for w in walls])[slots] + margin
    return slots, rng.uniform(lo, hi)


@pytest.mark.reference
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), max_range=st.floats(0.5, 25.0))
def test_ray_cast_matches_brute_force(seed, max_range):
    rng = np.random.default_rng(seed)
    walls = [random_wall(seed), GENERATED[seed % len(GENERATED)]]
    bank = bank_of(walls)
    slots, o = queries(rng, walls, 200)
    ang = rng.uniform(0, 2 * np.pi, len(slots))
    d = np.c_[np.cos(ang), np.sin(ang)] * rng.uniform(0.1, 3.0, (len(slots), 1))  # not unit
    got = ray_cast(bank, slots, o, d, max_range)
    for k in range(len(walls)):
        sel = slots == k
        dn = d[sel] / np.hypot(*d[sel].T)[:, None]
        t = brute_hits(walls[k], o[sel], dn)
        want = np.nanmin(np.where(t >= 0, t, np.nan), axis=1, initial=np.inf)
        np.testing.assert_allclose(got[sel], np.minimum(want, max_range), atol=1e-9)


@pytest.mark.reference
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000))
def test_segment_blocked_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    walls = [random_wall(seed + 1), GENERATED[seed % len(GENERATED)]]
    bank = bank_of(walls)
    slots, p = queries(rng, walls, 300)
    q = p + rng.normal(0, 6.0, p.shape)
    got = segment_blocked(bank, slots, p, q)
    for k in range(len(walls)):
        sel = slots == k
        t = brute_hits(walls[k], p[sel], q[sel] - p[sel])
        want = ((t > 1e-9) & (t < 1 - 1e-9)).any(axis=1)
        np.testing.assert_array_equal(got[sel], want)
    assert got.any() and not got.all()


def test_segment_blocked_sight_lines_to_the_wall_itself():
    w = Wall(resample_polyline(np.array([(-10.0, 0), (0, 0), (0, 10)]), 0.1))
    bank = bank_of([w])
    p = np.array([[-3.0, 3.0], [-3.0, 3.0], [-3.0, -3.0]])
    q = np.array([[-5.0, 0.0], [0.0, 8.0], [-3.0, 3.0]])  # ends on the wall; ends on it; through it
    np.testing.assert_array_equal(segment_blocked(bank, np.zeros(3, int), p, q), [False, False, True])


@pytest.mark.reference
@pytest.mark.parametrize("k", range(len(GENERATED)))
def test_signed_distance_matches_shapely(k):
    w = GENERATED[k]
    rng = np.random.default_rng(k)
    pts = w.points
    # The rock: the wall closed far below (walls run along +x with air at +y).
    floor = pts[:, 1].min() - 30.0
    rock = shapely.Polygon(np.vstack([pts, [(pts[-1, 0], floor), (pts[0, 0], floor)]]))
    assert rock.is_valid
    line = shapely.LineString(pts)
    x = np.c_[rng.uniform(5, pts[-1, 0] - 5, 3000), rng.uniform(pts[:, 1].min() - 6, pts[:, 1].max() + 6, 3000)]
    geoms = shapely.points(x)
    dist = shapely.distance(geoms, line)
    keep = dist > 1e-6
    sign = np.where(shapely.contains(rock, geoms), -1.0, 1.0)
    assert (sign[keep] < 0).sum() > 100 and (sign[keep] > 0).sum() > 100
    bank = bank_of([w])
    for max_range in (2.0, 50.0):
        got = signed_distance(bank, np.zeros(keep.sum(), int), x[keep], max_range)
        want = sign[keep] * np.minimum(dist[keep], max_range)
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_set_wall_leaves_the_other_slots_unchanged():
    rng = np.random.default_rng(0)
    walls = [GENERATED[0], random_wall(3), GENERATED[1]]
    bank = bank_of(walls)
    slots, o = queries(rng, walls, 600)
    ang = rng.uniform(0, 2 * np.pi, len(slots))
    d = np.c_[np.cos(ang), np.sin(ang)]

    def answers(b):
        return (ray_cast(b, slots, o, d, 15.0), segment_blocked(b, slots, o, o + 5 * d), signed_distance(b, slots, o, 5.0))

    before = answers(bank)
    bank.set_wall(1, GENERATED[2])
    after = answers(bank)
    fresh = answers(bank_of([walls[0], GENERATED[2], walls[2]]))
    other = slots != 1
    for b, a, f in zip(before, after, fresh):
        np.testing.assert_array_equal(a[other], b[other])
        np.testing.assert_array_equal(a, f)
    assert not np.array_equal(after[0][~other], before[0][~other])


def test_grid_lists_every_segment_in_the_cells_it_crosses():
    w = random_wall(7)
    g = build_grid(w.points, 0.7)
    nx, ny = g.shape
    a, b = w.points[:-1], w.points[1:]
    for c in range(nx * ny):
        ids = g.items[g.start[c] : g.start[c + 1]]
        assert np.all(np.diff(ids) > 0)
        box_lo = g.origin + g.cell * np.array([c // ny, c % ny])
        # A segment meeting the cell's interior is listed (a shapely check).
        cell = shapely.box(*(box_lo + 1e-9), *(box_lo + g.cell - 1e-9))
        meets = shapely.intersects(cell, shapely.linestrings(np.stack([a, b], 1)))
        assert set(np.flatnonzero(meets)) <= set(ids.tolist())


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda b: ray_cast(b, [0], [[0.0, 1.0]], [[0.0, 0.0]], 5.0), "directions"),
        (lambda b: ray_cast(b, [3], [[0.0, 1.0]], [[1.0, 0.0]], 5.0), "slots"),
        (lambda b: ray_cast(b, [1], [[0.0, 1.0]], [[1.0, 0.0]], 5.0), "slots"),
        (lambda b: ray_cast(b, [0], [[np.nan, 1.0]], [[1.0, 0.0]], 5.0), "origins"),
        (lambda b: ray_cast(b, [0], [[0.0, 1.0]], [[1.0, 0.0]], 0.0), "max_range"),
        (lambda b: segment_blocked(b, [0], [[0.0, 1.0]], [[1.0, np.inf]]), "q"),
        (lambda b: signed_distance(b, [0, 0], [[0.0, 1.0]], 1.0), "points"),
        (lambda b: b.set_wall(0, np.zeros((50, 2))), "points"),
        (lambda b: b.set_wall(0, np.c_[np.arange(20.0), np.zeros(20)]), "max_points"),
    ],
)
def test_bad_queries_name_the_argument(call, name):
    bank = WallBank(2, 10)
    bank.set_wall(0, np.c_[np.arange(5.0), np.zeros(5)])
    with pytest.raises(ValueError, match=name):
        call(bank)


@pytest.mark.reference
@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), radius=st.floats(0.0, 20.0))
def test_wall_segments_near_and_locate_match_brute_force(seed, radius):
    w = random_wall(seed)
    rng = np.random.default_rng(seed)
    p = rng.uniform(w.points.min(0) - 10, w.points.max(0) + 10)
    a, v = w.points[:-1], w.segment_vectors
    t = np.clip(np.einsum("ij,ij->i", p - a, v) / w.segment_lengths**2, 0, 1)
    d = np.hypot(*(a + t[:, None] * v - p).T)
    near = w.segments_near(p, radius)
    # Exact up to round-off at the boundary of the disk.
    assert set(np.flatnonzero(d <= radius - 1e-9)) <= set(near.tolist()) <= set(np.flatnonzero(d <= radius + 1e-9))
    loc = w.locate(p)
    assert loc.distance == pytest.approx(d.min(), abs=1e-12)
    assert d[loc.segment] == pytest.approx(d.min(), abs=1e-12)
