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


@nb.njit(cache=True)
def _clip(px, py, n, gx, gy, h, qx, qy):
    """The polygon (px, py)[:n] cut to g . u <= h into (qx, qy); returns its vertex count."""
    m = 0
    for e in range(n):
        ax, ay = px[e], py[e]
        f = e + 1 if e + 1 < n else 0
        bx, by = px[f], py[f]
        fa = gx * ax + gy * ay - h
        fb = gx * bx + gy * by - h
        if fa <= 0.0:
            qx[m], qy[m] = ax, ay
            m += 1
        if (fa <= 0.0) != (fb <= 0.0):
            w = fa / (fa - fb)
            qx[m], qy[m] = ax + w * (bx - ax), ay + w * (by - ay)
            m += 1
    return m


@nb.njit(cache=True, inline="always")
def _nearest_on_boundary(px, py, n, ux, uy):
    """The nearest point to (ux, uy) of the boundary of the polygon (px, py)[:n]."""
    best, bx, by = np.inf, px[0], py[0]
    for e in range(n):
        ax, ay = px[e], py[e]
        f = e + 1 if e + 1 < n else 0
        ex, ey = px[f] - ax, py[f] - ay
        ee = ex * ex + ey * ey
        w = 0.0 if ee == 0.0 else min(max(((ux - ax) * ex + (uy - ay) * ey) / ee, 0.0), 1.0)
        cx, cy = ax + w * ex, ay + w * ey
        d2 = (cx - ux) ** 2 + (cy - uy) ** 2
        if d2 < best:
            best, bx, by = d2, cx, cy
    return bx, by


@nb.njit(cache=True, inline="always")
def _disc_in_speed_octagon(cx, cy, radius, apothem):
    """The disc (cx, cy, radius) lies inside the speed octagon of `apothem` (every facet holds on it)."""
    for f in range(OCTAGON):
        if FACETS[f, 0] * cx + FACETS[f, 1] * cy + radius > apothem:
            return False
    return True


@nb.njit(cache=True)
def project(G, H, m, ux, uy, poly, first=0, cx=0.0, cy=0.0, radius=np.inf, octagon_first=False):
    """The nearest point to (ux, uy), outside it, of {u : G u <= H} (rows :m, the first OCTAGON the
    speed octagon, which bounds it): (x, y, feasible). `poly` (4, >= m + OCTAGON) is scratch space.

    With `first`: rows first..m-1 are clipped first, and they bound a disc (cx, cy, radius) (the
    acceleration octagon); a later row g . u <= h with g . c + radius <= h holds on all of the disc,
    cuts nothing, and is skipped. If the rows first..m-1 are the octagon of `HALF_FACETS` normals
    circumscribed by that disc (`octagon_first`) and the disc lies inside the speed octagon, the
    polygon starts as that octagon (the intersection of the two) instead of being clipped to it."""
    px, py, qx, qy = poly[0], poly[1], poly[2], poly[3]
    n = OCTAGON
    lo = max(OCTAGON, first)
    if octagon_first and first >= OCTAGON and _disc_in_speed_octagon(cx, cy, radius, H[0]):
        for f in range(OCTAGON):  # its vertices, between facets f - 1 and f, point along FACETS[f]
            px[f], py[f] = cx + radius * FACETS[f, 0], cy + radius * FACETS[f, 1]
        start = m  # rows lo..m-1 are the polygon already: only OCTAGON..lo-1 are left
    else:
        corner = H[0] * OCTAGON_STRETCH
        for f in range(OCTAGON):  # the speed octagon's vertices, between facets f and f + 1
            px[f], py[f] = corner * HALF_FACETS[f, 0], corner * HALF_FACETS[f, 1]
        start = lo
    for a in range(start, m + lo - OCTAGON):
        r = a if a < m else a - m + OCTAGON  # rows lo..m-1, then OCTAGON..lo-1
        if a >= m and G[r, 0] * cx + G[r, 1] * cy + radius <= H[r]:
            continue
        n = _clip(px, py, n, G[r, 0], G[r, 1], H[r], qx, qy)
        px, py, qx, qy = qx, qy, px, py
        if n == 0:
            return ux, uy, False
    bx, by = _nearest_on_boundary(px, py, n, ux, uy)
    return bx, by, True
