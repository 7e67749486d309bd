"""The climber's motion along the wall by arc length, c(t) = W(s(t)) (SPEC §2)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from climb_env.geometry.climber import PROFILES, ClimberParams, climber_trajectory
from climb_env.geometry.generator import generate_wall

WALL = generate_wall(4)
TIMES = np.arange(0.0, 400.0, 0.05)  # long enough to reach the end at 0.5 m/s


def test_constant_speed_is_exact_until_the_end():
    p = ClimberParams(speed=0.5, start_s=3.0)
    tr = climber_trajectory(WALL, p, TIMES)
    free = 3.0 + 0.5 * TIMES < WALL.length
    np.testing.assert_array_equal(tr.s[free], 3.0 + 0.5 * TIMES[free])
    assert (tr.s[~free] == WALL.length).all() and (~free).any()
    np.testing.assert_array_equal(tr.reached_end, ~free)
    assert tr.end_index == int(np.argmax(~free)) and tr.at_end(-1) and not tr.at_end(0)
    np.testing.assert_array_equal(tr.at_end(np.array([0, -1])), [False, True])
    # Moving: |v| = speed along the tangent; at the end: still.
    np.testing.assert_allclose(np.hypot(*tr.velocity[free].T), 0.5, rtol=1e-12)
    assert (tr.velocity[~free] == 0).all() and (tr.speed[~free] == 0).all()


@pytest.mark.parametrize("profile", PROFILES)
def test_positions_lie_on_the_wall_and_follow_s(profile):
    tr = climber_trajectory(WALL, ClimberParams(profile=profile), TIMES[::40], seed=3)
    for k in range(0, len(tr.s), 7):
        loc = WALL.locate(tr.position[k])
        assert loc.distance < 1e-9
        np.testing.assert_allclose(WALL.point_at(loc.s), tr.position[k], atol=1e-9)
    assert (np.diff(tr.s) >= 0).all()  # it never goes back


@pytest.mark.parametrize("profile", PROFILES)
def test_velocity_is_the_derivative_of_position(profile):
    # Compare with a finite difference of the positions, away from corners
    # (where the tangent jumps) and away from changes of speed.
    t = np.arange(0.0, 60.0, 1e-3)
    tr = climber_trajectory(WALL, ClimberParams(profile=profile, random_smoothness=3.0), t, seed=1)
    fd = np.gradient(tr.position, t, axis=0)
    same_segment = np.r_[True, np.diff(WALL.tangent_at(tr.s), axis=0).any(axis=1) == 0]
    smooth = same_segment & np.r_[same_segment[1:], True] & (np.abs(np.gradient(tr.speed, t)) < 0.5)
    np.testing.assert_allclose(fd[smooth], tr.velocity[smooth], atol=2e-3)


def test_stop_and_go_has_zero_speed_intervals():
    p = ClimberParams(profile="stop_and_go", speed=0.4, move_duration=3.0, stop_duration=1.5, start_s=1.0)
    t = np.arange(0.0, 20.0, 0.01)
    tr = climber_trajectory(WALL, p, t)
    phase = np.mod(t, 4.5)
    stopped = phase >= 3.0
    assert (tr.speed[stopped] == 0).all() and (tr.velocity[stopped] == 0).all()
    assert (tr.speed[~stopped] == 0.4).all()
    # While stopped it stays put; each cycle it advances speed * move_duration.
    cycle_starts = np.flatnonzero(np.isclose(phase, 0.0) | np.isclose(phase, 4.5))
    np.testing.assert_allclose(np.diff(tr.s[cycle_starts]), 0.4 * 3.0, atol=1e-9)
    run = stopped & np.r_[False, stopped[:-1]]
    np.testing.assert_array_equal(np.diff(tr.s)[run[1:]], 0.0)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31), smooth=st.floats(0.5, 5.0), variation=st.floats(0.0, 1.5))
def test_random_profile_is_reproducible_and_non_negative(seed, smooth, variation):
    p = ClimberParams(profile="random", random_smoothness=smooth, random_variation=variation)
    t = np.arange(0.0, 120.0, 0.1)
    a = climber_trajectory(WALL, p, t, seed=seed)
    b = climber_trajectory(WALL, p, t, seed=seed)
    np.testing.assert_array_equal(a.s, b.s)
    assert (a.speed >= 0).all() and (np.diff(a.s) >= -1e-12).all()
    # s is the integral of the speed (trapezoid on the sample times).
    np.testing.assert_allclose(np.diff(a.s), 0.5 * (a.speed[1:] + a.speed[:-1]) * 0.1, atol=0.02)


def test_random_profile_differs_between_seeds_and_has_the_mean_speed():
    p = ClimberParams(profile="random", random_variation=0.3)
    t = np.arange(0.0, 200.0, 0.1)
    a, b = climber_trajectory(WALL, p, t, seed=0), climber_trajectory(WALL, p, t, seed=1)
    assert not np.array_equal(a.s, b.s)
    assert abs(a.speed.mean() - 0.5) < 0.1


def test_the_end_is_reached_without_error():
    tr = climber_trajectory(WALL, ClimberParams(start_s=WALL.length - 0.2, speed=1.0), np.linspace(0, 10, 11))
    assert tr.end_index == 1 and tr.at_end(10)
    np.testing.assert_array_equal(tr.position[-1], WALL.points[-1])
    started_there = climber_trajectory(WALL, ClimberParams(start_s=WALL.length), np.zeros(1))
    assert started_there.at_end(0) and (started_there.velocity == 0).all()
    assert climber_trajectory(WALL, ClimberParams(), np.linspace(0, 1, 3)).end_index is None


def test_arrays_are_read_only():
    tr = climber_trajectory(WALL, ClimberParams(), TIMES[:10])
    with pytest.raises(ValueError):
        tr.s[0] = 1.0


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"speed": -0.1}, "speed"),
        ({"speed": float("nan")}, "speed"),
        ({"profile": "jump"}, "profile"),
        ({"start_s": -1.0}, "start_s"),
        ({"move_duration": 0.0}, "move_duration"),
        ({"stop_duration": -2.0}, "stop_duration"),
        ({"random_smoothness": 0.0}, "random_smoothness"),
        ({"random_variation": -1.0}, "random_variation"),
    ],
)
def test_bad_params_name_the_field(kw, name):
    with pytest.raises(ValueError, match=name):
        ClimberParams(**kw)


def test_bad_call_arguments():
    p = ClimberParams()
    with pytest.raises(ValueError, match="start_s"):
        climber_trajectory(WALL, ClimberParams(start_s=WALL.length + 1), TIMES)
    with pytest.raises(ValueError, match="times"):
        climber_trajectory(WALL, p, np.array([0.0, 2.0, 1.0]))
    with pytest.raises(ValueError, match="times"):
        climber_trajectory(WALL, p, np.array([-1.0, 0.0]))
    with pytest.raises(ValueError, match="times"):
        climber_trajectory(WALL, p, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="seed"):
        climber_trajectory(WALL, p, TIMES, seed=-1)
