"""baseline-plus: entry paths, the jerk-limited reference, the layered formation, the registration."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString

from agents.baseline_plus import (
    feedforward_target,
    separation_push,
)
from agents.entry_paths import EntryParams, FreeSpace, carrot
from agents.jerk_limited import JerkLimitedReference, JerkLimits, admissible_jerk
from agents.set_points import (
    layer_sizes,
    plan_layers,
    plan_views,
    plan_with_layers,
    sector_core,
    sector_intersection,
    sector_polar,
    view_error,
)
from climb_env.geometry.generator import generate_wall
from climb_env.geometry.shs import SHS
from climb_env.geometry.wall import Wall, segments_intersect

from walls import ridge_wall


# ------------------------------------------------------------ entry paths
def _path_clearance(wall: Wall, path: np.ndarray) -> float:
    """The smallest distance from the path to the wall polyline (shapely's distance, not its buffer)."""
    return float(LineString(path).distance(LineString(wall.points)))


def _crosses_wall(wall: Wall, path: np.ndarray) -> bool:
    """Any path segment crossing any wall segment (the wall module's own intersection test)."""
    w = wall.points
    return any(segments_intersect(p, q, w[:-1], w[1:]).any() for p, q in zip(path[:-1], path[1:]))


def test_entry_path_goes_round_a_ridge_not_through_it() -> None:
    wall = ridge_wall()
    free = FreeSpace(wall, EntryParams(clearance=1.0))
    start, goal = np.array([-4.0, 3.0]), np.array([4.0, 3.0])
    assert _crosses_wall(wall, np.array([start, goal]))  # the chord runs through the ridge
    path = free.shortest_path(start, goal)
    np.testing.assert_allclose(path[0], start)
    np.testing.assert_allclose(path[-1], goal)
    assert not _crosses_wall(wall, path)
    assert _path_clearance(wall, path) >= 1.0 - 1e-2
    assert path[:, 1].max() > 10.0  # over the top of the ridge
    # The shortest free path is no shorter than the straight lines to and from the ridge's top.
    over_top = np.hypot(4.0, 7.0 + 1.0) * 2
    assert LineString(path).length >= over_top - 0.5


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), data=st.data())
def test_entry_paths_on_random_walls_keep_the_clearance(seed: int, data: st.DataObject) -> None:
    wall = generate_wall(seed, length=60.0)
    free = FreeSpace(wall, EntryParams(clearance=1.0))
    pts = wall.points
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    lo, hi = pts.min(axis=0) - [0.0, 0.0], pts.max(axis=0) + [0.0, 15.0]
    cand = rng.uniform(lo, hi, size=(400, 2))
    air = cand[free.contains_free(cand)]
    dist = np.array([LineString(pts).distance(LineString([p, p + 1e-9])) for p in air])
    air = air[dist > 1.5]  # starts as the env draws them: clear of the rock
    if len(air) < 2:
        return
    start, goal = air[0], air[-1]
    path = free.shortest_path(start, goal)
    assert not _crosses_wall(wall, path)
    assert _path_clearance(wall, path) >= 1.0 - 1e-2


def test_carrot_runs_ahead_along_the_path() -> None:
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    point, left = carrot(path, np.array([9.0, 0.5]), 3.0)
    np.testing.assert_allclose(point, [10.0, 2.0], atol=1e-9)
    assert left == pytest.approx(8.0)


# ------------------------------------------------------- smooth reference
@settings(max_examples=40, deadline=None)
@given(
    jumps=st.lists(st.tuples(st.floats(-25, 25), st.floats(-25, 25), st.floats(-5, 5), st.integers(1, 120)),
                   min_size=1, max_size=8),
    v0=st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10)),
    goal_speed=st.floats(0.0, 1.0),
)
def test_reference_stays_within_its_bounds_over_random_jumps(jumps, v0, goal_speed) -> None:
    lim = JerkLimits()
    dt = 0.04
    ref = JerkLimitedReference(lim, dt)
    ref.start(np.zeros((1, 3)), np.array([v0]))
    gv = np.array([goal_speed, 0.0, 0.0])
    tol = 1e-9
    for gx, gy, gz, steps in jumps:
        goal = np.array([[gx, gy, gz]])
        for _ in range(steps):
            p, v, a = ref.position.copy(), ref.velocity.copy(), ref.acceleration.copy()
            ref.step(goal, gv)
            goal = goal + gv * dt
            assert np.abs(ref.velocity).max() <= lim.max_velocity + tol
            assert np.abs(ref.acceleration).max() <= lim.max_acceleration + tol
            assert np.abs(ref.jerk).max() <= lim.max_jerk + tol
            # The state is the exact integral of the piecewise-constant jerk (no clipping of v or a).
            np.testing.assert_allclose(ref.acceleration, a + ref.jerk * dt, atol=1e-12)
            np.testing.assert_allclose(ref.velocity, v + a * dt + 0.5 * ref.jerk * dt**2, atol=1e-12)
            np.testing.assert_allclose(ref.position, p + v * dt + 0.5 * a * dt**2 + ref.jerk * dt**3 / 6, atol=1e-12)


