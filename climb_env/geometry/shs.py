"""The safe hovering space (SHS) around the climber, eqs. 1-4 (SPEC §3).

Two implementations of the same sweep:

- `compute_shs`, the fast one (a numba kernel, O(vertices within the radius)),
  called every control step;
- `reference.compute_shs` (in `climb_env/geometry/reference.py`), a readable pure-numpy
  transcription of SPEC §3 that unwraps the sight angle along the WHOLE wall
  and tests every candidate's visibility by brute force, O(m + n^2); the tests
  compare the two.

Conventions shared by both:

- "W" is the polyline: its vertices within the radius plus the points where
  its segments cross the circle |p - c| = l (the angle along a segment is
  monotone, so these points make the sweep exact for the continuous wall
  rather than for its sampling).
- "the open segment (c, v) meets no wall segment" is read as: no proper
  crossing (a contact at a vertex or along a collinear stretch of the wall
  does not hide v; a wall running along the sight line, such as a straight
  wall, hides nothing).
- The climber is snapped to its projection on the wall, and onto a vertex
  when it lies within `VERTEX_SNAP` of one; at a vertex the tangent u_t is the
  incoming direction (the result does not depend on it, SPEC §3.5, and the
  reference takes any tangent between incoming and outgoing to show it).
- A wall that ends at the climber: the missing side has beta = 0 and its edge
  along -u_t (resp. u_t), as if the wall went on straight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from climb_env.geometry.segment_grid import nearest_segment, segments_within
from climb_env.geometry.wall import ON_WALL_TOLERANCE, Wall, as_wall

#: A climber closer than this (m) to a vertex is taken to stand on it.
VERTEX_SNAP = 1e-9
#: Relative tolerance of the side tests in the visibility check (|cross| / (|cv| |ab|)).
CROSS_EPS = 1e-9


@dataclass(frozen=True)
class SHS:
    """The sector of free air around the climber, and its radius (eq. 1).

    Angles inside the sector are measured clockwise from `a0 - climber`
    towards `a_end - climber`, through the air (SPEC §1).
    """

    climber: np.ndarray  #: (2,) the climber's position c
    radius: float  #: l, the SHS's outer radius
    alpha: float  #: alpha_{n+1}, the sector's angle in [0, 2 pi); 0 when empty
    a0: np.ndarray  #: (2,) the sector's edge on the V^r side, |a0 - c| = radius (eq. 2)
    a_end: np.ndarray  #: (2,) a_{n+1}, the edge on the V^l side, |a_end - c| = radius
    v_r: np.ndarray  #: (2,) the visible V^r point of largest sight angle (eq. 3)
    v_l: np.ndarray  #: (2,) the visible V^l point of largest sight angle
    empty: bool  #: True when there is no free sector (alpha <= 0)


# Layout of the kernel's output vector.
OUT_STATUS, OUT_ALPHA, OUT_C, OUT_A0, OUT_AE, OUT_VR, OUT_VL = 0, 1, slice(2, 4), slice(4, 6), slice(6, 8), slice(8, 10), slice(10, 12)
OUT_LEN = 12
STATUS_OK, STATUS_OFF_WALL = 0.0, 1.0


def check_inputs(wall: Wall | np.ndarray, climber: np.ndarray, radius: float) -> tuple[Wall, np.ndarray, float]:
    try:
        w = as_wall(wall)
    except ValueError as exc:
        raise ValueError(f"wall: {exc}") from None
    try:
        r = float(radius)
    except (TypeError, ValueError):
        raise ValueError(f"radius must be a finite number > 0, got {radius!r}") from None
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"radius must be a finite number > 0, got {radius!r}")
    c = np.asarray(climber, dtype=np.float64)
    if c.shape != (2,) or not np.isfinite(c).all():
        raise ValueError(f"climber must be a finite (2,) point, got {climber!r}")
    return w, c, r


def off_wall(c: np.ndarray, distance: float) -> ValueError:
    return ValueError(
        f"climber {c.tolist()} is {distance:.3g} m from the wall (more than {ON_WALL_TOLERANCE:g} m): not on it"
    )


def shs_from_output(out: np.ndarray, radius: float) -> SHS:
    alpha = float(out[OUT_ALPHA])
    empty = not alpha > 0
    return SHS(
        climber=out[OUT_C].copy(), radius=radius, alpha=0.0 if empty else alpha,
        a0=out[OUT_A0].copy(), a_end=out[OUT_AE].copy(), v_r=out[OUT_VR].copy(), v_l=out[OUT_VL].copy(), empty=empty,
    )


# ------------------------------------------------------------------ fast sweep
@nb.njit(cache=True, inline="always")
def _clip(px, py, qx, qy, cx, cy, r2):
    """Parameters [t0, t1] of segment p->q inside the disk |x - c|^2 <= r2 (t0 > t1: none)."""
    ux, uy = px - cx, py - cy
    dx, dy = qx - px, qy - py
    a = dx * dx + dy * dy
    b = ux * dx + uy * dy
    cc = ux * ux + uy * uy - r2
    p_in = cc <= 0.0
    q_in = (qx - cx) ** 2 + (qy - cy) ** 2 <= r2
    if p_in and q_in:
        return 0.0, 1.0
    disc = b * b - a * cc
    if disc < 0.0:
        return 1.0, 0.0
    s = np.sqrt(disc)
    t0 = 0.0 if p_in else (-b - s) / a
    t1 = 1.0 if q_in else (-b + s) / a
    if t1 < 0.0 or t0 > 1.0 or t0 > t1:
        return 1.0, 0.0
    return max(t0, 0.0), min(t1, 1.0)


@nb.njit(cache=True)
def _walk(pts, cx, cy, r2, sgn, j, c_first, cont_j, cont_full, xs, ys, bs, n):
    """Add the in-disk part of segment j (walked forwards if sgn > 0) to the point list.

    The sight angle is accumulated by the principal angle between consecutive
    points as seen from c: exact along the wall, and across a gap (the wall left
    the disk and came back) it carries the angle by the shorter arc, which is
    right unless the excursion outside the disk winds more than half a turn
    around the climber. Returns (n, entered, full, gap).
    """
    if sgn > 0:
        px, py, qx, qy = pts[j, 0], pts[j, 1], pts[j + 1, 0], pts[j + 1, 1]
    else:
        px, py, qx, qy = pts[j + 1, 0], pts[j + 1, 1], pts[j, 0], pts[j, 1]
    if c_first:
        px, py = cx, cy
    t0, t1 = _clip(px, py, qx, qy, cx, cy, r2)
    if t0 > t1:
        return n, False, False, False
    gap = False
    if not c_first and not (cont_j and cont_full and t0 == 0.0):
        ex, ey = px + t0 * (qx - px), py + t0 * (qy - py)
        gap = n > 0
        n = _push(xs, ys, bs, n, ex, ey, cx, cy, sgn)
    xx = qx if t1 == 1.0 else px + t1 * (qx - px)
    xy = qy if t1 == 1.0 else py + t1 * (qy - py)
    if c_first:
        xs[n], ys[n], bs[n] = xx, xy, sgn * _diamond(xx - cx, xy - cy)
        n += 1
    else:
        n = _push(xs, ys, bs, n, xx, xy, cx, cy, sgn)
    return n, True, t1 == 1.0, gap


@nb.njit(cache=True, inline="always")
def _diamond(x, y):
    """A pseudo-angle in [0, 4), increasing with atan2(y, x) mod 2 pi; one division, no atan2."""
    if y >= 0.0:
        return y / (x + y) if x >= 0.0 else 1.0 - x / (y - x)
    return 2.0 - y / (-x - y) if x < 0.0 else 3.0 + x / (x - y)


@nb.njit(cache=True, inline="always")
def _push(xs, ys, bs, n, x, y, cx, cy, sgn):
    """Append a point with its unwrapped order key sgn * (4 w + diamond angle), w the winding count.

    Consecutive points are less than pi apart as seen from c, i.e. less than 2
    in pseudo-angle, so a jump of more than 2 is a crossing of the branch cut.
    The key orders points as the sight angle does; atan2 is left to the winner.
    """
    u_old = sgn * bs[n - 1]
    w = np.floor(u_old / 4.0)
    dp = _diamond(x - cx, y - cy) - (u_old - 4.0 * w)
    if dp < -2.0:
        w += 1.0
    elif dp > 2.0:
        w -= 1.0
    xs[n], ys[n] = x, y
    bs[n] = sgn * (4.0 * w + _diamond(x - cx, y - cy))
    return n + 1


@nb.njit(cache=True)
def _unwrapped(xs, ys, bs, i, cx, cy, sgn):
    """Point i's absolute unwrapped angle 2 pi w + theta, theta on the branch of its pseudo-angle."""
    u = sgn * bs[i]
    w = np.floor(u / 4.0)
    p = u - 4.0 * w
    t = np.arctan2(ys[i] - cy, xs[i] - cx)
    if t < 0.0:
        t += 2.0 * np.pi
    if p < 1.0 and t > 1.5 * np.pi:  # round-off put atan2 and the pseudo-angle across the cut
        t -= 2.0 * np.pi
    elif p > 3.0 and t < 0.5 * np.pi:
        t += 2.0 * np.pi
    return 2.0 * np.pi * w + t


