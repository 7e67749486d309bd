"""SHS (eqs. 1-4, SPEC §3): known answers, the fast sweep against the numpy
reference, and an independent ray-casting oracle over random and generated walls."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from climb_env.geometry.shs import compute_shs
from climb_env.geometry import reference
from climb_env.geometry.wall import Wall, resample_polyline
from climb_env.geometry.generator import generate_wall

E = 0.05  # wall resolution of the hand-made walls (m)


def wall_of(corners, e: float = E) -> Wall:
    return Wall(resample_polyline(np.asarray(corners, float), e))


def both(wall, c, radius, **kw):
    fast = compute_shs(wall, c, radius)
    ref = reference.compute_shs(wall, c, radius, **kw)
    return fast, ref


# ---------------------------------------------------------------- known answers
@pytest.mark.parametrize("c", [(0.3, 0.0), (0.0, 0.0), (-7.123, 0.0)])
def test_straight_wall_is_pi(c):
    w = wall_of([(-20, 0), (20, 0)])
    for s in both(w, c, 10.0):
        assert s.alpha == pytest.approx(np.pi, abs=1e-12)
        assert not s.empty
        # a0 on the V^r side (lower index, -x), a_end on the V^l side.
        np.testing.assert_allclose(s.a0, np.array(c) + (-10, 0), atol=1e-9)
        np.testing.assert_allclose(s.a_end, np.array(c) + (10, 0), atol=1e-9)


def test_inside_corner_is_120_degrees():
    w = wall_of([(-20, 0), (5, 0), (5, 20)])
    for s in both(w, (0.0, 0.0), 10.0):
        assert np.degrees(s.alpha) == pytest.approx(120.0, abs=1e-9)
        np.testing.assert_allclose(s.a_end, (5.0, np.sqrt(75.0)), atol=1e-9)


def test_ridge_apex_is_270_degrees_whatever_the_tangent():
    w = wall_of([(-20, 0), (0, 0), (0, -20)])
    for f in (0.0, 0.3, 1.0):
        for s in both(w, (0.0, 0.0), 10.0, tangent_fraction=f):
            assert np.degrees(s.alpha) == pytest.approx(270.0, abs=1e-9)


def test_overhang_sight_angle_past_pi():
    # c on a ridge vertex; V^l climbs, runs back over c as a roof and down
    # below c's level: with u_t = outgoing (+x) its last point is at 201.8 deg.
    w = wall_of([(0.5, -8), (0, 0), (3, 0), (3, 4), (-5, 4), (-5, -2)])
    expected = np.mod(np.arctan2(-8, 0.5), 2 * np.pi) - np.mod(np.arctan2(-2, -5), 2 * np.pi)
    for f in (0.0, 0.5, 1.0):
        for s in both(w, (0.0, 0.0), 10.0, tangent_fraction=f):
            assert s.alpha == pytest.approx(expected, abs=1e-9)
            np.testing.assert_allclose(s.v_l, (-5, -2), atol=1e-9)


def test_chimney_is_below_pi():
    w = wall_of([(-1, 20), (-1, 0), (1, 0), (1, 20)])
    for s in both(w, (0.0, 0.0), 10.0):
        assert s.alpha == pytest.approx(2 * np.arctan2(1.0, np.sqrt(99.0)), abs=1e-9)


def test_closed_cave_is_empty():
    # V^l wraps over c and down into a pit of V^r: no ray from c reaches l.
    w = wall_of([(-3.5, -5), (-3.5, 0.5), (-3, 0), (3, 0), (3, 4), (-4, 4), (-4, -3)])
    fast, ref = both(w, (0.0, 0.0), 10.0)
    assert fast.empty and fast.alpha == 0.0
    # The reference's viewshed is the discrete wall points: at the lip its
    # horizon can be off by the angle one wall segment subtends there (~E / 4 m).
    assert 0.0 <= ref.alpha < E / 4.0


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(radius=0.0), "radius"),
        (dict(radius=-1.0), "radius"),
        (dict(radius=np.inf), "radius"),
        (dict(radius=np.nan), "radius"),
        (dict(climber=(0.0, 1e-5)), "climber"),
        (dict(climber=(np.nan, 0.0)), "climber"),
        (dict(wall=np.array([[0.0, 0.0]])), "wall"),
        (dict(wall=np.array([[0.0, 0.0], [np.nan, 1.0], [2.0, 0.0]])), "wall"),
    ],
)
def test_bad_input_names_the_argument(kwargs, name):
    args = dict(wall=wall_of([(-5, 0), (5, 0)]), climber=(0.0, 0.0), radius=3.0) | kwargs
    for fn in (compute_shs, reference.compute_shs):
        with pytest.raises(ValueError, match=name):
            fn(**args)


def test_accepts_a_raw_array_and_tolerates_1e6_off_the_wall():
    pts = resample_polyline(np.array([(-5.0, 0), (5, 0)]), E)
    s = compute_shs(pts, (0.2, 9e-7), 3.0)
    assert s.alpha == pytest.approx(np.pi) and s.climber[1] == 0.0


# ---------------------------------------------------------------- random walls
@st.composite
def smooth_walls(draw):
    """A random smooth polyline by integrating a random heading (overhangs when it turns past 90 deg)."""
    n_modes = draw(st.integers(1, 3))
    amp = draw(st.lists(st.floats(0.1, 1.6), min_size=n_modes, max_size=n_modes))
    freq = draw(st.lists(st.floats(0.05, 0.8), min_size=n_modes, max_size=n_modes))
    phase = draw(st.lists(st.floats(0, 2 * np.pi), min_size=n_modes, max_size=n_modes))
    e = draw(st.sampled_from([0.05, 0.1]))
    s = np.arange(0.0, 60.0, e)
    heading = sum(a * np.sin(f * s + p) for a, f, p in zip(amp, freq, phase))
    pts = np.cumsum(e * np.c_[np.cos(heading), np.sin(heading)], axis=0)
    try:
        return Wall(pts)
    except ValueError:
        assume(False)


def climber_on(draw, w: Wall) -> np.ndarray:
    if draw(st.booleans()):
        return w.points[draw(st.integers(1, len(w) - 2))]
    return w.point_at(draw(st.floats(0.0, w.length)))


def in_air_cone(w: Wall, c: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Directions that leave c into the air (left of the wall) locally."""
    loc = w.locate(c)
    i, t = loc.segment, loc.t
    d = np.c_[np.cos(theta), np.sin(theta)]
    if 0 < t < 1:
        u = w.segment_vectors[i]
        return u[0] * d[:, 1] - u[1] * d[:, 0] > 0
    k = i + (t >= 1)
    if k == 0 or k == len(w) - 1:
        u = w.segment_vectors[min(k, len(w) - 2)]
        return u[0] * d[:, 1] - u[1] * d[:, 0] > 0
    u_in, u_out = w.segment_vectors[k - 1], w.segment_vectors[k]
    left_out = u_out[0] * d[:, 1] - u_out[1] * d[:, 0] > 0
    left_in = u_in[0] * d[:, 1] - u_in[1] * d[:, 0] > 0
    inside_corner = u_in[0] * u_out[1] - u_in[1] * u_out[0] > 0
    return (left_in & left_out) if inside_corner else (left_in | left_out)


