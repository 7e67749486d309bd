"""The wall generator's and the climber's numba kernels against the numpy they replace, bit for bit (SPEC §1-2).

A seed fixes a wall, and the evaluation figures and trained policies depend on
seed -> wall, so each kernel must do numpy's arithmetic exactly: the same
operations in the same order (np.hypot is libm's hypot in both, np.cumsum is
a sequential sum). Here each kernel meets its numpy spelling, the one the
generator used before the kernels, on random input; and `generate_wall` meets
a numpy transcription of the whole pipeline. Equality is of the bytes, so a
flipped sign of zero fails too.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.ndimage import gaussian_filter1d

from climb_env.geometry import generator
from climb_env.geometry import generator_kernels
from climb_env.geometry.climber import ClimberParams, _along_wall, climber_trajectory
from climb_env.geometry.wall import Wall, resample_polyline_kernel, _segment_table, resample_polyline
from climb_env.geometry.generator import WallParams, generate_wall

pytestmark = pytest.mark.reference

FEATURE_COUNTS = ("n_ridges", "n_dihedrals", "n_chimneys", "n_offwidths", "n_overhangs")


def assert_same_bits(got: np.ndarray, want: np.ndarray) -> None:
    got, want = np.asarray(got), np.asarray(want)
    assert got.dtype == want.dtype and got.shape == want.shape, (got.dtype, got.shape, want.dtype, want.shape)
    if got.tobytes() != want.tobytes():
        bad = np.flatnonzero(got.reshape(-1).view(np.uint8 if got.dtype == bool else np.int64)
                             != want.reshape(-1).view(np.uint8 if want.dtype == bool else np.int64))
        pytest.fail(f"{bad.size} elements differ, first at flat index {bad[0]}: "
                    f"{got.reshape(-1)[bad[0]]!r} != {want.reshape(-1)[bad[0]]!r}")


# ------------------------------------------------- the numpy spellings
def resample_numpy(pts: np.ndarray, e: float) -> np.ndarray:
    seg = np.diff(pts, axis=0)
    pieces = np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / (e * (1.0 - 1e-9))).astype(np.intp)
    start = np.repeat(np.arange(len(seg)), pieces)
    offset = np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    t = offset / np.repeat(np.maximum(pieces, 1), pieces)
    return np.concatenate([pts[start] + t[:, None] * seg[start], pts[-1:]])


def arc_length_numpy(pts: np.ndarray) -> np.ndarray:
    return np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]


def unit_tangents_numpy(pts: np.ndarray) -> np.ndarray:
    tangent = np.gradient(pts, axis=0)
    tangent /= np.hypot(*tangent.T)[:, None]
    return tangent


def offset_numpy(pts: np.ndarray, tangent: np.ndarray, r: np.ndarray) -> np.ndarray:
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    normal /= np.hypot(*normal.T)[:, None]
    return pts + r[:, None] * normal


def midpoint_levels_numpy(z: np.ndarray, hurst: float) -> np.ndarray:
    size = len(z) - 1
    r = np.empty(size + 1)
    r[0], r[size] = z[0], z[1]
    used, step, scale = 2, size, 1.0
    while step > 1:
        half = step // 2
        count = size // step
        r[half:size:step] = 0.5 * (r[0:size:step] + r[step::step]) + scale * z[used:used + count]
        used += count
        scale *= 0.5**hurst
        step = half
    return r


def corner_ramp_numpy(s: np.ndarray, corner_s: np.ndarray, ramp: float) -> np.ndarray:
    k = np.clip(np.searchsorted(corner_s, s), 1, corner_s.size)
    nearest = np.minimum(np.abs(s - corner_s[k - 1]), np.abs(s - corner_s[np.minimum(k, corner_s.size - 1)]))
    return np.clip(nearest / ramp, 0.0, 1.0)


def feature_polyline_numpy(rng: np.random.Generator, p: WallParams) -> np.ndarray:
    """`_feature_polyline` as first written (the features themselves are the generator's)."""
    kinds = [name for name in FEATURE_COUNTS for _ in range(int(getattr(p, name)))]
    order = rng.permutation(len(kinds))
    shapes = [(kinds[k], generator._FEATURES[kinds[k]](rng, p)) for k in order]
    widths = np.array([s[-1, 0] for _, s in shapes])
    n = len(shapes)
    slack = p.length - 2.0 * p.end_margin - widths.sum() - max(n - 1, 0) * p.min_gap
    share = rng.dirichlet(np.ones(n + 1)) * slack
    gaps = share + np.r_[p.end_margin, np.full(max(n - 1, 0), p.min_gap), p.end_margin][: n + 1]
    pieces = [np.zeros((1, 2))]
    x, level = gaps[0], 0.0
    for k, (kind, shape) in enumerate(shapes):
        local = shape.copy()
        if kind == "n_dihedrals" and rng.random() >= 0.5 - 0.4 * np.tanh(level / 3.0):
            local[:, 1] *= -1.0
        pieces.append(local + [x, level])
        x += local[-1, 0] + gaps[k + 1]
        level += local[-1, 1]
    pieces.append(np.array([[p.length, level]]))
    pts = np.concatenate(pieces)
    return pts[np.r_[True, np.any(np.diff(pts, axis=0) != 0, axis=1)]]


def midpoint_displacement_numpy(rng: np.random.Generator, n: int, hurst: float) -> np.ndarray:
    levels = max(int(np.ceil(np.log2(max(n, 1)))), 1)
    size = 2**levels
    r = midpoint_levels_numpy(rng.normal(size=size + 1), hurst)
    r = np.interp(np.linspace(0.0, size, n + 1), np.arange(size + 1), r)
    r -= r.mean()
    peak = np.abs(r).max()
    return r / peak if peak > 0 else r


def edge_envelope_numpy(skeleton: np.ndarray, s: np.ndarray) -> np.ndarray:
    v = np.diff(skeleton, axis=0)
    turn = np.arctan2(v[:-1, 0] * v[1:, 1] - v[:-1, 1] * v[1:, 0], np.einsum("ij,ij->i", v[:-1], v[1:]))
    corner_s = np.r_[0.0, np.cumsum(np.hypot(*v.T))][1:-1][np.abs(turn) > np.radians(generator._SHARP_TURN_DEG)]
    if corner_s.size == 0:
        return np.ones_like(s)
    return corner_ramp_numpy(s, corner_s, generator._EDGE_RAMP)


def roughen_numpy(rng: np.random.Generator, pts: np.ndarray, amplitude: float, p: WallParams) -> np.ndarray:
    dense = resample_numpy(pts, p.e)
    if amplitude == 0:
        return dense
    s = arc_length_numpy(dense)
    tangent = gaussian_filter1d(unit_tangents_numpy(dense), sigma=generator._NORMAL_SMOOTHING / p.e, axis=0,
                                mode="nearest")
    grid = int(np.ceil(s[-1] / p.e))
    profile = midpoint_displacement_numpy(rng, grid, p.roughness_hurst)
    r = amplitude * np.interp(s, np.linspace(0.0, s[-1], grid + 1), profile) * edge_envelope_numpy(pts, s)
    return resample_numpy(offset_numpy(dense, tangent, r), p.e)


def generate_wall_numpy(seed: int, p: WallParams) -> np.ndarray:
    """The points of `generate_wall(seed, p)`, in numpy throughout."""
    rng = np.random.default_rng(seed)
    skeleton = feature_polyline_numpy(rng, p)
    amplitude = float(p.roughness)
    for _ in range(generator._ROUGHNESS_RETRIES):
        pts = roughen_numpy(rng, skeleton, amplitude, p)
        if Wall(pts, max_spacing=p.e, check_simple=False).is_simple():
            return pts
        amplitude *= 0.5
    return roughen_numpy(rng, skeleton, 0.0, p)


# ------------------------------------------------- random input
def polyline(seed: int, n: int, repeats: bool) -> np.ndarray:
    """A random walk of n >= 1 points at all scales; with `repeats`, some consecutive points repeated."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(size=(n, 2)) * 10.0 ** rng.uniform(-3, 1, size=(n, 1))
    if repeats:
        steps[rng.random(n) < 0.2] = 0.0
    return np.cumsum(steps, axis=0) - 0.5 * rng.normal(size=2)


def dense_polyline(seed: int) -> np.ndarray:
    """A wall-like dense polyline (spacing ~ e), possibly with repeated points."""
    rng = np.random.default_rng(seed)
    return resample_numpy(polyline(seed, int(rng.integers(2, 30)), bool(rng.integers(2))), 0.1)


# ------------------------------------------------- kernel = numpy spelling
@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40), repeats=st.booleans(),
       e=st.floats(1e-3, 5.0))
def test_resample_kernel_equals_numpy(seed, n, repeats, e):
    pts = polyline(seed, n, repeats)
    assert_same_bits(resample_polyline_kernel(pts, e), resample_numpy(pts, e))
    assert_same_bits(resample_polyline(pts, e), resample_numpy(pts, e))


def test_resample_takes_any_float_array_layout():
    pts = polyline(3, 20, True)
    for view in (np.asfortranarray(pts), pts[::-1][::-1], np.repeat(pts, 2, axis=0)[::2]):
        assert_same_bits(resample_polyline(view, 0.05), resample_numpy(pts, 0.05))
    frozen = pts.copy()
    frozen.setflags(write=False)
    assert_same_bits(resample_polyline(frozen, 0.05), resample_numpy(pts, 0.05))


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_arc_length_tangent_and_offset_kernels_equal_numpy(seed):
    dense = dense_polyline(seed)
    assume(len(dense) >= 2)  # repeated points can collapse a short polyline; a wall has >= 2
    assert_same_bits(generator_kernels.arc_length(dense), arc_length_numpy(dense))
    with np.errstate(invalid="ignore"):  # a repeated point's central difference can be 0 / 0 in both
        tangent = unit_tangents_numpy(dense)
    assert_same_bits(generator_kernels.unit_tangents(dense), tangent)
    smooth = gaussian_filter1d(np.nan_to_num(tangent), sigma=2.5, axis=0, mode="nearest")
    r = np.random.default_rng(seed).normal(size=len(dense)) * 0.1
    with np.errstate(invalid="ignore"):
        assert_same_bits(generator_kernels.offset_along_normals(dense, smooth, r), offset_numpy(dense, smooth, r))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), levels=st.integers(1, 13), hurst=st.floats(0.01, 1.0))
def test_midpoint_levels_kernel_equals_numpy(seed, levels, hurst):
    z = np.random.default_rng(seed).normal(size=2**levels + 1)
    assert_same_bits(generator_kernels.midpoint_levels(z, 0.5**hurst), midpoint_levels_numpy(z, hurst))


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), num=st.integers(2, 5000), stop=st.floats(1e-3, 1e4),
       power_of_two=st.booleans())
def test_linspace_kernel_equals_numpy(seed, num, stop, power_of_two):
    if power_of_two:  # the midpoint profile's grid
        stop = float(2 ** (seed % 14))
    assert_same_bits(generator_kernels.linspace(stop, num), np.linspace(0.0, stop, num))


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), on_nodes=st.booleans(), shuffled=st.booleans(), special=st.booleans())
def test_interp_kernel_equals_numpy(seed, on_nodes, shuffled, special):
    rng = np.random.default_rng(seed)
    xp = np.cumsum(rng.uniform(1e-3, 1.0, size=int(rng.integers(2, 3000))))
    fp = rng.normal(size=xp.size)
    x = np.sort(rng.uniform(xp[0] - 1.0, xp[-1] + 1.0, size=int(rng.integers(1, 3000))))
    if on_nodes:
        x = np.sort(np.r_[x, rng.choice(xp, size=x.size // 3 + 1), xp[0], xp[-1]])
    if special:  # nan samples, and inf values (a nan interpolation, retried from the right node)
        x[rng.random(x.size) < 0.05] = np.nan
        fp[rng.random(fp.size) < 0.05] = np.inf
    if shuffled:
        x = rng.permutation(x)
    with np.errstate(invalid="ignore"):
        assert_same_bits(generator_kernels.interp(x, xp, fp), np.interp(x, xp, fp))


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), corners=st.integers(1, 12), exact=st.booleans())
def test_corner_ramp_kernel_equals_numpy(seed, corners, exact):
    rng = np.random.default_rng(seed)
    s = np.r_[0.0, np.cumsum(rng.uniform(0.0, 0.1, size=int(rng.integers(1, 3000))))]
    corner_s = np.sort(rng.uniform(-1.0, s[-1] + 1.0, size=corners))
    if exact:  # corners on samples, and duplicates
        corner_s = np.sort(np.r_[corner_s, rng.choice(s, size=corners)])
    assert_same_bits(generator_kernels.corner_ramp(s, corner_s, 0.5), corner_ramp_numpy(s, corner_s, 0.5))


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_segment_table_kernel_equals_numpy(seed):
    pts = polyline(seed, int(np.random.default_rng(seed).integers(2, 300)), False)
    seg, seg_len, cumulative = _segment_table(pts)
    assert_same_bits(seg, np.diff(pts, axis=0))
    assert_same_bits(seg_len, np.hypot(seg[:, 0], seg[:, 1]))
    assert_same_bits(cumulative, np.concatenate([[0.0], np.cumsum(seg_len)]))


def test_uniform_is_numpys_uniform_draw_for_draw():
    drawn = np.sort(np.random.default_rng(0).uniform(-100.0, 100.0, size=(20_000, 2)), axis=1)
    bounds = [(0.3, 0.6), (0.3, 1.0), (0.8, 1.0), (60.0, 130.0), (2.0, 2.0), *drawn.tolist()]
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    got = [generator._uniform(a, lo, hi) for lo, hi in bounds]
    want = [b.uniform(lo, hi) for lo, hi in bounds]
    assert_same_bits(np.array(got), np.array(want))
    assert a.random() == b.random()  # and the streams are still in step


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), monotone=st.booleans())
def test_along_wall_kernel_equals_point_at_and_tangent_at(seed, monotone):
    rng = np.random.default_rng(seed)
    wall = Wall(polyline(seed, int(rng.integers(2, 200)), False), check_simple=False)
    s = rng.uniform(-1.0, wall.length + 1.0, size=500)
    on_vertex = rng.random(500) < 0.2
    s[on_vertex] = rng.choice(wall.cumulative_length, size=int(on_vertex.sum()))
    s[:3] = [0.0, -0.0, wall.length]
    if monotone:
        s = np.sort(s)
    speed = rng.uniform(0.0, 2.0, size=500)
    position, velocity = _along_wall(wall.cumulative_length, wall.points, wall.segment_vectors,
                                     wall.segment_lengths, s, speed)
    assert_same_bits(position, wall.point_at(s))
    assert_same_bits(velocity, speed[:, None] * wall.tangent_at(s))


# ------------------------------------------------- the whole generator
@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    counts=st.tuples(*[st.integers(0, 4)] * 5),
    roughness=st.floats(0.0, 0.18),
    e=st.sampled_from([0.1, 0.05, 0.02]),
    hurst=st.floats(0.05, 1.0),
    length=st.floats(80.0, 200.0),
)
def test_generate_wall_equals_its_numpy_transcription(seed, counts, roughness, e, hurst, length):
    p = WallParams(**dict(zip(FEATURE_COUNTS, counts)), roughness=roughness, e=e, roughness_hurst=hurst,
                   length=length)
    assert_same_bits(generate_wall(seed, p).points, generate_wall_numpy(seed, p))


def test_scenario_walls_equal_their_numpy_transcription(scenario):
    from climb_env.config.schema import load_config

    p = load_config(scenario).wall
    for seed in range(15):
        assert_same_bits(generate_wall(seed, p).points, generate_wall_numpy(seed, p))


def test_generated_wall_tables_equal_numpy():
    wall = generate_wall(11, dataclasses.replace(WallParams(), roughness=0.1))
    assert_same_bits(wall.segment_vectors, np.diff(wall.points, axis=0))
    assert_same_bits(wall.segment_lengths, np.hypot(*np.diff(wall.points, axis=0).T))
    assert_same_bits(wall.cumulative_length, np.r_[0.0, np.cumsum(wall.segment_lengths)])


@pytest.mark.parametrize("profile", ["constant", "stop_and_go", "random"])
def test_climber_positions_equal_point_at(profile):
    wall = generate_wall(2)
    times = np.arange(0.0, 600.0, 0.04)  # long enough to reach the end, stopping a third of the time
    tr = climber_trajectory(wall, ClimberParams(profile=profile, start_s=1.0), times, seed=5)
    assert tr.reached_end[-1]
    assert_same_bits(tr.position, wall.point_at(tr.s))
    assert_same_bits(tr.velocity, tr.speed[:, None] * wall.tangent_at(tr.s))