@nb.njit(cache=True)
def _sight_angle(xs, ys, bs, k, cx, cy, sgn, beta0):
    """The sight angle of point k: beta0 (the first point's) plus the unwrapped turn to it."""
    return beta0 + sgn * (_unwrapped(xs, ys, bs, k, cx, cy, sgn) - _unwrapped(xs, ys, bs, 0, cx, cy, sgn))


@nb.njit(cache=True)
def _first_piece(pts, cx, cy, r2, sgn, j_first, xs, ys, bs):
    """Walk the piece of wall through c (sgn=+1: V^l, forwards; -1: V^r, backwards) without the grid.

    Returns (n points, first segment not entered, whether the last ended at its vertex, gap).
    """
    nseg = pts.shape[0] - 1
    n = 0
    j = j_first
    full = True
    gap = False
    while 0 <= j < nseg:
        n, entered, full, g = _walk(pts, cx, cy, r2, sgn, j, j == j_first, True, full, xs, ys, bs, n)
        if not entered:
            break
        gap |= g
        j += sgn
    return n, j, full, gap


@nb.njit(cache=True)
def _extras(pts, cx, cy, r2, sgn, j_end, full, near, n_near, xs, ys, bs, n):
    """Add the segments beyond the first piece that re-enter the disk, in walking order. Returns (n, any)."""
    m = 0
    extra = np.empty(n_near, np.int64)
    for k in range(n_near):
        if (near[k] - j_end) * sgn > 0:
            extra[m] = near[k]
            m += 1
    extra = np.sort(extra[:m])
    if sgn < 0:
        extra = extra[::-1]
    prev = j_end
    for k in range(m):
        jj = extra[k]
        n, _, full, _ = _walk(pts, cx, cy, r2, sgn, jj, False, jj == prev + sgn, full, xs, ys, bs, n)
        prev = jj
    return n, m > 0


