"""The safety filter's projection (`climb_env.sim.safety`): the nearest point of a convex polygon
{u : G u <= h} in the plane, bounded by a regular octagon, in closed form.

The polygon is built by clipping the octagon with every other row (Sutherland-Hodgman), and the
projection is the nearest point of its boundary: exact, in a bounded number of operations, with no
iteration to converge.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

#: Facets of the speed and acceleration octagons.
OCTAGON = 8
#: An octagon of apothem a lies inside the disc of radius a / cos(pi / 8).
OCTAGON_STRETCH = 1.0 / math.cos(math.pi / OCTAGON)
#: The outward normals of the speed octagon's facets, at angles 2 pi f / 8 (tables: numba reads them
#: as constants, so no row costs a cosine).
FACETS = np.array([[math.cos(2.0 * math.pi * f / OCTAGON), math.sin(2.0 * math.pi * f / OCTAGON)]
                   for f in range(OCTAGON)])
#: The acceleration octagon's, at 2 pi (f + 1/2) / 8 (its vertices point where the speed octagon's facets do).
HALF_FACETS = np.array([[math.cos(2.0 * math.pi * (f + 0.5) / OCTAGON), math.sin(2.0 * math.pi * (f + 0.5) / OCTAGON)]
                        for f in range(OCTAGON)])


@nb.njit(cache=True, inline="always")
def _clip(poly, src, n, gx, gy, h):
    """The polygon in rows src, src + 1 of `poly` (x, y; :n) cut to g . u <= h into the other two
    rows; returns its vertex count."""
    dst = 2 - src
    m = 0
    for e in range(n):
        ax, ay = poly[src, e], poly[src + 1, e]
        f = e + 1 if e + 1 < n else 0
        bx, by = poly[src, f], poly[src + 1, f]
        fa = gx * ax + gy * ay - h
        fb = gx * bx + gy * by - h
        if fa <= 0.0:
            poly[dst, m], poly[dst + 1, m] = ax, ay
            m += 1
        if (fa <= 0.0) != (fb <= 0.0):
            w = fa / (fa - fb)
            poly[dst, m], poly[dst + 1, m] = ax + w * (bx - ax), ay + w * (by - ay)
            m += 1
    return m


@nb.njit(cache=True, inline="always")
def _nearest_on_boundary(poly, src, n, ux, uy):
    """The nearest point to (ux, uy) of the boundary of the polygon in rows src, src + 1 of `poly`
    (x, y; :n). Each edge's
    candidate is its start vertex or the foot of the perpendicular (its end vertex is the next edge's
    start); the foot's squared distance, cross^2 / |e|^2, is compared without the division."""
    best, bx, by = np.inf, poly[src, 0], poly[src + 1, 0]
    for e in range(n):
        ax, ay = poly[src, e], poly[src + 1, e]
        f = e + 1 if e + 1 < n else 0
        ex, ey = poly[src, f] - ax, poly[src + 1, f] - ay
        ee = ex * ex + ey * ey
        rx, ry = ux - ax, uy - ay
        dot = rx * ex + ry * ey
        if dot <= 0.0 or ee == 0.0:
            d2 = rx * rx + ry * ry
            if d2 < best:
                best, bx, by = d2, ax, ay
        elif dot < ee:
            cross = rx * ey - ry * ex
            if cross * cross < best * ee:
                w = dot / ee
                best, bx, by = cross * cross / ee, ax + w * ex, ay + w * ey
    return bx, by


#: Half a facet's length over the apothem.
HALF_FACET = math.tan(math.pi / OCTAGON)