def ray_free(w: Wall, c: np.ndarray, theta: np.ndarray, radius: float) -> np.ndarray:
    """Oracle: the ray from c at angle theta leaves into the air and meets no wall within radius."""
    d = np.c_[np.cos(theta), np.sin(theta)]
    a, v = w.points[:-1], w.segment_vectors
    den = d[:, None, 0] * v[None, :, 1] - d[:, None, 1] * v[None, :, 0]
    ac = a[None] - c
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (ac[..., 0] * v[None, :, 1] - ac[..., 1] * v[None, :, 0]) / den
        u = (ac[..., 0] * d[:, None, 1] - ac[..., 1] * d[:, None, 0]) / den
    hit = (den != 0) & (s > 1e-7) & (s <= radius) & (u >= 0) & (u <= 1)
    return in_air_cone(w, c, theta) & ~hit.any(axis=1)


def check_against_rays(w: Wall, c: np.ndarray, radius: float) -> None:
    s = compute_shs(w, c, radius)
    if s.empty:
        return
    th0 = np.arctan2(*(s.a0 - s.climber)[::-1])
    inside = th0 - s.alpha * np.linspace(0, 1, 41)[1:-1]  # clockwise from a0
    assert ray_free(w, s.climber, inside, radius).all()
    # Just past either edge the ray is blocked (by the wall or the rock at c):
    # the free interval around the sector is the sector, to 1e-6 rad.
    outside = np.array([th0 + 1e-6, th0 - s.alpha - 1e-6])
    assert not ray_free(w, s.climber, outside, radius).any()