@nb.njit(cache=True)
def _visible(pts, near, n_near, lo, hi, cx, cy, vx, vy):
    """No wall segment near c (the `near` list and segments lo..hi) properly crosses the open segment (c, v)."""
    for k in range(n_near + max(hi - lo + 1, 0)):
        j = near[k] if k < n_near else lo + k - n_near
        ax, ay, bx, by = pts[j, 0], pts[j, 1], pts[j + 1, 0], pts[j + 1, 1]
        d1 = (vx - cx) * (ay - cy) - (vy - cy) * (ax - cx)
        d2 = (vx - cx) * (by - cy) - (vy - cy) * (bx - cx)
        d3 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        d4 = (bx - ax) * (vy - ay) - (by - ay) * (vx - ax)
        # Round-off puts c and v (which lie on wall segments) a hair off their own
        # segments: a side test within CROSS_EPS of zero counts as a contact.
        lv = np.hypot(vx - cx, vy - cy)
        ls = np.hypot(bx - ax, by - ay)
        e = CROSS_EPS * lv * ls
        if ((d1 > e and d2 < -e) or (d1 < -e and d2 > e)) and ((d3 > e and d4 < -e) or (d3 < -e and d4 > e)):
            return False
    return True


@nb.njit(cache=True)
def _best(n, bs):
    k = 0
    for i in range(1, n):
        if bs[i] > bs[k]:
            k = i
    return k


