"""The SIMD flight kernel's own devices: the shifted sines and cosines, and the lane blocks.

Its physics is tested against the numpy references in test_control.py and test_dynamics.py.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from climb_env.flight import simd
from climb_env.flight.cascade import LEVEL_POSITION, CascadeGains, simulate
from climb_env.flight.dynamics import QuadrotorParams, hover_state

L = simd.LANES


@numba.njit
def _shift(angles: np.ndarray, steps: np.ndarray, h: float) -> np.ndarray:
    X = np.zeros(simd.N_ROWS * L)
    for a in range(3):
        for l in range(L):
            X[(simd.R_S + 6 + a) * L + l] = angles[a, l]
            X[(simd.R_K1 + 6 + a) * L + l] = steps[a, l]
            X[(simd.R_TRIG + 2 * a) * L + l] = np.sin(angles[a, l])
            X[(simd.R_TRIG + 2 * a + 1) * L + l] = np.cos(angles[a, l])
    simd._shift_trig(X, simd.R_TRIG, simd.R_S, simd.R_K1, h, simd.R_TRIG2)
    return X[simd.R_TRIG2 * L:(simd.R_TRIG2 + 6) * L].reshape(6, L)


@pytest.mark.reference
@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1e-4, 0.05, 0.099, 0.5, 3.0]))
def test_shifted_sines_and_cosines_equal_direct_ones(seed: int, scale: float) -> None:
    # Small steps take the Taylor shift, steps past SHIFT_LIMIT the direct functions: both must
    # agree with sin and cos of the shifted angle.
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-4, 4, (3, L))
    steps = rng.uniform(-scale, scale, (3, L))
    got = _shift(angles, steps, 1.0)
    np.testing.assert_allclose(got[0::2], np.sin(angles + steps), rtol=0, atol=2e-15)
    np.testing.assert_allclose(got[1::2], np.cos(angles + steps), rtol=0, atol=2e-15)


def test_each_drone_flies_as_if_alone() -> None:
    # Drones share lane blocks (and a short block pads with copies): no lane may leak into another.
    P, G = QuadrotorParams(), CascadeGains(ki=0.5)
    rng = np.random.default_rng(1)
    K = 3 * L + 1
    state = hover_state(rng.normal(size=(K, 3)) * 4, rng.uniform(-3, 3, K), P)
    state[:, 3:6] = rng.normal(size=(K, 3))
    cmd = np.c_[rng.normal(size=(K, 3)) * 3, rng.normal(size=(K, 3)), rng.uniform(-3, 3, K)]
    together, integ = state.copy(), np.zeros((K, 3))
    simulate(together, integ, cmd, LEVEL_POSITION, P, G, 0.002, 20)
    for k in range(K):
        alone, integ_k = state[k:k + 1].copy(), np.zeros((1, 3))
        simulate(alone, integ_k, cmd[k:k + 1], LEVEL_POSITION, P, G, 0.002, 20)
        np.testing.assert_array_equal(alone[0], together[k])
        np.testing.assert_array_equal(integ_k[0], integ[k])
