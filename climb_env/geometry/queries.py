"""Batched wall queries on the walls of a `WallBank` (SPEC §1-3 geometry): ray casts, sight
lines, signed distance (the single-wall grid searches, nearest segment and segments within a
radius, are `segment_grid`'s).

`WallBank` (wall_bank.py) holds the walls of B environments (one grid per
stored wall); `ray_cast`, `segment_blocked` and `signed_distance` answer Q
queries at once, each carrying its slot (environment) index, in parallel numba
kernels.
Side convention (SPEC §1): air to the left of increasing index.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from climb_env.geometry.segment_grid import nearest_segment
from climb_env.geometry.wall_bank import WallBank

#: Below this many queries the kernels run serially: waking numba's thread pool costs more
#: than it saves (and on a loaded machine, milliseconds per call).
PARALLEL_MIN_QUERIES = 512


# ------------------------------------------------------------------ kernels
@nb.njit(cache=True, inline="always")
def _ray_hit(ox, oy, dx, dy, ax, ay, bx, by, t_lo, t_hi):
    """Ray parameter t in [t_lo, t_hi) where o + t d meets segment [a, b], inf if none.

    Division-free rejection (the sign of the denominator folded into the
    comparisons): most tested segments miss.
    """
    ex = bx - ax
    ey = by - ay
    den = dx * ey - dy * ex
    if den == 0.0:
        return np.inf  # parallel: a grazing contact does not stop a ray
    wx = ax - ox
    wy = ay - oy
    nt = wx * ey - wy * ex
    nu = wx * dy - wy * dx
    if den < 0.0:
        den, nt, nu = -den, -nt, -nu
    if nu < 0.0 or nu > den or nt < t_lo * den or nt >= t_hi * den:
        return np.inf
    return nt / den


@nb.njit(cache=True, inline="always")
def _slab(o, d, inv_d, lo, hi, t0, t1):
    """[t0, t1] clipped to where o + t d lies in [lo, hi] along one axis (empty: t0 > t1)."""
    if d != 0.0:
        a = (lo - o) * inv_d
        b = (hi - o) * inv_d
        return max(t0, min(a, b)), min(t1, max(a, b))
    if lo <= o <= hi:
        return t0, t1
    return np.inf, -np.inf


@nb.njit(cache=True, inline="always")
def cast_ray(bank, row, ox, oy, dx, dy, tmax, t_open):
    """First hit t in [t_open, tmax] of the ray o + t d (|d| = 1) through row `row`'s grid of the
    `BankArrays` `bank`, inf if none (`cast_ray_inv` with the direction's reciprocals)."""
    inv_dx = 1.0 / dx if dx != 0.0 else np.inf
    inv_dy = 1.0 / dy if dy != 0.0 else np.inf
    return cast_ray_inv(bank, row, ox, oy, dx, dy, inv_dx, inv_dy, tmax, t_open)


@nb.njit(cache=True, _nrt=False)
def cast_ray_inv(bank, row, ox, oy, dx, dy, inv_dx, inv_dy, tmax, t_open):
    """First hit t in [t_open, tmax] of the ray o + t d (|d| = 1) through row `row`'s grid of the
    `BankArrays` `bank`, inf if none; inv_dx, inv_dy are 1 / dx, 1 / dy (inf for a zero component).

    Amanatides-Woo traversal; stops at the first cell whose exit lies beyond
    the best hit found so far. `t_open` > 0 excludes contacts at the origin.
    Empty space is crossed in jumps: `skip[c]` is the chessboard distance (in
    cells) from cell c to the nearest non-empty cell, so a ray can advance
    (skip - 1) cells' length without missing a segment. The traversal runs on
    multiplications (the reciprocals given, and the cell's): a fixed table of
    sensor directions carries its reciprocals, computed once. The row's blocks are read by offset
    (no view of a row, which numba reference-counts). Compiled without reference counting
    (`_nrt=False`: it allocates nothing), so a call counts no references of its array arguments (with
    them, 4 atomic increments and as many decrements per ray); not inlined: inlined into each of its
    callers' loops it made their compilation several times slower.
    """
    pts, start, items, skip = bank.points, bank.start, bank.items, bank.skip
    pb, sb, ib, kb = row * bank.point_stride, row * bank.start_stride, row * bank.item_stride, row * bank.skip_stride
    gx0, gy0, cell = bank.origin[row, 0], bank.origin[row, 1], bank.cells[row]
    nx, ny = bank.shape[row, 0], bank.shape[row, 1]
    inv_cell = 1.0 / cell
    # Clip the ray to the grid's box (slab method).
    t0, t1 = _slab(ox, dx, inv_dx, gx0, gx0 + nx * cell, 0.0, tmax)
    t0, t1 = _slab(oy, dy, inv_dy, gy0, gy0 + ny * cell, t0, t1)
    if t0 > t1:
        return np.inf
    ix = min(max(int((ox + t0 * dx - gx0) * inv_cell), 0), nx - 1)
    iy = min(max(int((oy + t0 * dy - gy0) * inv_cell), 0), ny - 1)
    step_x = 1 if dx > 0 else -1
    step_y = 1 if dy > 0 else -1
    # Offsets of the next x / y cell boundary from a cell's lower corner, along the ray.
    edge_x = cell if dx > 0 else 0.0
    edge_y = cell if dy > 0 else 0.0
    tmx = (gx0 + ix * cell + edge_x - ox) * inv_dx if dx != 0.0 else np.inf
    tmy = (gy0 + iy * cell + edge_y - oy) * inv_dy if dy != 0.0 else np.inf
    tdx = cell * abs(inv_dx)
    tdy = cell * abs(inv_dy)
    best = np.inf
    t_in = t0
    while True:
        c = ix * ny + iy
        k0 = start[sb + c]
        k1 = start[sb + c + 1]
        if k0 == k1 and skip[kb + c] >= 2:
            t_in += (skip[kb + c] - 1) * cell
            if t_in > t1:
                break
            ix = min(max(int((ox + t_in * dx - gx0) * inv_cell), 0), nx - 1)
            iy = min(max(int((oy + t_in * dy - gy0) * inv_cell), 0), ny - 1)
            if dx != 0.0:
                tmx = (gx0 + ix * cell + edge_x - ox) * inv_dx
            if dy != 0.0:
                tmy = (gy0 + iy * cell + edge_y - oy) * inv_dy
            continue
        for k in range(k0, k1):
            j = pb + items[ib + k]
            t = _ray_hit(ox, oy, dx, dy, pts[j, 0], pts[j, 1], pts[j + 1, 0], pts[j + 1, 1], t_open, min(best, tmax))
            if t < best:
                best = t
        t_exit = min(tmx, tmy)
        if best <= t_exit or t_exit > t1:
            break
        t_in = t_exit
        if tmx < tmy:
            ix += step_x
            tmx += tdx
            if ix < 0 or ix >= nx:
                break
        else:
            iy += step_y
            tmy += tdy
            if iy < 0 or iy >= ny:
                break
    return best if best <= tmax else np.inf


@nb.njit(cache=True, inline="always")
def side_sign(pts, pb, nseg, j, t, px, py):
    """+1 if p is in the air (left) seen from its nearest wall point (segment j, param t), else -1."""
    ax, ay = pts[pb + j, 0], pts[pb + j, 1]
    vx, vy = pts[pb + j + 1, 0] - ax, pts[pb + j + 1, 1] - ay
    s_here = vx * (py - ay) - vy * (px - ax)
    # At an interior vertex the nearest point is a corner: p is in the air when
    # it is left of both lines (inside corner) or of either one (ridge).
    k = -1
    if t <= 0.0 and j > 0:
        k = j - 1
    elif t >= 1.0 and j < nseg - 1:
        k = j + 1
    if k < 0:
        return 1.0 if s_here > 0 else -1.0
    bx, by = pts[pb + k, 0], pts[pb + k, 1]
    wx, wy = pts[pb + k + 1, 0] - bx, pts[pb + k + 1, 1] - by
    s_other = wx * (py - by) - wy * (px - bx)
    d_in_x, d_in_y, d_out_x, d_out_y = (wx, wy, vx, vy) if k < j else (vx, vy, wx, wy)
    turn = d_in_x * d_out_y - d_in_y * d_out_x
    if turn > 0:
        return 1.0 if (s_here > 0 and s_other > 0) else -1.0
    return 1.0 if (s_here > 0 or s_other > 0) else -1.0


@nb.njit(cache=True)
def _first_bad(slots, n_slots, slot_row, a, b, b_nonzero):
    """(code, index) of the first invalid query: 1 slot out of range, 2 empty slot,
    3 / 4 non-finite first / second array, 5 zero vector in the second; (0, -1) if none."""
    for q in range(slots.shape[0]):
        s = slots[q]
        if s < 0 or s >= n_slots:
            return 1, q
        if slot_row[s] < 0:
            return 2, q
        if not (np.isfinite(a[q, 0]) and np.isfinite(a[q, 1])):
            return 3, q
        if b.shape[0] and not (np.isfinite(b[q, 0]) and np.isfinite(b[q, 1])):
            return 4, q
        if b_nonzero and b[q, 0] == 0.0 and b[q, 1] == 0.0:
            return 5, q
    return 0, -1


def check_queries(bank: WallBank, slots: np.ndarray, nonzero_second: bool = False,
                   **arrays: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Validate Q queries in one numba pass; ValueError names the argument and the query."""
    s = np.ascontiguousarray(slots, dtype=np.int64)
    if s.ndim != 1:
        raise ValueError(f"slots must be a 1-D array, got shape {s.shape}")
    names = list(arrays)
    out = []
    for name in names:
        arr = np.ascontiguousarray(arrays[name], dtype=np.float64)
        if arr.shape != (s.size, 2):
            raise ValueError(f"{name} must have shape ({s.size}, 2), got {arr.shape}")
        out.append(arr)
    second = out[1] if len(out) > 1 else np.empty((0, 2))
    code, q = _first_bad(s, bank.n_slots, bank.slot_row, out[0], second, nonzero_second)
    if code == 1:
        raise ValueError(f"slots[{q}] = {s[q]} is not in [0, {bank.n_slots})")
    if code == 2:
        raise ValueError(f"slots[{q}] = {s[q]} is an empty slot (call set_wall first)")
    if code in (3, 4):
        raise ValueError(f"{names[code - 3]}[{q}] is not finite: {out[code - 3][q].tolist()}")
    if code == 5:
        raise ValueError(f"{names[1]}[{q}] is a zero vector")
    return s, out


def check_range(max_range: float) -> float:
    if not (np.isfinite(max_range) and max_range > 0):
        raise ValueError(f"max_range must be finite and > 0, got {max_range}")
    return float(max_range)


@nb.njit(cache=True, parallel=True)
def _ray_cast_kernel(bank, slots, o, d, max_range, out):
    for q in nb.prange(slots.shape[0]):
        s = bank.slot_row[slots[q]]
        n = np.hypot(d[q, 0], d[q, 1])
        t = cast_ray(bank, s, o[q, 0], o[q, 1], d[q, 0] / n, d[q, 1] / n, max_range, 0.0)
        out[q] = min(t, max_range)


# Not cached: it would share its parallel twin's cache key.
_ray_cast_kernel_serial = nb.njit(cache=False)(_ray_cast_kernel.py_func)


def ray_cast(bank: WallBank, slots: np.ndarray, origins: np.ndarray, directions: np.ndarray, max_range: float) -> np.ndarray:
    """(Q,) distance from each origin along its direction to the first wall hit, `max_range` if none.

    Range sensing for the UAVs (the map of SPEC §8 replaced by sensors).
    Directions need not be unit; a zero direction is an error.
    """
    s, (o, d) = check_queries(bank, slots, nonzero_second=True, origins=origins, directions=directions)
    out = np.empty(s.size)
    kernel = _ray_cast_kernel if s.size >= PARALLEL_MIN_QUERIES else _ray_cast_kernel_serial
    kernel(bank.arrays(), s, o, d, check_range(max_range), out)
    return out


@nb.njit(cache=True, parallel=True)
def _blocked_kernel(bank, slots, p, q, out):
    for k in nb.prange(slots.shape[0]):
        s = bank.slot_row[slots[k]]
        dx = q[k, 0] - p[k, 0]
        dy = q[k, 1] - p[k, 1]
        length = np.hypot(dx, dy)
        if length == 0.0:
            out[k] = False
            continue
        t = cast_ray(bank, s, p[k, 0], p[k, 1], dx / length, dy / length, length, 1e-12 * max(length, 1.0))
        out[k] = t < length * (1.0 - 1e-12)


# Not cached: it would share its parallel twin's cache key.
_blocked_kernel_serial = nb.njit(cache=False)(_blocked_kernel.py_func)


def segment_blocked(bank: WallBank, slots: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(Q,) bool: the open segment p-q meets the wall (a blocked sight line; a UAV tunnelling).

    The viewshed test of eq. 1-3 (SPEC §3.1), batched; contacts at p or q do not count.
    """
    s, (pp, qq) = check_queries(bank, slots, p=p, q=q)
    out = np.empty(s.size, np.bool_)
    kernel = _blocked_kernel if s.size >= PARALLEL_MIN_QUERIES else _blocked_kernel_serial
    kernel(bank.arrays(), s, pp, qq, out)
    return out


@nb.njit(cache=True, parallel=True)
def _sdf_kernel(points, n_points, origin, cells, shape, start, items, skip, np_, nc_, ni_, nk_, slot_row, slots, x,
                max_range, out):
    for q in nb.prange(slots.shape[0]):
        s = slot_row[slots[q]]
        j, t, d2 = nearest_segment(points, origin[s], cells[s], shape[s, 0], shape[s, 1], start, items,
                                   x[q, 0], x[q, 1], s * np_, s * nc_, s * ni_, skip, s * nk_)
        sign = side_sign(points, s * np_, n_points[s] - 1, j, t, x[q, 0], x[q, 1])
        out[q] = sign * min(np.sqrt(d2), max_range)


# Not cached: it would share its parallel twin's cache key.
_sdf_kernel_serial = nb.njit(cache=False)(_sdf_kernel.py_func)


def signed_distance(bank: WallBank, slots: np.ndarray, points: np.ndarray, max_range: float) -> np.ndarray:
    """(Q,) distance to the wall, positive in the air (left), negative in the rock, capped at +-max_range.

    Beyond the wall's ends the side is that of the end segment's line. Used for
    the clearance constraints (eqs. 11-14) and collisions.
    """
    s, (x,) = check_queries(bank, slots, points=points)
    out = np.empty(s.size)
    kernel = _sdf_kernel if s.size >= PARALLEL_MIN_QUERIES else _sdf_kernel_serial
    kernel(*bank.arrays(), s, x, check_range(max_range), out)
    return out
