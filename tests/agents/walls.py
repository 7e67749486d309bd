"""Walls the tests of tests/agents share."""

from __future__ import annotations

import numpy as np

from climb_env.geometry.wall import Wall, resample_polyline


def ridge_wall() -> Wall:
    """A wall along +x with a 10 m high, narrow ridge at x = 0 (air at +y)."""
    pts = np.array([[-30.0, 0.0], [-1.0, 0.0], [0.0, 10.0], [1.0, 0.0], [30.0, 0.0]])
    return Wall(resample_polyline(pts, 0.1))
