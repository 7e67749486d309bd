"""admissible_jerk: the closed-form ends of the admissible jerk interval, against a bisection and invariants."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.jerk_limited import JerkLimits, admissible_jerk

SHAPE = (5, 3)  # K references x D axes, as baseline-plus calls it
BISECTION_STEPS = 40


def peak_velocity(v, a, j, dt, J, zero_below=0.0):
    """v_peak of the module docstring, written out independently; |a1| <= zero_below counts as a1 = 0."""
    a1 = a + j * dt
    side = np.where(np.abs(a1) <= zero_below, 0.0, np.sign(a1))
    return v + a * dt + 0.5 * j * dt * dt + a1 * np.abs(a1) / (2.0 * J) + side * J * dt * dt / 8.0


def bisection_admissible_jerk(v, a, wanted, dt, limits):
    """The previous implementation: both ends by a 40-step bisection from the braking jerk (reference only)."""
    V, A, J = limits.max_velocity, limits.max_acceleration, limits.max_jerk
    lo = np.maximum(-J, (-A - a) / dt)
    hi = np.minimum(J, (A - a) / dt)
    brake = np.clip(-a / dt, -J, J)
    ends = []
    for far, good_at in ((hi, lambda x: peak_velocity(v, a, x, dt, J) <= V),
                         (lo, lambda x: peak_velocity(v, a, x, dt, J) >= -V)):
        good, bad = brake.copy(), far.copy()
        for _ in range(BISECTION_STEPS):
            mid = 0.5 * (good + bad)
            ok = good_at(mid)
            good, bad = np.where(ok, mid, good), np.where(ok, bad, mid)
        ends.append(np.where(good_at(far), far, good))
    top, bottom = ends
    return np.clip(wanted, bottom, np.maximum(bottom, top))


limits_st = st.builds(
    JerkLimits,
    max_velocity=st.floats(0.2, 10.0),
    max_acceleration=st.floats(0.2, 10.0),
    max_jerk=st.floats(0.5, 50.0),
)
dt_st = st.floats(0.005, 0.1)
unit = arrays(np.float64, SHAPE, elements=st.floats(-1.0, 1.0))


def scaled(limits, v_unit, a_unit, wanted_unit, spread):
    """(v, a, wanted) from unit draws: v in spread*[-V, V], a in spread*[-A, A], wanted in 2*[-J, J]."""
    return (spread * limits.max_velocity * v_unit, spread * limits.max_acceleration * a_unit,
            2.0 * limits.max_jerk * wanted_unit)


def conditioning(v, a, dt, limits):
    """How far rounding alone moves an end: a few ulps of v_peak over its smallest slope dt^2/2 in j."""
    scale = np.abs(v) + np.abs(a) * dt + limits.max_velocity + limits.max_acceleration**2 / limits.max_jerk
    return 64.0 * np.finfo(float).eps * scale / (0.5 * dt * dt)


@settings(max_examples=300, deadline=None)
@given(limits=limits_st, dt=dt_st, v_unit=unit, a_unit=unit, wanted_unit=unit, spread=st.sampled_from([1.0, 1.5]))
def test_closed_form_matches_the_bisection(limits, dt, v_unit, a_unit, wanted_unit, spread) -> None:
    # spread 1.5 draws states outside the box too: the two must agree there as well.
    v, a, wanted = scaled(limits, v_unit, a_unit, wanted_unit, spread)
    closed = admissible_jerk(v, a, wanted, dt, limits)
    bisected = bisection_admissible_jerk(v, a, wanted, dt, limits)
    bracket = 2.0 ** -BISECTION_STEPS * 4.0 * limits.max_jerk
    tol = 1e-9 * limits.max_jerk + bracket + conditioning(v, a, dt, limits)
    np.testing.assert_array_less(np.abs(closed - bisected), tol)


def admissible_states(limits, dt, v_unit, a_unit):
    """States with |a| <= A whose braking jerk keeps v_peak in [-V, V]: those the reference can be in."""
    V, A, J = limits.max_velocity, limits.max_acceleration, limits.max_jerk
    v, a = V * v_unit, A * a_unit
    brake = np.clip(-a / dt, -J, J)
    ok = np.abs(peak_velocity(v, a, brake, dt, J, zero_below=1e-12)) <= V
    return v, a, ok


@settings(max_examples=300, deadline=None)
@given(limits=limits_st, dt=dt_st, v_unit=unit, a_unit=unit, wanted_unit=unit)
def test_admissible_states_stay_admissible(limits, dt, v_unit, a_unit, wanted_unit) -> None:
    V, A, J = limits.max_velocity, limits.max_acceleration, limits.max_jerk
    v, a, ok = admissible_states(limits, dt, v_unit, a_unit)
    assume(ok.any())
    v, a, wanted = v[ok], a[ok], 2.0 * J * wanted_unit[ok]
    j = admissible_jerk(v, a, wanted, dt, limits)
    tol = 1e-9 * (V + A + J)
    a1 = a + j * dt
    assert np.abs(j).max() <= J + tol
    assert np.abs(a1).max() <= A + tol
    assert np.abs(v + a * dt + 0.5 * j * dt * dt).max() <= V + tol
    # a + j dt lands within rounding of 0 when the end is the braking jerk: that is a1 = 0, not a jump.
    assert np.abs(peak_velocity(v, a, j, dt, J, zero_below=1e-12 * A)).max() <= V + tol


@settings(max_examples=300, deadline=None)
@given(limits=limits_st, dt=dt_st, v_unit=unit, a_unit=unit, wanted_unit=unit)
def test_an_admissible_wanted_jerk_is_returned_unchanged(limits, dt, v_unit, a_unit, wanted_unit) -> None:
    V, A, J = limits.max_velocity, limits.max_acceleration, limits.max_jerk
    v, a, _ = admissible_states(limits, dt, v_unit, a_unit)
    wanted = J * wanted_unit
    margin = 1e-6 * (V + A)
    peak = peak_velocity(v, a, wanted, dt, J)
    inside = (np.abs(a + wanted * dt) <= A - margin) & (np.abs(peak) <= V - margin)
    assume(inside.any())
    j = admissible_jerk(v, a, wanted, dt, limits)
    np.testing.assert_array_equal(j[inside], wanted[inside])


def test_known_answer_on_the_right_branch() -> None:
    # v = a = 0, J = 6, dt = 0.04: a1 = 0.2 solves x^2 + J dt x = 2 J r for r = 0.088 / 12,
    # so V = J dt^2/8 + r makes j = a1/dt = 5 the largest admissible jerk (and -5 the smallest).
    J, dt = 6.0, 0.04
    V = J * dt * dt / 8.0 + 0.088 / 12.0
    lim = JerkLimits(max_velocity=V, max_acceleration=2.5, max_jerk=J)
    j = admissible_jerk(np.zeros(2), np.zeros(2), np.array([J, -J]), dt, lim)
    np.testing.assert_allclose(j, [5.0, -5.0], rtol=1e-12)


def test_inside_the_jump_the_end_is_the_braking_jerk() -> None:
    # v_peak(0) = c0 <= V < c0 + J dt^2/8: every a1 > 0 jumps over V, so the largest jerk is a1 = 0;
    # with v a hair over V, a1 = 0 is over the limit too, and the braking jerk is still the end.
    lim = JerkLimits()
    dt = 0.04
    jump = lim.max_jerk * dt * dt / 8.0
    for v in (lim.max_velocity - 0.5 * jump, lim.max_velocity + 0.5 * jump):
        j = admissible_jerk(np.array([v]), np.array([0.0]), np.array([lim.max_jerk]), dt, lim)
        assert j[0] == 0.0
        j = admissible_jerk(np.array([-v]), np.array([0.0]), np.array([-lim.max_jerk]), dt, lim)
        assert j[0] == 0.0