def test_reference_reaches_a_moving_goal() -> None:
    ref = JerkLimitedReference(JerkLimits(), 0.04)
    ref.start(np.zeros((2, 3)), np.zeros((2, 3)))
    goal = np.array([[10.0, -3.0, 1.0], [-6.0, 8.0, -2.0]])
    gv = np.array([0.5, 0.0, 0.0])
    for _ in range(500):
        ref.step(goal, gv)
        goal = goal + gv * 0.04
    np.testing.assert_allclose(ref.position, goal, atol=1e-3)
    np.testing.assert_allclose(ref.velocity, np.tile(gv, (2, 1)), atol=1e-3)


@settings(max_examples=30, deadline=None)
@given(hurry=st.lists(st.booleans(), min_size=2, max_size=16), goal=st.tuples(st.floats(-30, 30), st.floats(-30, 30)))
def test_hurried_rows_keep_the_fast_bounds_and_fall_back_without_speeding_up(hurry, goal) -> None:
    slow, fast = JerkLimits(), JerkLimits(max_velocity=3.5, max_acceleration=4.0, max_jerk=12.0)
    dt, tol = 0.04, 1e-9
    ref = JerkLimitedReference(slow, dt, fast)
    ref.start(np.zeros((2, 2)), np.zeros((2, 2)))
    goals = np.array([goal, goal])
    calm = 0  # steps since row 0 last hurried
    for flag in hurry:  # row 0 follows the hurry pattern, 25 steps per entry; row 1 never hurries
        for _ in range(25):
            ref.step(goals, np.zeros(2), hurry=np.array([flag, False]))
            calm = 0 if flag else calm + 1
            assert np.abs(ref.velocity).max() <= fast.max_velocity + tol
            assert np.abs(ref.acceleration).max() <= fast.max_acceleration + tol
            assert np.abs(ref.jerk).max() <= fast.max_jerk + tol
            assert np.abs(ref.velocity[1]).max() <= slow.max_velocity + tol
            assert np.abs(ref.acceleration[1]).max() <= slow.max_acceleration + tol
            assert np.abs(ref.jerk[1]).max() <= slow.max_jerk + tol
            if calm >= 75:  # 3 s after its hurry, row 0 is back inside the slow box
                assert np.abs(ref.velocity[0]).max() <= slow.max_velocity * 1.002 + tol
                assert np.abs(ref.acceleration[0]).max() <= slow.max_acceleration + tol


def test_fast_bounds_narrower_than_the_slow_ones_are_refused() -> None:
    with pytest.raises(ValueError, match="max_acceleration"):
        JerkLimitedReference(JerkLimits(), 0.04, JerkLimits(max_velocity=4.0, max_acceleration=1.0))


def test_a_hurried_reference_arrives_sooner() -> None:
    slow, fast = JerkLimits(), JerkLimits(max_velocity=3.5, max_acceleration=4.0, max_jerk=12.0)
    ref = JerkLimitedReference(slow, 0.04, fast)
    ref.start(np.zeros((2, 2)), np.zeros((2, 2)))
    goal = np.array([[15.0, 0.0], [15.0, 0.0]])
    arrived = [None, None]
    for step in range(1000):
        ref.step(goal, np.zeros(2), hurry=np.array([True, False]))
        for row in (0, 1):
            if arrived[row] is None and np.hypot(*(ref.position[row] - goal[row])) < 0.5:
                arrived[row] = step
    assert arrived[0] is not None and arrived[1] is not None and arrived[0] < arrived[1]


def test_admissible_jerk_brakes_at_the_velocity_limit() -> None:
    lim = JerkLimits()
    # At full speed with full acceleration outwards, any admissible jerk must be braking.
    j = admissible_jerk(np.array([lim.max_velocity]), np.array([0.5]), np.array([lim.max_jerk]), 0.04, lim)
    assert j[0] < 0


