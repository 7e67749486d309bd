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

from collections import namedtuple

import numba as nb
import numpy as np
import shapely

from climb_env.geometry.records import check_record
from climb_env.geometry.segment_grid import point_segment
from climb_env.geometry.wall import Wall
from climb_env.geometry.wall_bank import BankArrays


class CoarseWalls(namedtuple("CoarseWalls", (*BankArrays._fields, "circles", "counts"))):
    """The coarse copies' bank record (every field of `BankArrays`, read by the same queries) with each
    slot's `chunk_circles` (B, capacity, 3) and their counts (B,): one flat record, as numba's
    parallel kernels take no nested tuples."""

    __slots__ = ()
    SPEC = {**BankArrays.SPEC, "circles": (np.float64, 3), "counts": (np.int64, 1)}
    ROWS = {**BankArrays.ROWS, "circles": "slots", "counts": "slots"}

    def check(self, name: str = "coarse", slots: int | None = None) -> None:
        """ValueError naming the field of a record of the wrong kind (`records.check_record`)."""
        check_record(self, name, **({} if slots is None else {"slots": slots}))

#: m, the grid cell of the coarse copies' bank: 2 m cells hold a few of its segments each, and a ray
#: or a nearest search visits a quarter of the 1 m cells it would (5 % off the filter, measured).
COARSE_CELL = 2.0
#: Consecutive segments of a coarse copy under one bounding circle (`chunk_circles`).
CHUNK_SEGMENTS = 12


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


def chunk_circles(points: np.ndarray, size: int = CHUNK_SEGMENTS) -> np.ndarray:
    """(n_chunks, 3) circles (x, y, radius), one over each run of `size` consecutive segments of the
    polyline `points`: the centre of the run's bounding box and the largest distance from it to the
    run's vertices (a segment lies in the convex hull of its ends), widened by rounding slack."""
    n_seg = len(points) - 1
    out = np.empty(((n_seg + size - 1) // size, 3))
    for c in range(len(out)):
        run = points[c * size: min((c + 1) * size, n_seg) + 1]
        centre = 0.5 * (run.min(axis=0) + run.max(axis=0))
        radius = np.hypot(*(run - centre).T).max()
        out[c] = centre[0], centre[1], radius * (1.0 + 1e-12) + 1e-12
    return out


@nb.njit(cache=True, inline="always")
def nearest_by_chunks(pts, pb, n_points, circles, row, n_circles, px, py):
    """(segment, t, squared distance) of the polyline pts[pb:pb + n_points] nearest to p, as
    `bank_queries.nearest_segment_pruned` answers it (the same `point_segment`, the lowest id among
    ties): the run of segments whose circle (`chunk_circles`, circles[row, :n_circles]) is nearest
    first, then every other run whose circle is not farther than the best so far."""
    n_seg = n_points - 1
    first, first_low = 0, np.inf
    for c in range(n_circles):
        low = _circle_low(circles, row, c, px, py)
        if low < first_low:
            first, first_low = c, low
    best, best_j, best_t = _scan_run(pts, pb, n_seg, first, px, py, np.inf, -1, 0.0)
    for c in range(n_circles):
        if c != first and _circle_low(circles, row, c, px, py) <= best * (1.0 + 1e-9) + 1e-300:
            best, best_j, best_t = _scan_run(pts, pb, n_seg, c, px, py, best, best_j, best_t)
    return best_j, best_t, best


@nb.njit(cache=True, inline="always")
def _circle_low(circles, row, c, px, py):
    """A lower bound of the squared distance from p to the run under circle c."""
    gap = max(np.sqrt((px - circles[row, c, 0]) ** 2 + (py - circles[row, c, 1]) ** 2) - circles[row, c, 2], 0.0)
    return gap * gap


@nb.njit(cache=True, inline="always")
def _scan_run(pts, pb, n_seg, c, px, py, best, best_j, best_t):
    for j in range(c * CHUNK_SEGMENTS, min((c + 1) * CHUNK_SEGMENTS, n_seg)):
        d2, t = point_segment(px, py, pts[pb + j, 0], pts[pb + j, 1], pts[pb + j + 1, 0], pts[pb + j + 1, 1])
        if d2 < best or (d2 == best and j < best_j):
            best, best_j, best_t = d2, j, t
    return best, best_j, best_t
