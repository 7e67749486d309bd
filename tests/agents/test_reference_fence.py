"""The braking envelope of baseline-plus's references: its speed law, its projection, and references
driven at rock and at each other (agents/reference_fence.py)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize
from shapely.geometry import LineString, Point

from agents.jerk_limited import JerkLimitedReference, JerkLimits
from agents.reference_fence import (
    FenceParams,
    ROCK_REACH,
    SECTORS,
    braking,
    nearest_rock_by_sector,
    pair_constraints,
    project_into,
    rock_constraints,
    stopping_speed,
)
from climb_env.geometry.generator import WallParams, generate_wall
from climb_env.geometry.wall import Wall, resample_polyline

from walls import ridge_wall

SLOW = JerkLimits(max_acceleration=1.5, max_jerk=3.0, kp=0.5)  # baseline-plus's own bounds
FAST = JerkLimits(max_velocity=3.5, max_acceleration=4.0, max_jerk=12.0, kp=1.0)
DT = 0.04
ROCK_CONTACT = 0.5  # uav_radius + contact_margin of the default safety config
PAIR_CONTACT = 0.6  # two airframe radii


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 30.0), st.floats(0.1, 2.0), st.floats(0.2, 5.0), st.floats(0.05, 2.0))
def test_stopping_speed_solves_its_braking_equation(gap: float, standoff: float, decel: float, lag: float) -> None:
    s = float(stopping_speed(np.array(gap), standoff, decel, lag))
    room = max(gap - standoff, 0.0)
    assert s >= 0.0
    assert np.isclose(s * lag + s * s / (2 * decel), room, atol=1e-9)
    assert float(stopping_speed(np.array(gap + 0.5), standoff, decel, lag)) >= s  # more room, more speed


def _unit(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    n = rng.normal(size=shape)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 8))
def test_projection_meets_every_half_space_and_never_speeds_up(seed: int, m: int) -> None:
    rng = np.random.default_rng(seed)
    normals, caps = _unit(rng, (6, m, 3)), rng.uniform(0.0, 2.0, (6, m))
    v = rng.normal(scale=3.0, size=(6, 3))
    out = project_into(v, normals, caps)
    assert ((out[:, None, :] * normals).sum(axis=2) <= caps + 1e-9).all()
    assert (np.linalg.norm(out, axis=1) <= np.linalg.norm(v, axis=1) + 1e-9).all()  # 0 is in every half-space
    # Never closer to v than the exact projection (scipy's SLSQP on the QP), and near it.
    for i in range(6):
        best = minimize(lambda u: ((u - v[i]) ** 2).sum(), np.zeros(3), jac=lambda u: 2 * (u - v[i]),
                        constraints=[{"type": "ineq", "fun": lambda u: caps[i] - normals[i] @ u,
                                      "jac": lambda u: -normals[i]}], method="SLSQP",
                        options={"ftol": 1e-12})
        exact = np.linalg.norm(best.x - v[i])
        assert np.linalg.norm(out[i] - v[i]) >= exact - 1e-4


def test_a_safe_velocity_passes_unchanged_and_one_half_space_is_an_exact_projection() -> None:
    normals = np.array([[[1.0, 0.0, 0.0]]])
    safe = np.array([[0.5, 2.0, -1.0]])
    assert np.array_equal(project_into(safe, normals, np.array([[0.5]])), safe)
    out = project_into(np.array([[3.0, 2.0, -1.0]]), normals, np.array([[0.5]]))
    assert np.allclose(out, [[0.5, 2.0, -1.0]])


def _sector_search_by_brute_force(wall: Wall, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`nearest_rock_by_sector` over every vertex of the wall, with no index."""
    rel = wall.points[None, :, :] - positions[:, None, :2]
    dist = np.hypot(rel[..., 0], rel[..., 1])
    sector = ((np.arctan2(rel[..., 1], rel[..., 0]) + np.pi) * (SECTORS / (2 * np.pi))).astype(np.intp) % SECTORS
    gaps, ids = np.full((len(positions), SECTORS), np.inf), np.full((len(positions), SECTORS), -1)
    for r in range(len(positions)):
        for m in range(SECTORS):
            near = np.flatnonzero((sector[r] == m) & (dist[r] <= ROCK_REACH))
            if near.size:
                best = near[np.argmin(dist[r, near])]  # argmin: the lowest id among equals
                gaps[r, m], ids[r, m] = dist[r, best], best
    return gaps, ids


WALLS = [ridge_wall(), generate_wall(3, WallParams())]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, len(WALLS) - 1), st.integers(0, 2**32 - 1))
def test_the_sector_search_on_the_walls_grid_finds_what_a_search_of_every_vertex_finds(which: int, seed: int) -> None:
    wall = WALLS[which]
    rng = np.random.default_rng(seed)
    lo, hi = wall.points.min(axis=0) - 10.0, wall.points.max(axis=0) + 10.0
    positions = np.c_[rng.uniform(lo, hi, (12, 2)), rng.uniform(-2.0, 2.0, 12)]
    positions[:4, :2] = wall.points[rng.integers(len(wall.points), size=4)] + rng.normal(scale=1.0, size=(4, 2))
    gaps, ids = nearest_rock_by_sector(wall, positions)
    want_gaps, want_ids = _sector_search_by_brute_force(wall, positions)
    np.testing.assert_array_equal(gaps, want_gaps)
    np.testing.assert_array_equal(ids, want_ids)