def test_feedforward_target_gives_the_pd_loop_the_reference_velocity() -> None:
    rng = np.random.default_rng(3)
    k1, k2 = np.array([9.0, 9.0, 16.0]), np.array([6.0, 6.0, 8.0])
    p_r, v_r, a_r, v_c, p, v = rng.normal(size=(6, 4, 3))
    target = feedforward_target(p_r, v_r, a_r, v_c, k1, k2)
    env_acc = k1 * (target - p) + k2 * (v_c - v)  # the waypoint level: climber velocity fed forward
    np.testing.assert_allclose(env_acc, k1 * (p_r - p) + k2 * (v_r - v) + a_r, atol=1e-12)


# ------------------------------------------------------------- formation
def _sector(alpha: float, radius: float) -> SHS:
    """An SHS at the origin whose a0 edge points along +x."""
    a_end = radius * np.array([np.cos(-alpha), np.sin(-alpha)])
    return SHS(climber=np.zeros(2), radius=radius, alpha=alpha, a0=np.array([radius, 0.0]), a_end=a_end,
               v_r=np.array([radius, 0.0]), v_l=a_end, empty=False)


@settings(max_examples=80, deadline=None)
@given(alpha=st.floats(0.05, 2 * np.pi - 0.05), n=st.integers(2, 7), radius=st.floats(15.0, 25.0),
       buffer=st.floats(0.0, 1.5))