#: Largest angle a point-sampling artefact of the reference can open (one segment seen from 1 m).
SLIVER = 0.1
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])


@pytest.mark.reference
@SETTINGS
@given(data=st.data(), w=smooth_walls(), radius=st.floats(2.0, 15.0))
def test_fast_equals_reference_on_random_walls(data, w, radius):
    c = climber_on(data.draw, w)
    fast, ref = both(w, c, radius)
    if fast.empty and not ref.empty:
        # The closed-cave case (test_closed_cave_is_empty): the reference's viewshed is the
        # discrete wall points, so at a lip that closes the sector it can leave a sliver
        # narrower than the angle one wall segment subtends there (seen up to 0.42 of it
        # over 12,600 random cases); the sweep follows the continuous wall.
        lip = min(np.hypot(*(ref.v_l - ref.climber)), np.hypot(*(ref.v_r - ref.climber)))
        assert ref.alpha < w.max_segment_length / lip
        return
    assert fast.alpha == pytest.approx(ref.alpha, abs=1e-9)
    if not ref.empty and ref.alpha > 1e-9:
        np.testing.assert_allclose(fast.v_l, ref.v_l, atol=1e-9)
        np.testing.assert_allclose(fast.v_r, ref.v_r, atol=1e-9)
        np.testing.assert_allclose(fast.a0, ref.a0, atol=1e-9)
        np.testing.assert_allclose(fast.a_end, ref.a_end, atol=1e-9)
        assert np.hypot(*(fast.a0 - fast.climber)) == pytest.approx(radius)


@SETTINGS
@given(data=st.data(), w=smooth_walls(), radius=st.floats(2.0, 15.0))
def test_sector_is_free_and_tight_on_random_walls(data, w, radius):
    check_against_rays(w, climber_on(data.draw, w), radius)


@SETTINGS
@given(data=st.data(), w=smooth_walls(), f=st.floats(0.0, 1.0))
def test_independent_of_the_tangent_at_a_vertex(data, w, f):
    c = w.points[data.draw(st.integers(1, len(w) - 2))]
    a = reference.compute_shs(w, c, 10.0, tangent_fraction=0.0)
    b = reference.compute_shs(w, c, 10.0, tangent_fraction=f)
    assert a.alpha == pytest.approx(b.alpha, abs=1e-9)
    fast = compute_shs(w, c, 10.0)
    if fast.empty and 0.0 < b.alpha < SLIVER:
        # The reference's point-sampled visibility can leave a sliver in a closed
        # pocket; the rays decide: none inside it may be free.
        th0 = np.arctan2(*(b.a0 - b.climber)[::-1])
        sliver = th0 - b.alpha * np.linspace(0, 1, 21)[1:-1]
        assert not ray_free(w, b.climber, sliver, 10.0).any()
    else:
        assert fast.alpha == pytest.approx(b.alpha, abs=1e-9)


GENERATED = [generate_wall(seed) for seed in range(3)]


@pytest.mark.reference
@settings(max_examples=40, deadline=None)
@given(k=st.integers(0, len(GENERATED) - 1), u=st.floats(0.0, 1.0), radius=st.floats(3.0, 20.0))
def test_generated_walls_fast_reference_and_rays(k, u, radius):
    w = GENERATED[k]
    c = w.point_at(u * w.length)
    fast, ref = both(w, c, radius)
    assert fast.alpha == pytest.approx(ref.alpha, abs=1e-9)
    check_against_rays(w, c, radius)


@pytest.mark.reference
def test_a_lip_sliver_of_the_reference_is_closed() -> None:
    # A case the random-wall comparison found: the reference leaves 0.0021 rad between its
    # discrete lip point and the far side, under a tenth of what one 5 cm segment subtends at
    # the lip (2.15 m away); the continuous wall closes it, and the sweep says empty.
    amp, freq, phase = [1.3876651409492675, 0.7999998095284148], [0.6724184608707117, 0.4429224231701785], \
        [6.0088278808307924, 4.502579811916382]
    s = np.arange(0.0, 60.0, 0.05)
    heading = sum(a * np.sin(f * s + p) for a, f, p in zip(amp, freq, phase))
    w = Wall(np.cumsum(0.05 * np.c_[np.cos(heading), np.sin(heading)], axis=0))
    fast, ref = both(w, np.array([26.229687917553374, 0.20864763401712694]), 3.5907781057415877)
    assert fast.empty and fast.alpha == 0.0
    assert 0.0 < ref.alpha < 0.1 * 0.05 / 2.0