def _fenced_run(wall: Wall, start: np.ndarray, goal: np.ndarray, limits: JerkLimits, steps: int,
                fence: FenceParams = FenceParams()) -> np.ndarray:
    """(steps, 3) positions of one reference aimed at `goal` with the rock envelope."""
    ref = JerkLimitedReference(limits, DT)
    ref.start(start[None], np.zeros((1, 3)))
    hurry = np.zeros(1, dtype=bool)
    out = []
    for _ in range(steps):
        decel, lag = braking(limits, None, hurry)
        normals, caps = rock_constraints(wall, ref.position, fence.rock_standoff, decel, lag)
        ref.step(goal[None], np.zeros(3), aim=lambda v: project_into(v, normals, caps))
        out.append(ref.position[0].copy())
    return np.array(out)


@settings(max_examples=12, deadline=None)
@given(st.floats(2.0, 8.0), st.floats(1.5, 8.0), st.sampled_from([SLOW, FAST]))
def test_a_reference_aimed_through_a_ridge_stops_short_of_it(height: float, back: float, limits: JerkLimits) -> None:
    # Running along the face, parallel to it, at a ridge tip ahead: the nearest rock is the face
    # beside the reference until the last moment, so a fence on it alone lets it in.
    wall = ridge_wall()
    start = np.array([-1.0 - back - 6.0, height, 0.0])
    path = _fenced_run(wall, start, np.array([12.0, height, 0.0]), limits, 500)
    face = LineString(wall.points)
    clearance = min(face.distance(Point(p[:2])) for p in path)
    assert clearance >= FenceParams().rock_standoff - 0.25, clearance
    assert clearance > ROCK_CONTACT


@settings(max_examples=12, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(3.0, 15.0), st.sampled_from([SLOW, FAST]))
def test_a_reference_aimed_into_a_face_stops_at_the_standoff(slope: float, distance: float, limits: JerkLimits) -> None:
    wall = Wall(resample_polyline(np.array([[-40.0, -40.0 * slope], [40.0, 40.0 * slope]]), 0.1))
    start = np.array([0.0, distance, 0.0])
    path = _fenced_run(wall, start, np.array([0.0, -10.0, 0.0]), limits, 500)
    face = LineString(wall.points)
    clearances = np.array([face.distance(Point(p[:2])) for p in path])
    assert clearances.min() >= FenceParams().rock_standoff - 0.25, clearances.min()
    assert clearances[-1] < FenceParams().rock_standoff + 0.5  # it does come close: the fence is not a wall far out


@settings(max_examples=12, deadline=None)
@given(st.floats(1.5, 12.0), st.floats(-3.0, 3.0), st.sampled_from([SLOW, FAST]))
def test_two_references_driven_at_each_other_keep_apart(gap: float, dz: float, limits: JerkLimits) -> None:
    ref = JerkLimitedReference(limits, DT)
    start = np.array([[0.0, 0.0, 0.0], [gap, 0.0, dz]])
    ref.start(start, np.zeros((2, 3)))
    hurry = np.zeros(2, dtype=bool)
    closest = np.inf
    for _ in range(400):
        decel, lag = braking(limits, None, hurry)
        normals, caps = pair_constraints(ref.position, ref.velocity, FenceParams().pair_standoff, decel, lag)
        goal = ref.position[::-1].copy()  # each at the other
        ref.step(goal, np.zeros(3), aim=lambda v: project_into(v, normals, caps))
        closest = min(closest, float(np.linalg.norm(ref.position[0] - ref.position[1])))
    assert closest > PAIR_CONTACT + 0.3, closest


def test_braking_takes_the_fast_bounds_for_hurried_rows() -> None:
    decel, lag = braking(SLOW, FAST, np.array([True, False]))
    assert decel[0] > decel[1] and lag[0] < lag[1]
    assert float(stopping_speed(np.array(5.0), 1.0, decel[0], lag[0])) > float(stopping_speed(np.array(5.0), 1.0,
                                                                                            decel[1], lag[1]))


def _clearances_without_the_filter(seed: int, steps: int, params=None) -> list[float]:
    """The smallest UAV-rock clearance of each of the first `steps` steps of baseline-plus on rugged.yaml, filter off."""
    import climb_env
    from agents.baseline_plus import BaselinePlus
    from climb_env.geometry.queries import signed_distance

    env = climb_env.parallel_env("configs/rugged.yaml", safety__filter=False)
    obs, _ = env.reset(seed=seed)
    policy = BaselinePlus(env, params)
    core = env.core
    out = []
    for _ in range(steps):
        obs, *_ = env.step(policy.act(obs))
        if not env.agents:
            break
        out.append(float(signed_distance(core.bank, np.zeros(core.n_agents, dtype=np.intp), core.state[:, :2],
                                         100.0).min()))
    return out


def test_baseline_plus_keeps_off_the_rock_when_the_shs_closes_during_the_entry() -> None:
    """rugged dev seed 33, filter off: 3.4 s in the SHS closes to a 0.5 deg slit; the references, held on
    the last goals (one 0.4 m from the rock), ran at the rock at 2.5 m/s and met it at 4.5 s. With the
    envelope every UAV keeps the contact distance plus the tracking margin over the first 8 s."""
    from agents.baseline_plus import PlusParams

    touch = ROCK_CONTACT + 0.2
    fenced = _clearances_without_the_filter(33, 200)
    assert len(fenced) == 200 and min(fenced) > touch
    unfenced = _clearances_without_the_filter(33, 200, PlusParams(fence=False))
    assert len(unfenced) < 200 or min(unfenced) <= touch  # the case is the one the envelope is for