def test_layered_formation_keeps_da_and_dc_in_3d(alpha: float, n: int, radius: float, buffer: float) -> None:
    dc, da = 5.0, 3.0
    plan = plan_layers(_sector(alpha, radius), n, dc, da, 0.5 * da, buffer)
    xyz = np.c_[plan.positions, plan.altitudes]
    gaps = np.linalg.norm(xyz[:, None] - xyz[None], axis=-1)[np.triu_indices(n, 1)]
    assert gaps.min() >= plan.spacing - 1e-9
    # the gap drops below da + b only when a waiting column of the widest layer cannot hold it
    deepest = -(-n // 3) - 1
    column_fits = dc + buffer + deepest * (da + buffer) <= radius - buffer + 1e-9
    assert plan.spacing == da + buffer or (not plan.feasible and not column_fits)
    if dc + buffer + deepest * da <= radius - buffer:
        assert plan.spacing >= da - 1e-9
    assert plan.distances.min() >= dc + buffer - 1e-9
    assert plan.distances.max() <= radius - buffer + 1e-9
    ang, _ = sector_polar(_sector(alpha, radius), plan.positions)
    assert ((ang > 0) & (ang < alpha)).all()
    assert np.abs(plan.altitudes).max() <= da + buffer + 1e-9
    assert sorted(np.unique(plan.altitudes, return_counts=True)[1].tolist(), reverse=True) == \
        sorted([k for k in layer_sizes(n, plan.layers) if k > 0], reverse=True)


def test_a_column_too_short_for_da_plus_b_spreads_evenly_and_says_so() -> None:
    # 7 agents, 3 layers of 3/2/2; bisector from dc + b = 6.5 to l - b = 13.5: 7 m for two gaps of 4.5
    plan = plan_layers(_sector(0.5, 15.0), 7, 5.0, 3.0, 1.5, 1.5)
    assert not plan.feasible and plan.spacing == pytest.approx(3.5)
    ground = np.sort(plan.distances[plan.altitudes == 0.0])
    np.testing.assert_allclose(ground, [6.5, 10.0, 13.5])


def test_small_sector_keeps_da_in_3d_where_the_paper_clip_loses_it() -> None:
    from agents.formation import formation_positions, plan_formation

    shs = _sector(0.4, 20.0)
    paper = plan_formation(shs, 5, 5.0, 3.0)
    assert not paper.feasible  # the paper's formation needs more than l
    clipped, _ = formation_positions(shs, np.minimum(paper.distances, shs.radius))  # the baseline's clip
    gaps = np.linalg.norm(clipped[:, None] - clipped[None], axis=-1)[np.triu_indices(5, 1)]
    assert gaps.min() < 3.0
    plan = plan_layers(shs, 5, 5.0, 3.0, 1.5, 1.0)
    assert plan.layers == 3
    xyz = np.c_[plan.positions, plan.altitudes]
    gaps = np.linalg.norm(xyz[:, None] - xyz[None], axis=-1)[np.triu_indices(5, 1)]
    assert gaps.min() >= 4.0 - 1e-9


def _sector_at(start: float, alpha: float, radius: float = 20.0) -> SHS:
    """An SHS at the origin whose a0 edge is `start` rad clockwise from +x."""
    base = _sector(alpha, radius)
    a0 = radius * np.array([np.cos(-start), np.sin(-start)])
    a_end = radius * np.array([np.cos(-start - alpha), np.sin(-start - alpha)])
    return SHS(climber=base.climber, radius=radius, alpha=alpha, a0=a0, a_end=a_end, v_r=a0, v_l=a_end, empty=False)


def _cw_angle(points: np.ndarray, start: float) -> np.ndarray:
    """Clockwise angle in [0, 2 pi) of points about the origin from the ray at `start` (independent of sector_polar)."""
    return np.mod(-np.arctan2(points[:, 1], points[:, 0]) - start, 2 * np.pi)


@settings(max_examples=60, deadline=None)
@given(s1=st.floats(0, 2 * np.pi), a1=st.floats(0.1, 2 * np.pi - 0.1), s2=st.floats(0, 2 * np.pi),
       a2=st.floats(0.1, 2 * np.pi - 0.1))
def test_sector_intersection_lies_in_both_sectors(s1: float, a1: float, s2: float, a2: float) -> None:
    now, ahead = _sector_at(s1, a1), _sector_at(s2, a2)
    both = sector_intersection(now, ahead)
    # an independent measure of the overlap: now's directions, sampled, that ahead also holds
    ray = s1 + np.linspace(1e-6, a1 - 1e-6, 2001)
    samples = 10.0 * np.stack([np.cos(-ray), np.sin(-ray)], axis=1)
    shared = (_cw_angle(samples, s2) < a2 - 1e-6).mean() * a1
    if both is now:  # no shared arc
        assert shared < 1e-2
        return
    assert 0 < both.alpha <= min(a1, a2) + 1e-9
    # two arcs meet in at most two arcs: the widest, kept, is at least half of the overlap
    assert both.alpha >= 0.5 * shared - 1e-2
    ang0 = _cw_angle(both.a0[None], 0.0)[0]
    inner = ang0 + 0.5 * both.alpha + np.linspace(-0.499, 0.499, 41) * both.alpha
    pts = 10.0 * np.stack([np.cos(-inner), np.sin(-inner)], axis=1)
    assert (_cw_angle(pts, s1) <= a1 + 1e-9).all()
    assert (_cw_angle(pts, s2) <= a2 + 1e-9).all()


def test_sector_intersection_of_a_sector_with_itself_is_the_sector() -> None:
    now = _sector_at(0.7, 2.0)
    both = sector_intersection(now, now)
    assert both.alpha == pytest.approx(2.0)
    np.testing.assert_allclose(both.a0, now.a0, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(2, 6))
def test_view_error_is_the_metrics_triangulation_error_without_its_scale(seed: int, k: int) -> None:
    from evaluation.metrics import triangulation_error

    rng = np.random.default_rng(seed)
    cams = rng.uniform(-15, 15, size=(k, 3))
    target = rng.uniform(-2, 2, size=3)
    ref = triangulation_error(cams[None], target[None], np.ones((1, k), dtype=bool), 800.0, 2.0)[0]
    ours = view_error(cams, target)
    if np.isfinite(ref):
        assert ours * 2.0 / 800.0 == pytest.approx(ref, rel=1e-6)


def test_views_from_two_heights_pin_the_depth_a_flat_fan_leaves_loose() -> None:
    # three cameras in a narrow fan at the climber's height: depth is poorly seen; raising one helps
    cams = 8.0 * np.array([[np.cos(t), np.sin(t), 0.0] for t in (-0.1, 0.0, 0.1)])
    raised = cams.copy()
    raised[1, 2] = 4.0
    assert view_error(raised, np.zeros(3)) < view_error(cams, np.zeros(3))


@settings(max_examples=60, deadline=None)
@given(alpha=st.floats(0.1, 2 * np.pi - 0.1), n=st.integers(2, 7), buffer=st.floats(0.0, 1.5),
       keep=st.sampled_from([None, 1, 2, 3]))
def test_plan_views_takes_the_best_triangulating_plan_that_fits(alpha, n, buffer, keep) -> None:
    shs = _sector(alpha, 20.0)
    plans = [plan_with_layers(shs, n, 5.0, 3.0, 1.5, buffer, k) for k in (1, 2, 3)]
    usable = [p for p in plans if p.feasible] or plans

    def score(p):
        return view_error(np.c_[p.positions, p.altitudes], np.zeros(3))

    best = min(score(p) for p in usable)
    plan = plan_views(shs, n, 5.0, 3.0, 1.5, buffer, keep=keep, keep_within=0.1)
    assert plan.feasible == usable[0].feasible
    assert plan.layers in [p.layers for p in usable]
    assert score(plan) <= 1.1 * best + 1e-12
    if keep is None or keep not in [p.layers for p in usable]:
        assert score(plan) == pytest.approx(best)
    xyz = np.c_[plan.positions, plan.altitudes]
    gaps = np.linalg.norm(xyz[:, None] - xyz[None], axis=-1)[np.triu_indices(n, 1)]
    assert gaps.min() >= plan.spacing - 1e-9
    assert plan.distances.min() >= 5.0 + buffer - 1e-9


def test_sector_core_keeps_the_edge_margin() -> None:
    shs = _sector(1.0, 20.0)
    pts = np.array([[10.0, 0.1], [3.0, -0.5], [30.0, -30.0]])
    out = sector_core(shs, pts, 2.0, 6.0, 19.0)
    ang, rad = sector_polar(shs, out)
    assert (rad >= 6.0 - 1e-9).all() and (rad <= 19.0 + 1e-9).all()
    assert (rad * np.sin(np.minimum(ang, 1.0 - ang)) >= 2.0 - 1e-9).all()


def test_separation_push_parts_close_references_only() -> None:
    here = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [20.0, 0.0, 0.0]])
    push = separation_push(here, 5.0, 3.0)
    assert push[0, 0] < 0 < push[1, 0]  # the close pair moves apart
    np.testing.assert_allclose(push[2], 0.0)  # the far one is untouched