@nb.njit(cache=True)
def _best_visible(pts, near, n_near, lo, hi, cx, cy, xs, ys, bs, n):
    order = np.argsort(-bs[:n])
    for i in order:
        if _visible(pts, near, n_near, lo, hi, cx, cy, xs[i], ys[i]):
            return i
    return order[0]


@nb.njit(cache=True)
def shs_kernel(pts, origin, cell, nx, ny, start, items, stamp, near, buf, cx, cy, radius, out):
    """The sweep of SPEC §3 (eqs. 2-4) around c; fills `out` (layout OUT_STATUS..OUT_VL)."""
    nseg = pts.shape[0] - 1
    i, t, d2 = nearest_segment(pts, origin, cell, nx, ny, start, items, cx, cy)
    if d2 > 1e-12:  # ON_WALL_TOLERANCE squared
        out[OUT_STATUS] = STATUS_OFF_WALL
        out[OUT_ALPHA] = np.sqrt(d2)
        return
    vx, vy = pts[i + 1, 0] - pts[i, 0], pts[i + 1, 1] - pts[i, 1]
    cx, cy = pts[i, 0] + t * vx, pts[i, 1] + t * vy
    vertex = -1
    if np.hypot(cx - pts[i, 0], cy - pts[i, 1]) <= VERTEX_SNAP:
        vertex = i
    elif np.hypot(cx - pts[i + 1, 0], cy - pts[i + 1, 1]) <= VERTEX_SNAP:
        vertex = i + 1
    if vertex >= 0:
        cx, cy = pts[vertex, 0], pts[vertex, 1]
    # First segment of each side, the tangent u_t, and the first points' angles.
    beta_l0 = 0.0
    if vertex < 0:
        jl, jr = i, i
    else:
        jl, jr = vertex, vertex - 1
        if 0 < vertex < nseg:
            # u_t = incoming: the first V^l point sits at the corner's turn angle.
            ix, iy = pts[vertex, 0] - pts[vertex - 1, 0], pts[vertex, 1] - pts[vertex - 1, 1]
            ox, oy = pts[vertex + 1, 0] - cx, pts[vertex + 1, 1] - cy
            beta_l0 = np.arctan2(ix * oy - iy * ox, ix * ox + iy * oy)
    if jr >= 0:
        ux, uy = pts[jr + 1, 0] - pts[jr, 0], pts[jr + 1, 1] - pts[jr, 1]
    else:
        ux, uy = pts[1, 0] - pts[0, 0], pts[1, 1] - pts[0, 1]
    un = np.hypot(ux, uy)
    ux, uy = ux / un, uy / un
    r2 = radius * radius
    xl, yl, bl, xr, yr, br = buf[0], buf[1], buf[2], buf[3], buf[4], buf[5]
    nl, jl_end, full_l, gl = _first_piece(pts, cx, cy, r2, 1, jl, xl, yl, bl) if jl < nseg else (0, nseg, True, False)
    nr, jr_end, full_r, gr = _first_piece(pts, cx, cy, r2, -1, jr, xr, yr, br) if jr >= 0 else (0, -1, True, False)
    # The grid only has to find the wall re-entering the disk: the pieces through
    # c (segments jr_end+1 .. jl_end-1) are skipped before any distance test.
    lo, hi = jr_end + 1, jl_end - 1
    n_near = segments_within(pts, origin, cell, nx, ny, start, items, cx, cy, radius, stamp, near, lo, hi)
    if jl < nseg:
        nl, g = _extras(pts, cx, cy, r2, 1, jl_end, full_l, near, n_near, xl, yl, bl, nl)
        gl |= g
    if jr >= 0:
        nr, g = _extras(pts, cx, cy, r2, -1, jr_end, full_r, near, n_near, xr, yr, br, nr)
        gr |= g
    kl = _best(nl, bl) if nl > 0 else -1
    kr = _best(nr, br) if nr > 0 else -1
    beta_l = _sight_angle(xl, yl, bl, kl, cx, cy, 1.0, beta_l0) if kl >= 0 else 0.0
    beta_r = _sight_angle(xr, yr, br, kr, cx, cy, -1.0, 0.0) if kr >= 0 else 0.0
    alpha = np.pi - beta_l - beta_r
    # alpha > 0 from the maxima over all points implies both maxima are visible;
    # alpha <= 0 with a single piece per side implies the visible maxima give
    # alpha <= 0 too. Only re-entering wall needs the explicit visibility test.
    if alpha <= 0.0 and (gl or gr):
        if nl > 0:
            kl = _best_visible(pts, near, n_near, lo, hi, cx, cy, xl, yl, bl, nl)
            beta_l = _sight_angle(xl, yl, bl, kl, cx, cy, 1.0, beta_l0)
        if nr > 0:
            kr = _best_visible(pts, near, n_near, lo, hi, cx, cy, xr, yr, br, nr)
            beta_r = _sight_angle(xr, yr, br, kr, cx, cy, -1.0, 0.0)
        alpha = np.pi - beta_l - beta_r
    vlx, vly = (xl[kl], yl[kl]) if kl >= 0 else (cx + radius * ux, cy + radius * uy)
    vrx, vry = (xr[kr], yr[kr]) if kr >= 0 else (cx - radius * ux, cy - radius * uy)
    out[OUT_STATUS] = STATUS_OK
    out[OUT_ALPHA] = alpha
    out[2], out[3] = cx, cy
    s = radius / np.hypot(vrx - cx, vry - cy)
    out[4], out[5] = cx + s * (vrx - cx), cy + s * (vry - cy)
    s = radius / np.hypot(vlx - cx, vly - cy)
    out[6], out[7] = cx + s * (vlx - cx), cy + s * (vly - cy)
    out[8], out[9], out[10], out[11] = vrx, vry, vlx, vly


def compute_shs(wall: Wall | np.ndarray, climber: np.ndarray, radius: float) -> SHS:
    """The safe hovering space of radius `radius` around `climber` on `wall` (eqs. 1-4, SPEC §3).

    Viewshed V(c) within the radius, sight angles unwrapped along the wall,
    v_r / v_l of largest angle (eq. 3), edges a0 / a_{n+1} (eq. 2) and
    alpha = pi - beta_r - beta_l; an empty SHS (alpha reported as 0) when
    alpha <= 0. Cost O(vertices within the radius) on a prepared `Wall`.

    Raises:
        ValueError: naming `wall`, `climber` (not finite, or farther than 1e-6 m
            from the wall) or `radius` (not finite or <= 0).
    """
    w, c, r = check_inputs(wall, climber, radius)
    g = w.grid
    out = np.empty(OUT_LEN)
    shs_kernel(w.points, g.origin, g.cell, g.shape[0], g.shape[1], g.start, g.items, w._stamp, w._near_buf,
                w._sweep_buf, c[0], c[1], r, out)
    if out[OUT_STATUS] == STATUS_OFF_WALL:
        raise off_wall(c, float(out[OUT_ALPHA]))
    return shs_from_output(out, r)