@nb.njit(cache=True, inline="always")
def onto_octagon(ux, uy, apothem, normals=FACETS):
    """The nearest point to (ux, uy), outside it, of the regular octagon of `apothem` around the
    origin with facet normals `normals` (FACETS: the speed octagon), in closed form: outside a
    regular polygon a point is nearest to the facet f that maximises g_f . u (its strip: the foot of
    the perpendicular) or to one of that facet's ends (a vertex's wedge lies between its two facets'
    normals), so the answer is the foot on f's line with its tangential coordinate clipped to the facet."""
    f, top = 0, -np.inf
    for e in range(OCTAGON):
        along = normals[e, 0] * ux + normals[e, 1] * uy
        if along > top:
            f, top = e, along
    gx, gy = normals[f, 0], normals[f, 1]
    half = apothem * HALF_FACET
    side = min(max(gx * uy - gy * ux, -half), half)  # along the tangent (-gy, gx)
    return apothem * gx - side * gy, apothem * gy + side * gx


@nb.njit(cache=True, inline="always")
def breaks(G, H, lo, hi, ux, uy):
    """Some row in lo..hi-1 is broken by (ux, uy)."""
    for r in range(lo, hi):
        if G[r, 0] * ux + G[r, 1] * uy > H[r]:
            return True
    return False


@nb.njit(cache=True, inline="always")
def _clip_rows(poly, src, n, G, H, lo, hi, cx, cy, radius):
    """The polygon in rows src, src + 1 of `poly` (:n) clipped by the rows lo..hi-1 that can cut the
    disc (cx, cy, radius) (every row with radius inf), ping-ponging between its row pairs 0, 1 and
    2, 3: (n, the pair holding the result), n = 0 once it is empty. Rows, not views of them: an
    array variable reassigned in a loop costs numba two atomic reference counts each time."""
    for r in range(lo, hi):
        if G[r, 0] * cx + G[r, 1] * cy + radius <= H[r]:
            continue
        n = _clip(poly, src, n, G[r, 0], G[r, 1], H[r])
        src = 2 - src
        if n == 0:
            break
    return n, src


@nb.njit(cache=True, inline="always")
def project(G, H, m, ux, uy, poly, first=0, cx=0.0, cy=0.0, radius=np.inf, octagon_first=False):
    """The nearest point to (ux, uy), outside it, of {u : G u <= H} (rows :m, the first OCTAGON the
    speed octagon, which bounds it): (x, y, feasible). `poly` (4, >= m + OCTAGON) is scratch space.

    With `first`: rows first..m-1 are clipped first, and they bound a disc (cx, cy, radius) (the
    acceleration octagon); a later row g . u <= h with g . c + radius <= h holds on all of the disc,
    cuts nothing, and is skipped. If the rows first..m-1 are the octagon of `HALF_FACETS` normals
    circumscribed by that disc (`octagon_first`), the nearest point of that octagon alone is the
    answer when it meets every other row (C lies in the octagon); else the polygon starts as that
    octagon instead of being clipped to it, and every other row, the speed octagon's too, is
    clipped only if it cuts the disc."""
    if octagon_first and first >= OCTAGON:
        apothem = radius / OCTAGON_STRETCH
        if breaks(G, H, first, m, ux, uy):  # u outside the octagon: its nearest point may do
            bx, by = onto_octagon(ux - cx, uy - cy, apothem, HALF_FACETS)
            bx, by = bx + cx, by + cy
            if not breaks(G, H, 0, first, bx, by):
                return bx, by, True
        for f in range(OCTAGON):  # its vertices, between facets f - 1 and f, point along FACETS[f]
            poly[0, f], poly[1, f] = cx + radius * FACETS[f, 0], cy + radius * FACETS[f, 1]
        n, src = _clip_rows(poly, 0, OCTAGON, G, H, 0, first, cx, cy, radius)
    else:
        corner = H[0] * OCTAGON_STRETCH
        for f in range(OCTAGON):  # the speed octagon's vertices, between facets f and f + 1
            poly[0, f], poly[1, f] = corner * HALF_FACETS[f, 0], corner * HALF_FACETS[f, 1]
        lo = max(OCTAGON, first)
        n, src = _clip_rows(poly, 0, OCTAGON, G, H, lo, m, cx, cy, np.inf)
        if n:
            n, src = _clip_rows(poly, src, n, G, H, OCTAGON, lo, cx, cy, radius)
    if n == 0:
        return ux, uy, False
    bx, by = _nearest_on_boundary(poly, src, n, ux, uy)
    return bx, by, True