# ---------------------------------------------------------- registration
def test_bad_policy_option_is_named() -> None:
    """Through the registry, as `--policy-option` reaches it: an unknown key or a nested setting (not an
    option) is refused naming it; a bad value is refused by PlusParams, naming the field."""
    from climb_env.config.schema import load_config
    from evaluation.registry import make_policy

    cfg = load_config("configs/paper.yaml")
    for key in ("nonsense", "limits"):
        with pytest.raises(ValueError, match=key):
            make_policy("baseline-plus", cfg, {key: 1})
    with pytest.raises(ValueError, match="PlusParams.smooth"):
        make_policy("baseline-plus", cfg, {"smooth": "sometimes"})
    with pytest.raises(ValueError, match="PlusParams.horizon"):
        make_policy("baseline-plus", cfg, {"horizon": -1.0})
    assert make_policy("baseline-plus", cfg, {"entry": False, "horizon": 0.0}).name == "BaselinePlus"


def test_climb_eval_runs_baseline_plus_end_to_end(tmp_path, capsys) -> None:
    from evaluation.cli import main

    args = ["--policy", "baseline-plus", "--config", "configs/rugged.yaml", "--episodes", "1", "--seed", "100000",
            "--out", str(tmp_path), "--no-progress", "--set", "episode_seconds=3.0"]
    assert main(args + ["--policy-option", "layers=off"]) == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["policy"] == "baseline-plus" and doc["episodes_done"] == 1
    assert doc["episodes"][0]["steps"] == 75
    assert doc["metrics"]["tracking_rmse"] is not None
    assert main(args + ["--policy-option", "bogus=1"]) == 2
    assert "bogus" in capsys.readouterr().err


def test_entry_on_the_env_never_plans_through_rock() -> None:
    import climb_env
    from agents.baseline_plus import BaselinePlus

    env = climb_env.parallel_env("configs/rugged.yaml")
    obs, _ = env.reset(seed=100000)
    policy = BaselinePlus(env)
    free = policy.free_space()
    wall = env.known_map().wall
    for _ in range(50):
        obs, *_ = env.step(policy.act(obs))
        for path in policy.paths:
            if path is not None:
                assert not _crosses_wall(wall, path)
        assert policy.shs is not None
        shs, sector = policy.shs, policy.planning_sector
        if not shs.empty:  # the planning sector (the SHS now and ahead) is a part of the SHS now
            ang, _ = sector_polar(shs, np.array([sector.a0, sector.a_end]))
            assert ang[0] >= -1e-9 and ang[1] <= shs.alpha + 1e-9 and sector.alpha <= shs.alpha + 1e-9
    assert free is policy.free_space()  # built once per wall


