"""The one angle wrap of the project, callable from numpy code and from numba kernels alike.

`wrap_angle` is registered with `numba.extending.register_jitable`: Python calls run it as the numpy
expression it is (arrays or floats), and a jitted kernel that calls it compiles it inline. It lives
in geometry, the lowest of climb_env's packages, so that every package may use it.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable


@register_jitable(inline="always")
def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """The angle wrapped to [-pi, pi): (a + pi) mod 2 pi - pi, the modulo with the divisor's sign."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi
