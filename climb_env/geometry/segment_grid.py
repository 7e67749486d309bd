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
    # The partial cells at the box's edges can still overshoot the budget: grow until it holds.
    while max_cells is not None and nx * ny > max_cells:
        cell *= 1.01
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


# ------------------------------------------------------------------ grid searches
@nb.njit(cache=True, inline="always")
def point_segment(px, py, ax, ay, bx, by):
    """(squared distance, t) from p to segment [a, b]."""
    vx = bx - ax
    vy = by - ay
    vv = vx * vx + vy * vy
    t = ((px - ax) * vx + (py - ay) * vy) / vv
    t = min(max(t, 0.0), 1.0)
    dx = px - (ax + t * vx)
    dy = py - (ay + t * vy)
    return dx * dx + dy * dy, t


@nb.njit(cache=True)
def nearest_segment(pts, origin, cell, nx, ny, start, items, px, py, pb=0, sb=0, ib=0, skip=None, kb=0):
    """Nearest segment to p by growing rings of cells: (segment, t, squared distance).

    `pb`, `sb`, `ib` offset a slot's rows in a `WallBank`'s flat arrays; with
    its chessboard distance field `skip` (offset `kb`) the rings known to be
    empty are not scanned.
    """
    ci = min(max(int((px - origin[0]) / cell), 0), nx - 1)
    cj = min(max(int((py - origin[1]) / cell), 0), ny - 1)
    best = np.inf
    best_j = -1
    best_t = 0.0
    r = 0
    if skip is not None:
        r = max(skip[kb + ci * ny + cj], 0)
    while True:
        i0, i1, j0, j1 = ci - r, ci + r, cj - r, cj + r
        for ix in range(max(i0, 0), min(i1, nx - 1) + 1):
            edge_x = ix == i0 or ix == i1
            for iy in range(max(j0, 0), min(j1, ny - 1) + 1):
                if not edge_x and iy != j0 and iy != j1:
                    continue  # inner cells were scanned by earlier rings
                c = sb + ix * ny + iy
                for k in range(start[c], start[c + 1]):
                    j = items[ib + k]
                    d2, t = point_segment(px, py, pts[pb + j, 0], pts[pb + j, 1], pts[pb + j + 1, 0], pts[pb + j + 1, 1])
                    if d2 < best or (d2 == best and j < best_j):
                        best, best_j, best_t = d2, j, t
        # Unscanned segments lie in unscanned cells: at least `gap` away from p.
        gap = np.inf
        if i0 > 0:
            gap = min(gap, px - (origin[0] + i0 * cell))
        if i1 < nx - 1:
            gap = min(gap, origin[0] + (i1 + 1) * cell - px)
        if j0 > 0:
            gap = min(gap, py - (origin[1] + j0 * cell))
        if j1 < ny - 1:
            gap = min(gap, origin[1] + (j1 + 1) * cell - py)
        if gap == np.inf or (best_j >= 0 and gap > 0 and gap * gap >= best):
            return best_j, best_t, best
        r += 1


@nb.njit(cache=True)
def segments_within(pts, origin, cell, nx, ny, start, items, cx, cy, radius, stamp, out, lo=0, hi=-1):
    """Ids of segments within `radius` of c into `out` (unsorted, unique); returns the count.

    Ids in [lo, hi] are left out (the caller has them already).

    `stamp` (one int per segment, zero on entry) marks ids already taken and is
    reset before returning, so the call allocates nothing.
    """
    r2 = radius * radius
    i0 = min(max(int((cx - radius - origin[0]) / cell), 0), nx - 1)
    i1 = min(max(int((cx + radius - origin[0]) / cell), 0), nx - 1)
    j0 = min(max(int((cy - radius - origin[1]) / cell), 0), ny - 1)
    j1 = min(max(int((cy + radius - origin[1]) / cell), 0), ny - 1)
    n = 0
    for ix in range(i0, i1 + 1):
        for iy in range(j0, j1 + 1):
            c = ix * ny + iy
            for k in range(start[c], start[c + 1]):
                j = items[k]
                if stamp[j] or lo <= j <= hi:
                    continue
                stamp[j] = 1
                d2, _ = point_segment(cx, cy, pts[j, 0], pts[j, 1], pts[j + 1, 0], pts[j + 1, 1])
                if d2 <= r2:
                    out[n] = j
                    n += 1
    for ix in range(i0, i1 + 1):
        for iy in range(j0, j1 + 1):
            c = ix * ny + iy
            for k in range(start[c], start[c + 1]):
                stamp[items[k]] = 0
    return n