def test_the_climber_one_step_ahead_is_the_trajectorys_next_point() -> None:
    """`_climber_next` predicts, from the climber now and the wall, where the simulator's trajectory
    (climb_env/geometry/climber.py) puts the climber one control period later and its velocity there,
    through the wall's vertices (paper.yaml: constant speed); the constant-velocity guess c + v dt
    misses the turns (what the feed-forward compensation used before)."""
    import climb_env
    from agents.baseline_plus import BaselinePlus

    env = climb_env.parallel_env("configs/paper.yaml")
    env.reset(seed=3)
    policy = BaselinePlus(env)
    core = env.core
    xy, vel = core.climber_xy[0], core.climber_velocity[0]
    turns = 0
    for t in range(0, 1200):
        c_next, v_next = policy._climber_next(xy[t], vel[t])
        np.testing.assert_allclose(c_next, xy[t + 1], atol=1e-9)
        np.testing.assert_allclose(v_next, vel[t + 1], atol=1e-9)
        turns += not np.allclose(vel[t], vel[t + 1], atol=1e-9)
    assert turns > 10  # the test crossed wall vertices, where v(t + 1) != v(t)


@settings(max_examples=200, deadline=None)
@given(here=st.tuples(st.floats(-25, 25), st.floats(-25, 25)), wanted=st.tuples(st.floats(-60, 60), st.floats(-60, 60)))
def test_within_range_keeps_the_chord_from_the_uav(here, wanted) -> None:
    """The waypoint offset sent is inside the box; from a UAV inside the box it lies on the chord to the
    wanted offset (the wanted offset itself when that is inside); a UAV outside is held at the box's
    nearest point."""
    from agents.baseline_plus import within_range

    reach = 20.0
    h, w = np.array([here]), np.array([wanted])
    got = within_range(h, w, reach)[0]
    assert np.abs(got).max() <= reach + 1e-9
    if np.abs(h).max() > reach:
        np.testing.assert_allclose(got, np.clip(h[0], -reach, reach), atol=1e-9)
    elif np.abs(w).max() <= reach:
        np.testing.assert_allclose(got, w[0], atol=1e-9)
    else:
        d, g = w[0] - h[0], got - h[0]
        assert abs(d[0] * g[1] - d[1] * g[0]) <= 1e-7 * max(1.0, np.hypot(*d) ** 2)  # on the chord's line
        assert -1e-9 <= g @ d <= d @ d + 1e-9  # between the UAV and the wanted offset
        assert np.abs(got).max() == pytest.approx(reach)  # as far along it as the box allows


def test_next_vertex_is_the_end_of_the_edge_the_position_is_on() -> None:
    from agents.entry_paths import next_vertex

    path = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [8.0, 3.0]])
    np.testing.assert_array_equal(next_vertex(path, np.array([1.0, 0.2])), [4.0, 0.0])
    np.testing.assert_array_equal(next_vertex(path, np.array([4.0, 0.0])), [4.0, 3.0])  # at a vertex: the next one
    np.testing.assert_array_equal(next_vertex(path, np.array([4.1, 2.0])), [4.0, 3.0])
    np.testing.assert_array_equal(next_vertex(path, np.array([9.0, 3.0])), [8.0, 3.0])  # past the end: the end


def test_entry_behind_rock_without_the_filter_keeps_clear() -> None:
    """rugged seed 8, filter off: the fourth UAV (index 3) starts 2.2 m from the rock and enters along a path that bends
    round it; with the carrot past the bend (the chord cutting it) and the climber's velocity fed
    with it, the reference met the rock 1.5 s in. Now every UAV keeps more than the contact distance
    over the first 4 s (the path keeps 1 m)."""
    import climb_env
    from agents.baseline_plus import BaselinePlus
    from climb_env.geometry.queries import signed_distance

    env = climb_env.parallel_env("configs/rugged.yaml", safety__filter=False)
    obs, _ = env.reset(seed=8)
    policy = BaselinePlus(env)
    touch = env.config.safety.uav_radius + env.config.safety.contact_margin
    core = env.core
    for _ in range(100):
        obs, *_ = env.step(policy.act(obs))
        assert env.agents, "the episode ended: a contact"
        clearance = signed_distance(core.bank, np.zeros(core.n_agents, dtype=np.intp), core.state[:, :2], 100.0)
        assert clearance.min() > touch + 0.2
