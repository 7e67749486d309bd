"""A coarse copy of a wall for the safety filter's look-ahead queries (rays, the rock nearest ahead).

The generated walls are smooth curves sampled every `wall.e` (0.1 m): 1,500 vertices on the paper's
walls, 3,200 on rugged ones, ten to fifteen segments in each 1 m cell of the query grid. The filter
asks where the rock is to within centimetres, so it can ask a polyline with a tenth of the
vertices: Douglas-Peucker (shapely's `simplify`) at a `tolerance`, its long segments cut back to
under a grid cell (the query grid needs segments no longer than its cells).

The guarantee the filter relies on: every point of the wall lies within `tolerance` of the coarse
polyline and every point of the coarse polyline within `tolerance` of the wall (Douglas-Peucker
replaces a chain by the chord between its ends only when each of its vertices, hence each of its
segments, lies within `tolerance` of the chord; the chain joins the chord's ends, so it crosses the
chord's normal at each of its points, within `tolerance`). Distances to the two differ by at most
`tolerance`: a rock row made on the copy with the kept distance raised by `tolerance` is at least
as strict as the same row made on the wall.
"""

from __future__ import annotations

import numpy as np
import shapely

from climb_env.geometry.wall import Wall

#: m, the grid cell of the coarse copies' bank: 2 m cells hold a few of its segments each, and a ray
#: or a nearest search visits a quarter of the 1 m cells it would (5 % off the filter, measured).
COARSE_CELL = 2.0


def coarse_wall(wall: Wall, tolerance: float, max_segment: float) -> Wall:
    """The wall simplified within `tolerance` (m), no segment longer than `max_segment` (m).

    Raises ValueError if `tolerance` is negative or `max_segment` not positive. With `tolerance`
    0 the wall itself is returned."""
    if not np.isfinite(tolerance) or tolerance < 0.0:
        raise ValueError(f"tolerance must be a finite number >= 0, got {tolerance}")
    if not np.isfinite(max_segment) or max_segment <= 0.0:
        raise ValueError(f"max_segment must be a finite number > 0, got {max_segment}")
    if tolerance == 0.0:
        return wall
    kept = np.asarray(shapely.simplify(shapely.LineString(wall.points), tolerance, preserve_topology=False).coords)
    return Wall(subdivide(kept, max_segment), check_simple=False)


def subdivide(points: np.ndarray, max_segment: float) -> np.ndarray:
    """The polyline `points` (m, 2) with each segment cut into equal pieces no longer than
    `max_segment`: the same curve, more vertices."""
    span = np.diff(points, axis=0)
    pieces = np.maximum(np.ceil(np.hypot(span[:, 0], span[:, 1]) / max_segment).astype(np.int64), 1)
    starts = np.repeat(points[:-1], pieces, axis=0)
    steps = np.repeat(span / pieces[:, None], pieces, axis=0)
    within = np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    return np.vstack([starts + within[:, None] * steps, points[-1:]])
