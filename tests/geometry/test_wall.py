"""The wall generator, resampling, CSV loading and the rock polygon (SPEC §1-2)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path as MplPath

from climb_env.geometry.wall import Wall, load_csv_points, resample_polyline, segments_intersect
from climb_env.geometry.generator import WallParams, generate_wall

FEATURE_COUNTS = ("n_ridges", "n_dihedrals", "n_chimneys", "n_offwidths", "n_overhangs")
NONE = {name: 0 for name in FEATURE_COUNTS}
EXAMPLE_CSV = "configs/walls/example_profile.csv"


def only(kind: str, n: int = 1, **kw: object) -> dict[str, object]:
    return {**NONE, kind: n, **kw}


def turns(points: np.ndarray) -> np.ndarray:
    """Signed turning angle at each interior vertex: > 0 left (concave, air side), < 0 right (convex)."""
    v = np.diff(points, axis=0)
    return np.arctan2(v[:-1, 0] * v[1:, 1] - v[:-1, 1] * v[1:, 0], np.einsum("ij,ij->i", v[:-1], v[1:]))


def brute_force_simple(points: np.ndarray) -> bool:
    """Independent check with shapely (a LineString is simple iff it does not cross itself)."""
    from shapely.geometry import LineString

    return LineString(points).is_simple


def signed_area(poly: np.ndarray) -> float:
    x, y = poly.T
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


# ------------------------------------------------------------ generator
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    counts=st.tuples(*[st.integers(0, 4)] * 5),
    roughness=st.floats(0.0, 0.18),
    e=st.sampled_from([0.1, 0.05]),
)
def test_generated_walls_are_continuous_and_simple(seed, counts, roughness, e):
    p = dict(zip(FEATURE_COUNTS, counts), roughness=roughness, e=e)
    w = generate_wall(seed, **p)
    assert w.max_segment_length <= e
    assert brute_force_simple(w.points)
    assert w.points[0, 0] == 0.0 and w.points[-1, 0] == pytest.approx(120.0)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), roughness=st.floats(0.0, 0.18))
def test_ends_are_plain_wall(seed, roughness):
    p = WallParams(roughness=roughness)
    w = generate_wall(seed, p)
    x, y = w.points.T
    start = x < p.end_margin
    end = x > p.length - p.end_margin
    assert np.abs(y[start] - y[0]).max() <= 2 * roughness + 1e-12
    assert np.ptp(y[end]) <= 2 * roughness + 1e-12
    # Feature-free: no corner sharper than the roughness can make at this scale.
    assert np.abs(turns(w.points[start])).max() < np.radians(20)


def test_same_seed_same_wall_and_different_seed_different_wall():
    a, b, c = generate_wall(5), generate_wall(5), generate_wall(6)
    np.testing.assert_array_equal(a.points, b.points)
    assert a.points.shape != c.points.shape or not np.array_equal(a.points, c.points)


def test_roughness_has_the_requested_amplitude_on_a_plain_wall():
    w = generate_wall(3, **NONE, roughness=0.1)
    assert 0.09 <= np.abs(w.points[:, 1]).max() <= 0.1 + 1e-12
    flat = generate_wall(3, **NONE, roughness=0.0)
    np.testing.assert_array_equal(flat.points[:, 1], 0.0)


def test_without_overhangs_x_never_goes_back():
    w = generate_wall(11, n_overhangs=0, roughness=0.0)
    assert np.diff(w.points[:, 0]).min() > -1e-9


@pytest.mark.parametrize("seed", range(5))
def test_an_overhang_folds_the_wall_back_in_x(seed):
    p = only("n_overhangs", roughness=0.0, overhang_depth=(0.5, 2.0))
    x = generate_wall(seed, **p).points[:, 0]
    back = np.maximum.accumulate(x) - x  # how far the wall has come back in x
    assert 0.5 - 1e-9 <= back.max() <= 2.0 + 1e-9


@pytest.mark.parametrize("seed", range(5))
def test_a_chimney_is_a_deep_narrow_slot(seed):
    w = generate_wall(seed, **only("n_chimneys", roughness=0.0))
    x, y = w.points.T
    assert -5.0 - 1e-9 <= y.min() <= -2.0 + 1e-9  # chimney_depth (2, 5)
    # One metre down, a horizontal line crosses exactly the slot's two walls.
    crossing = np.flatnonzero(np.diff(np.sign(y + 1.0)) != 0)
    assert crossing.size == 2
    width = np.ptp(x[crossing])
    assert 0.8 * 0.8 - 0.1 <= width <= 1.5 + 0.1


@pytest.mark.parametrize("seed", range(5))
def test_an_offwidth_is_a_wider_tapering_slot(seed):
    w = generate_wall(seed, **only("n_offwidths", roughness=0.0))
    x, y = w.points.T
    assert -3.0 - 1e-9 <= y.min() <= -1.0 + 1e-9
    mouth = np.flatnonzero(np.diff(np.sign(y + 0.01)) != 0)
    assert mouth.size == 2 and 1.5 * 0.9 <= np.ptp(x[mouth]) <= 3.0 + 0.1
    bottom = x[y < y.min() + 1e-9]
    assert np.ptp(bottom) < 0.615 * np.ptp(x[mouth])  # taper (0.25, 0.6)


@pytest.mark.parametrize("seed", range(5))
def test_a_ridge_is_a_convex_turn_and_a_dihedral_a_concave_one(seed):
    ridge = turns(generate_wall(seed, **only("n_ridges", roughness=0.0)).points)
    # An apex of rock angle in (60, 130) degrees turns right by 180 minus it.
    assert np.radians(50) - 1e-9 <= -ridge.min() <= np.radians(120) + 1e-9
    assert ridge.max() <= 0.5 * -ridge.min() + 1e-9  # each foot turns back half as much
    corner = turns(generate_wall(seed, **only("n_dihedrals", roughness=0.0)).points)
    # An inside corner of air angle in (90, 150) degrees turns left by 180 minus it.
    assert np.radians(30) - 1e-9 <= corner.max() <= np.radians(90) + 1e-9
    plain = turns(generate_wall(seed, **NONE, roughness=0.0).points)
    assert np.abs(plain).max() < 1e-9


def test_dihedrals_step_both_up_and_down():
    # Steps are drawn up or down (biased back towards level 0), so a wall of
    # many dihedrals goes both above and below its starting level.
    ys = [generate_wall(seed, **only("n_dihedrals", 8, roughness=0.0)).points[:, 1] for seed in range(4)]
    assert min(y.min() for y in ys) < -0.5 and max(y.max() for y in ys) > 0.5


@pytest.mark.parametrize("seed", range(3))
def test_air_lies_to_the_left(seed):
    w = generate_wall(seed)
    n = np.stack([-w.segment_vectors[:, 1], w.segment_vectors[:, 0]], axis=1) / w.segment_lengths[:, None]
    assert np.average(n[:, 1], weights=w.segment_lengths) > 0.5
    rock = w.rock_polygon(depth=5.0)
    assert signed_area(rock) < 0  # clockwise: the rock to the right of the wall
    from shapely.geometry import Polygon

    assert Polygon(rock).is_valid and len(rock) == len(w) + 2
    mid = w.points[:-1] + 0.5 * w.segment_vectors
    path = MplPath(rock)
    assert not path.contains_points(mid + 1e-4 * n).any()  # air on the ccw-normal side
    assert path.contains_points(mid - 1e-4 * n).all()  # rock on the other
    assert rock[:, 1].min() == pytest.approx(w.points[:, 1].min() - 5.0)


def test_rock_polygon_rejects_bad_input():
    w = Wall([[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(ValueError, match="depth"):
        w.rock_polygon(depth=0.0)
    with pytest.raises(ValueError, match=r"\+x"):
        Wall([[1.0, 0.0], [0.0, 0.0]]).rock_polygon()
    hook = Wall([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [2.0, 2.0]])  # ends above its own start
    with pytest.raises(ValueError, match="cannot be closed"):
        hook.rock_polygon()


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"length": -1.0}, "length"),
        ({"e": 0.2}, "^e must"),
        ({"n_chimneys": -1}, "n_chimneys"),
        ({"n_ridges": 1.5}, "n_ridges"),
        ({"chimney_width": (1.5, 0.8)}, "chimney_width"),
        ({"ridge_angle_deg": (10.0, 90.0)}, "ridge_angle_deg"),
        ({"overhang_depth": "big"}, "overhang_depth"),
        ({"roughness": 0.5}, "roughness"),
        ({"roughness_hurst": 0.0}, "roughness_hurst"),
        ({"end_margin": 70.0}, "end_margin"),
        ({"n_chimneys": 200}, "length"),
        ({"wobble": 1.0}, "wobble"),
    ],
)
def test_bad_parameters_name_the_field(kw, name):
    with pytest.raises(ValueError, match=name):
        generate_wall(0, **kw)


def test_yaml_style_lists_become_tuples():
    assert WallParams(chimney_width=[0.9, 1.2]).chimney_width == (0.9, 1.2)


# ------------------------------------------------------------ resampling
@settings(max_examples=30, deadline=None)
@given(
    pts=st.lists(st.tuples(st.floats(-10, 10), st.floats(-10, 10)), min_size=2, max_size=8),
    e=st.floats(0.05, 2.0),
)
def test_resample_keeps_vertices_and_shape(pts, e):
    p = np.array(pts)
    out = resample_polyline(p, e)
    seg = np.hypot(*np.diff(out, axis=0).T)
    assert (seg <= e).all()
    kept = np.r_[True, np.any(np.diff(p, axis=0) != 0, axis=1)]
    for v in p[kept]:
        assert np.hypot(*(out - v).T).min() == 0.0
    # Same curve: the same total length, and every new point on an old segment.
    assert seg.sum() == pytest.approx(np.hypot(*np.diff(p, axis=0).T).sum(), rel=1e-12, abs=1e-12)


def test_resample_rejects_bad_e():
    with pytest.raises(ValueError, match="e must"):
        resample_polyline(np.zeros((2, 2)) + [[0, 0], [1, 0]], 0.0)


# ------------------------------------------------------------ arc length
@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 1000), frac=st.floats(0.0, 1.0))
def test_point_at_inverts_arc_length_of(seed, frac):
    w = generate_wall(seed % 50)
    p = w.point_at(frac * w.length)
    q = w.point_at(w.arc_length_of(p))
    assert np.hypot(*(q - p)) < 1e-9


# ------------------------------------------------------------ CSV files
def write(tmp_path, text: str):
    f = tmp_path / "wall.csv"
    f.write_text(text)
    return f


def test_csv_round_trip(tmp_path):
    w = generate_wall(2, length=30.0, end_margin=3.0, n_ridges=1, n_chimneys=1, n_offwidths=0, n_dihedrals=1, n_overhangs=1)
    lines = ["# a comment", "x_m, y_m"] + [f"{float(x)!r},{float(y)!r}  # v" for x, y in w.points]
    back = Wall.from_csv(write(tmp_path, "\n".join(lines) + "\n"))
    np.testing.assert_array_equal(back.points, w.points)


def test_csv_example_profile_loads():
    w = Wall.from_csv(EXAMPLE_CSV)
    assert len(w) > 100 and w.max_segment_length <= 0.1
    assert w.rock_polygon().shape == (len(w) + 2, 2)


def test_csv_resample_fills_gaps(tmp_path):
    f = write(tmp_path, "0,0\n1,0\n1,-1\n2,-1\n")
    w = Wall.from_csv(f, max_spacing=0.1, resample=True)
    assert w.max_segment_length <= 0.1 and w.length == pytest.approx(3.0)
    np.testing.assert_array_equal(load_csv_points(f), [[0, 0], [1, 0], [1, -1], [2, -1]])


@pytest.mark.parametrize(
    "text, line, what",
    [
        ("x,y\n0,0\n0.1,zz\n", 3, "expected 'x,y'"),
        ("0,0\n0.05,0\nx,y\n", 3, "expected 'x,y'"),  # a header only before the data
        ("0,0\n0.05,0,1\n", 2, "expected 'x,y'"),
        ("1.0,abc\n0,0\n0.1,0\n", 1, "expected 'x,y'"),  # half a number is no header
        ("# c\n0,0\n\nnan,0\n", 4, "NaN or inf"),
        ("0,0\ninf,0\n", 2, "NaN or inf"),
        ("0,0\n0.05,0\n0.05,0\n", 3, "repeats the point of line 2"),
        ("0,0\n0.05,0\n# gap next\n0.5,0\n", 4, "gap of 0.45"),
    ],
)
def test_csv_errors_name_file_and_line(tmp_path, text, line, what):
    f = write(tmp_path, text)
    with pytest.raises(ValueError, match=rf"wall\.csv:{line}: .*{what}"):
        Wall.from_csv(f)


def test_csv_too_few_points(tmp_path):
    with pytest.raises(ValueError, match=r"wall\.csv: a wall needs at least 2 points, found 1"):
        Wall.from_csv(write(tmp_path, "x,y\n0,0\n"))


def test_csv_self_intersection_names_both_segments(tmp_path):
    # Lines 2-5 hold the points; segment (line 2 -> 3) crosses segment (line 4 -> 5).
    f = write(tmp_path, "x,y\n0,0\n0.08,0\n0.04,0.05\n0.04,-0.05\n")
    with pytest.raises(ValueError, match=r"wall\.csv: self-intersection: .*lines 2-3 .*lines 4-5"):
        Wall.from_csv(f)
    with pytest.raises(ValueError, match="lines 2-3"):
        Wall.from_csv(f, resample=True)


def test_csv_unreadable_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read wall file"):
        Wall.from_csv(tmp_path / "missing.csv")


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(3, 40),
    scale=st.floats(0.5, 20.0),
    snap=st.booleans(),
)
def test_simplicity_checks_match_a_brute_force_pair_scan(seed, n, scale, snap):
    # The grid scan (is_simple) and the pair it names must agree with testing every
    # non-adjacent pair, including collinear and touching ones (snapped to a grid).
    pts = np.random.default_rng(seed).uniform(0.0, scale, size=(n, 2))
    if snap:
        pts = np.round(pts)
    keep = np.r_[True, np.any(np.diff(pts, axis=0) != 0, axis=1)]
    pts = pts[keep]
    if len(pts) < 2:
        return
    wall = Wall(pts, check_simple=False)
    i, j = np.triu_indices(len(pts) - 1, k=2)
    hits = segments_intersect(pts[i], pts[i + 1], pts[j], pts[j + 1])
    assert wall.is_simple() == (not hits.any())
    first = wall.find_self_intersection()
    if hits.any():
        assert first == min(zip(i[hits].tolist(), j[hits].tolist()))
    else:
        assert first is None


def test_a_feature_draw_too_wide_for_the_wall_is_drawn_again(monkeypatch):
    from climb_env.config.schema import load_config
    from climb_env.geometry import generator

    config = load_config("rugged")
    rugged = config.wall  # its random feature widths overflow 160 m now and then
    # the wall seeds of episodes 200000-200039, drawn as ClimbCore draws them (two overflowed)
    seeds = [config.wall_seed_offset + int(np.random.default_rng(e).integers(2**31 - 1))
             for e in range(200_000, 200_040)]
    walls = {s: generate_wall(s, rugged) for s in seeds}
    monkeypatch.setattr(generator, "FEATURE_DRAWS", 1)
    redrawn = []
    for s in seeds:
        try:
            first = generate_wall(s, rugged)
        except ValueError as err:
            assert "length=160.0" in str(err)
            redrawn.append(s)
            continue
        np.testing.assert_array_equal(first.points, walls[s].points)  # a first draw that fits is kept
    assert redrawn, "no seed of the range needed a second draw: the test no longer exercises it"
    for s in redrawn:
        w = walls[s]
        assert w.points[0, 0] == 0.0 and w.points[-1, 0] == pytest.approx(rugged.length)
        assert brute_force_simple(w.points)


def test_a_wall_too_short_for_any_draw_of_its_features_names_the_length():
    with pytest.raises(ValueError, match=r"length=30.0 is too short .* 64 draws"):
        generate_wall(0, length=30.0, n_chimneys=4)
