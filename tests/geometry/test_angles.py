"""The one angle wrap (`climb_env.geometry.angles.wrap_angle`): its range, that it only removes whole
turns, and that the numba kernels compile the same function the numpy code runs."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from climb_env.geometry.angles import wrap_angle

ANGLES = st.floats(-1e4, 1e4, allow_nan=False)


@nb.njit(cache=False)
def _wrap_in_a_kernel(a: np.ndarray) -> np.ndarray:
    out = np.empty_like(a)
    for k in range(len(a)):
        out[k] = wrap_angle(a[k])
    return out


@given(ANGLES)
def test_the_wrap_stays_in_range_and_removes_whole_turns(angle: float) -> None:
    wrapped = wrap_angle(angle)
    assert -math.pi <= wrapped <= math.pi
    turns = (angle - wrapped) / (2.0 * math.pi)
    assert abs(turns - round(turns)) < 1e-9 * max(1.0, abs(angle))


def test_known_values() -> None:
    np.testing.assert_allclose(wrap_angle(np.array([0.0, 3.0, 4.0, -4.0, 7.0])),
                               [0.0, 3.0, 4.0 - 2 * np.pi, 2 * np.pi - 4.0, 7.0 - 2 * np.pi], atol=1e-15)
    assert wrap_angle(math.pi) == -math.pi  # the half-open range: +pi maps to -pi


@settings(deadline=None)  # the first example compiles the kernel
@given(arrays(np.float64, st.integers(1, 50), elements=ANGLES))
def test_a_kernel_compiles_the_same_wrap(angles: np.ndarray) -> None:
    np.testing.assert_array_equal(_wrap_in_a_kernel(angles), wrap_angle(angles))
