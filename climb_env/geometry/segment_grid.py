"""The uniform-grid segment index of a wall (SPEC §1-3 geometry).

A wall's segments are binned into a uniform grid whose cells list, in CSR
arrays, the ids of the segments whose bounding box overlaps them (segments are
at most a few cm long, so each lands in 1-4 cells). Queries on it
(`climb_env.geometry.queries`) then cost O(cells touched + segments in them),
independent of the wall's length; `grid_has_crossing` is the wall's
simplicity check on the same grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

#: Default grid cell edge (m): ~20 segments of a 0.05 m wall per cell.
DEFAULT_CELL = 1.0


@dataclass(frozen=True)
class SegmentGrid:
    """CSR uniform grid over a polyline's segments."""

    origin: np.ndarray  #: (2,) lower-left corner of cell (0, 0)
    cell: float  #: cell edge length (m)
    shape: tuple[int, int]  #: (nx, ny) cells
    start: np.ndarray  #: (nx*ny + 1,) int64: cell k lists items[start[k]:start[k+1]]
    items: np.ndarray  #: int64 segment ids, ascending within each cell


def grid_shape_for(points: np.ndarray, cell: float, max_cells: int | None = None) -> tuple[np.ndarray, float, int, int]:
    """Origin, cell size, nx, ny for a polyline's bounding box (cell grown to fit `max_cells`)."""
    # Column by column: numpy's axis-0 reduction of an (m, 2) array is ~20x slower (same values).
    x, y = points[:, 0], points[:, 1]
    lo = np.array([x.min(), y.min()], dtype=np.float64)
    span = np.maximum(np.array([x.max(), y.max()]) - lo, 1e-9)
    if max_cells is not None:
        cell = max(cell, float(np.sqrt(span[0] * span[1] / max_cells)) * 1.01, float(span.max()) / max_cells * 1.01)
    nx = int(span[0] // cell) + 1
    ny = int(span[1] // cell) + 1
    return lo.astype(np.float64), float(cell), nx, ny


@nb.njit(cache=True, inline="always")
def _cell_range(pts, j, origin, cell, nx, ny):
    """Cells [i0, i1] x [k0, k1] overlapped by segment j's bounding box."""
    i0 = min(max(int((min(pts[j, 0], pts[j + 1, 0]) - origin[0]) / cell), 0), nx - 1)
    i1 = min(max(int((max(pts[j, 0], pts[j + 1, 0]) - origin[0]) / cell), 0), nx - 1)
    k0 = min(max(int((min(pts[j, 1], pts[j + 1, 1]) - origin[1]) / cell), 0), ny - 1)
    k1 = min(max(int((max(pts[j, 1], pts[j + 1, 1]) - origin[1]) / cell), 0), ny - 1)
    return i0, i1, k0, k1


@nb.njit(cache=True)
def _bin_segments(pts, origin, cell, nx, ny):
    nseg = pts.shape[0] - 1
    start = np.zeros(nx * ny + 1, np.int64)
    for j in range(nseg):
        i0, i1, k0, k1 = _cell_range(pts, j, origin, cell, nx, ny)
        for ix in range(i0, i1 + 1):
            for iy in range(k0, k1 + 1):
                start[ix * ny + iy + 1] += 1
    for k in range(nx * ny):
        start[k + 1] += start[k]
    items = np.empty(start[nx * ny], np.int64)
    fill = start[:-1].copy()
    for j in range(nseg):  # ascending j keeps each cell's list sorted
        i0, i1, k0, k1 = _cell_range(pts, j, origin, cell, nx, ny)
        for ix in range(i0, i1 + 1):
            for iy in range(k0, k1 + 1):
                c = ix * ny + iy
                items[fill[c]] = j
                fill[c] += 1
    return start, items


def build_grid(points: np.ndarray, cell: float = DEFAULT_CELL, max_cells: int | None = None) -> SegmentGrid:
    """Bin the segments of an (m, 2) polyline into a uniform grid of `cell`-metre cells."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    origin, cell, nx, ny = grid_shape_for(pts, cell, max_cells)
    start, items = _bin_segments(pts, origin, cell, nx, ny)
    return SegmentGrid(origin, cell, (nx, ny), start, items)


@nb.njit(cache=True)
def grid_has_crossing(pts, origin, cell, nx, ny, start, items) -> bool:  # noqa: ANN001
    """Whether two non-adjacent segments of a polyline meet (touching counts), over its segment grid.

    The predicate of `wall.segments_intersect`, in the same arithmetic: segments that meet
    share a point, so both are binned in that point's cell; a pair is only tested once their
    closed bounding boxes overlap. ~10x faster than a k-d tree pair query.
    """
    for c in range(nx * ny):
        for u in range(start[c], start[c + 1]):
            i = items[u]
            ax, ay, bx, by = pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1]
            for v in range(u + 1, start[c + 1]):
                j = items[v]  # ascending within a cell: j > i
                if j - i <= 1:
                    continue
                cx, cy, dx, dy = pts[j, 0], pts[j, 1], pts[j + 1, 0], pts[j + 1, 1]
                if (max(ax, bx) < min(cx, dx) or max(cx, dx) < min(ax, bx)
                        or max(ay, by) < min(cy, dy) or max(cy, dy) < min(ay, by)):
                    continue
                rx, ry, sx, sy = bx - ax, by - ay, dx - cx, dy - cy
                d1 = rx * (cy - ay) - ry * (cx - ax)
                d2 = rx * (dy - ay) - ry * (dx - ax)
                d3 = sx * (ay - cy) - sy * (ax - cx)
                d4 = sx * (by - cy) - sy * (bx - cx)
                if d1 == 0 and d2 == 0:  # collinear: they meet only if their projections overlap
                    denom = max(rx * rx + ry * ry, 1e-300)
                    ta = ((cx - ax) * rx + (cy - ay) * ry) / denom
                    tb = ((dx - ax) * rx + (dy - ay) * ry) / denom
                    if max(ta, tb) >= 0 and min(ta, tb) <= 1:
                        return True
                elif d1 * d2 <= 0 and d3 * d4 <= 0:
                    return True
    return False
