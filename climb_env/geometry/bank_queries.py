"""Single wall queries on a `WallBank`'s record (`WallBank.arrays()`, a `BankArrays`), for use inside other
numba kernels: the step's sight lines, clearances and range readings, the reset's start positions.

They call the same routines as `climb_env.geometry.queries` (`cast_ray`, `side_sign`; the
nearest-segment search with cell pruning) without the per-query validation, which the callers
make once for a whole batch (positions finite by construction, every slot holding a wall).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from climb_env.geometry.queries import cast_ray_inv, side_sign
from climb_env.geometry.segment_grid import point_segment


@nb.njit(cache=True, inline="always")
def bank_hit(bank, b, ox, oy, dx, dy, inv_dx, inv_dy, reach, t_open):
    """queries.cast_ray_inv on the wall of slot b: the first hit t in [t_open, reach] of the ray from
    (ox, oy) along the unit (dx, dy) (reciprocals inv_dx, inv_dy), inf if none."""
    return cast_ray_inv(bank, bank.slot_row[b], ox, oy, dx, dy, inv_dx, inv_dy, reach, t_open)


@nb.njit(cache=True, inline="always")
def bank_ray(bank, b, ox, oy, rays, r, reach):
    """As queries.ray_cast for one query: distance to the first hit, capped at reach, along row r of
    the `ray_table` `rays` (a unit vector and its reciprocals; indexed, not sliced: no view)."""
    t = bank_hit(bank, b, ox, oy, rays[r, 0], rays[r, 1], rays[r, 2], rays[r, 3], reach, 0.0)
    return min(t, reach)


def ray_table(directions: np.ndarray) -> np.ndarray:
    """(R, 4) rows (dx, dy, 1 / dx, 1 / dy) of the unit vectors along `directions` (R, 2), for `bank_ray`:
    the normalisation and the reciprocals of a fixed sensor, done once rather than per ray."""
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 2)
    unit = d / np.hypot(d[:, 0], d[:, 1])[:, None]
    with np.errstate(divide="ignore"):
        inverse = np.where(unit != 0.0, 1.0 / unit, np.inf)
    return np.ascontiguousarray(np.hstack([unit, inverse]))


@nb.njit(cache=True, inline="always")
def bank_blocked(bank, b, px, py, qx, qy):
    """As queries.segment_blocked for one query: the open segment p-q meets the wall."""
    dx = qx - px
    dy = qy - py
    length = np.hypot(dx, dy)
    if length == 0.0:
        return False
    dx, dy = dx / length, dy / length
    inv_dx = 1.0 / dx if dx != 0.0 else np.inf
    inv_dy = 1.0 / dy if dy != 0.0 else np.inf
    t = bank_hit(bank, b, px, py, dx, dy, inv_dx, inv_dy, length, 1e-12 * max(length, 1.0))
    return t < length * (1.0 - 1e-12)


@nb.njit(cache=True, inline="always")
def _scan_cell(pts, pb, start, items, ib, c, px, py, best, best_j, best_t):
    """Fold cell c's segments into the best (squared distance, then lowest id) so far."""
    for k in range(start[c], start[c + 1]):
        j = items[ib + k]
        d2, t = point_segment(px, py, pts[pb + j, 0], pts[pb + j, 1], pts[pb + j + 1, 0], pts[pb + j + 1, 1])
        if d2 < best or (d2 == best and j < best_j):
            best, best_j, best_t = d2, j, t
    return best, best_j, best_t


@nb.njit(cache=True, inline="always")
def _far(g1, g2, best):
    """A box at distances (g1, g2) along the axes from p lies beyond best, with a safety margin."""
    return g1 * g1 + g2 * g2 > best * (1.0 + 1e-9) + 1e-300


@nb.njit(cache=True, inline="always")
def _axis_gap(p, lo, hi):
    return max(lo - p, 0.0, p - hi)


@nb.njit(cache=True, inline="always")
def _scan_edge(pts, pb, start, items, ib, sb, ny, column, fixed, lo, hi, px, py, ox, oy, cell, best, best_j, best_t):
    """Fold one edge of a ring: grid column `fixed` over rows lo..hi (column=True), or row
    `fixed` over columns lo..hi, skipping the edge, then each cell, farther from p than the best."""
    pf, of, pv, ov = (px, ox, py, oy) if column else (py, oy, px, ox)
    g = _axis_gap(pf, of + fixed * cell, of + (fixed + 1) * cell)
    if _far(g, _axis_gap(pv, ov + lo * cell, ov + (hi + 1) * cell), best):
        return best, best_j, best_t
    for v in range(lo, hi + 1):
        if _far(g, _axis_gap(pv, ov + v * cell, ov + (v + 1) * cell), best):
            continue
        c = fixed * ny + v if column else v * ny + fixed
        best, best_j, best_t = _scan_cell(pts, pb, start, items, ib, sb + c, px, py, best, best_j, best_t)
    return best, best_j, best_t


