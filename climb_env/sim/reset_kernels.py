"""Numba kernels of a reset (`ClimbCore.reset`): the climber's air normals along its whole
trajectory, and the UAVs' start positions. Per environment, but every reset of a batch of
1,024 environments pays them, so they are kernels too.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from climb_env.geometry.bank_queries import bank_clearance
from climb_env.geometry.wall import Wall



@nb.njit(cache=True, inline="always")
def _point_at(cum, pts, seg, seg_len, s, i):
    """As Wall.point_at for one arc length (clamped to [0, length]), and its segment index.

    The segment is found by walking from segment i (the previous query's): the arc lengths
    of a trajectory change by little from one step to the next. The walk ends where
    searchsorted(cum, s, "right") - 1, clamped to the segments, would.
    """
    s = min(max(s, 0.0), cum[-1])
    last = pts.shape[0] - 2
    i = min(max(i, 0), last)
    while i < last and cum[i + 1] <= s:
        i += 1
    while i > 0 and cum[i] > s:
        i -= 1
    t = (s - cum[i]) / seg_len[i]
    return pts[i, 0] + t * seg[i, 0], pts[i, 1] + t * seg[i, 1], i


@nb.njit(cache=True)
def _air_normals(cum, pts, seg, seg_len, s, half_chord, out):
    ia = ib = 0
    for k in range(s.shape[0]):
        ax, ay, ia = _point_at(cum, pts, seg, seg_len, s[k] + half_chord, ia)
        bx, by, ib = _point_at(cum, pts, seg, seg_len, s[k] - half_chord, ib)
        cx, cy = ax - bx, ay - by
        n = max(np.sqrt(cx * cx + cy * cy), 1e-12)
        out[k, 0] = -(cy / n)
        out[k, 1] = cx / n


def air_normals(wall: Wall, s: np.ndarray, half_chord: float) -> np.ndarray:
    """(T, 2) unit normals into the air (SPEC §1: air on the left) at arc lengths s, from the chord
    W(s + half_chord) - W(s - half_chord); numpy reference: `sim.reference.air_normals`."""
    out = np.empty((len(s), 2))
    _air_normals(wall.cumulative_length, wall.points, wall.segment_vectors, wall.segment_lengths,
                 np.ascontiguousarray(s, dtype=np.float64), float(half_chord), out)
    return out


@nb.njit(cache=True)
def _spaced_clear(bank, slot, points, n, min_gap, min_clearance, reach, out):
    count = 0
    for k in range(points.shape[0]):
        ok = True
        for j in range(count):
            if np.hypot(points[k, 0] - points[out[j], 0], points[k, 1] - points[out[j], 1]) < min_gap:
                ok = False
                break
        # The clearance (the costly test) only for a point the spacing keeps.
        if ok and bank_clearance(bank, slot, points[k, 0], points[k, 1], reach) > min_clearance:
            out[count] = k
            count += 1
            if count == n:
                break
    return count


def spaced_clear_points(bank: tuple, slot: int, points: np.ndarray, n: int, min_gap: float,
                        min_clearance: float, reach: float) -> np.ndarray:
    """Up to n of the (K, 2) points, in order, each kept if its clearance from the wall of
    environment `slot` exceeds `min_clearance` and it is >= min_gap from all kept before it (the
    UAVs' start positions: in the air, da + margin apart). `bank` is `WallBank.arrays()`."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    out = np.empty(n, np.int64)
    count = _spaced_clear(bank, int(slot), pts, int(n), float(min_gap), float(min_clearance), float(reach), out)
    return pts[out[:count]]