@nb.njit(cache=True, _nrt=False)
def nearest_segment_pruned(pts, origin, cell, nx, ny, start, items, px, py, pb, sb, ib, skip, kb):
    """queries.nearest_segment (same rings, same stop, same answer: segment, t, squared distance),
    skipping the parts of a ring (edge columns, edge rows, cells) farther from p than the best so far.

    A segment's nearest point to p lies in a cell the segment is listed in, so a skipped box
    hides no segment closer than the best; the best after each ring, hence the stop, is the
    reference's. The margin keeps rounding on the safe side, and ties resolve by the lowest id
    whatever the order, as in the reference. Compiled without reference counting (`_nrt=False`:
    it allocates nothing), as `queries.cast_ray_inv`, so a query counts no references.
    """
    ox, oy = origin[0], origin[1]
    ci = min(max(int((px - ox) / cell), 0), nx - 1)
    cj = min(max(int((py - oy) / cell), 0), ny - 1)
    best = np.inf
    best_j = -1
    best_t = 0.0
    r = max(skip[kb + ci * ny + cj], 0)
    while True:
        i0, i1, j0, j1 = ci - r, ci + r, cj - r, cj + r
        ya, yb = max(j0, 0), min(j1, ny - 1)
        # The ring's edge columns, all its rows; then its edge rows, between the edge columns.
        for side in range(2):
            ix = i0 if side == 0 else i1
            if 0 <= ix < nx and not (side == 1 and i1 == i0):
                best, best_j, best_t = _scan_edge(pts, pb, start, items, ib, sb, ny, True, ix, ya, yb, px, py, ox, oy,
                                                  cell, best, best_j, best_t)
        xa, xb = max(i0 + 1, 0), min(i1 - 1, nx - 1)
        for side in range(2 if xa <= xb else 0):
            iy = j0 if side == 0 else j1
            if 0 <= iy < ny and not (side == 1 and j1 == j0):
                best, best_j, best_t = _scan_edge(pts, pb, start, items, ib, sb, ny, False, iy, xa, xb, px, py, ox, oy,
                                                  cell, best, best_j, best_t)
        # Unscanned segments lie in unscanned cells: at least `gap` away from p (as the reference).
        gap = np.inf
        if i0 > 0:
            gap = min(gap, px - (ox + i0 * cell))
        if i1 < nx - 1:
            gap = min(gap, ox + (i1 + 1) * cell - px)
        if j0 > 0:
            gap = min(gap, py - (oy + j0 * cell))
        if j1 < ny - 1:
            gap = min(gap, oy + (j1 + 1) * cell - py)
        if gap == np.inf or (best_j >= 0 and gap > 0 and gap * gap >= best):
            return best_j, best_t, best
        r += 1


@nb.njit(cache=True, inline="always")
def bank_nearest(bank, b, x, y):
    """The wall point of slot b nearest to (x, y): (segment j, its parameter t, the squared distance,
    the side of the wall (x, y) is on (`queries.side_sign`), the point qx, qy), by
    `nearest_segment_pruned`."""
    s = bank.slot_row[b]
    pb = s * bank.point_stride
    j, t, d2 = nearest_segment_pruned(bank.points, bank.origin[s], bank.cells[s], bank.shape[s, 0], bank.shape[s, 1],
                                      bank.start, bank.items, x, y, pb, s * bank.start_stride, s * bank.item_stride,
                                      bank.skip, s * bank.skip_stride)
    sign = side_sign(bank.points, pb, bank.n_points[s] - 1, j, t, x, y)
    p = bank.points
    qx = p[pb + j, 0] + t * (p[pb + j + 1, 0] - p[pb + j, 0])
    qy = p[pb + j, 1] + t * (p[pb + j + 1, 1] - p[pb + j, 1])
    return j, t, d2, sign, qx, qy


@nb.njit(cache=True, inline="always")
def bank_clearance(bank, b, x, y, reach):
    """As queries.signed_distance for one query: signed distance to the wall, capped at +-reach."""
    _, _, d2, sign, _, _ = bank_nearest(bank, b, x, y)
    return sign * min(np.sqrt(d2), reach)
