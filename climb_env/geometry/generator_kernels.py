"""Numba kernels of the wall generator (`generator.py`, SPEC §2): the per-point arithmetic of
the roughness pass, each in exactly the operation order of the numpy expression it replaces,
so that a seed gives the same wall bit for bit (tests/geometry/test_wallgen_kernels.py compares each
with its numpy spelling). At ~1,500 points the numpy calls cost more in overhead than in work.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def midpoint_levels(z: np.ndarray, factor: float) -> np.ndarray:
    """Midpoint displacement on 2^L + 1 points from the 2^L + 1 normals `z`, scale x `factor` per level.

    The ends are z[0], z[1]; level by level (step 2^L, ..., 2), the midpoint
    of each pair of known points at distance `step` is their mean plus
    `scale` times the next normal (scale = 1, then x factor = 0.5^H).
    """
    size = z.size - 1
    r = np.empty(size + 1)
    r[0], r[size] = z[0], z[1]
    used, step, scale = 2, size, 1.0
    while step > 1:
        half = step // 2
        for j in range(size // step):
            a = j * step
            r[a + half] = 0.5 * (r[a] + r[a + step]) + scale * z[used + j]
        used += size // step
        scale *= factor
        step = half
    return r


@nb.njit(cache=True)
def linspace(stop: float, num: int) -> np.ndarray:
    """`np.linspace(0.0, stop, num)` for num >= 2 and step = stop / (num - 1) > 0.

    As numpy computes it: j * step + 0.0, and the last point exactly `stop`.
    """
    step = stop / (num - 1)
    out = np.empty(num)
    for j in range(num - 1):
        out[j] = j * step + 0.0
    out[num - 1] = stop
    return out


@nb.njit(cache=True, error_model="numpy")  # x / 0 is inf or nan, as in numpy
def interp(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """`np.interp(x, xp, fp)` for strictly increasing xp, in numpy's arithmetic.

    A nan stays nan; the ends clamp to fp[0] and fp[-1]; a sample on a node takes
    its value; between nodes j and j + 1 it is slope * (x - xp[j]) + fp[j], slope =
    (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]), retried from node j + 1 if that is nan.
    """
    last = xp.size - 1
    out = np.empty(x.size)
    j = 0  # the node at or below x: walked from the previous sample's (x is nearly always sorted)
    for i in range(x.size):
        v = x[i]
        if np.isnan(v):
            out[i] = v
        elif v < xp[0]:
            out[i] = fp[0]
        elif v > xp[last]:
            out[i] = fp[last]
        else:
            while j < last and xp[j + 1] <= v:
                j += 1
            while j > 0 and xp[j] > v:
                j -= 1
            if j == last or xp[j] == v:
                out[i] = fp[j]
            else:
                slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
                out[i] = slope * (v - xp[j]) + fp[j]
                if np.isnan(out[i]):
                    out[i] = slope * (v - xp[j + 1]) + fp[j + 1]
                    if np.isnan(out[i]) and fp[j] == fp[j + 1]:
                        out[i] = fp[j]
    return out


@nb.njit(cache=True)
def arc_length(pts: np.ndarray) -> np.ndarray:
    """Arc length at each vertex: 0, then the running (sequential) sum of the segment lengths."""
    s = np.empty(pts.shape[0])
    s[0] = 0.0
    for i in range(pts.shape[0] - 1):
        s[i + 1] = s[i] + np.hypot(pts[i + 1, 0] - pts[i, 0], pts[i + 1, 1] - pts[i, 1])
    return s


@nb.njit(cache=True, error_model="numpy")  # x / 0 is inf or nan, as in numpy
def unit_tangents(pts: np.ndarray) -> np.ndarray:
    """Unit tangents of m >= 2 points: `np.gradient` along the polyline (central differences,
    one-sided at the ends), each divided by its length."""
    m = pts.shape[0]
    t = np.empty((m, 2))
    for c in range(2):
        t[0, c] = pts[1, c] - pts[0, c]
        for i in range(1, m - 1):
            t[i, c] = (pts[i + 1, c] - pts[i - 1, c]) / 2.0
        t[m - 1, c] = pts[m - 1, c] - pts[m - 2, c]
    for i in range(m):
        norm = np.hypot(t[i, 0], t[i, 1])
        t[i, 0] /= norm
        t[i, 1] /= norm
    return t


@nb.njit(cache=True, error_model="numpy")  # x / 0 is inf or nan, as in numpy
def offset_along_normals(pts: np.ndarray, tangent: np.ndarray, r: np.ndarray) -> np.ndarray:
    """pts[i] + r[i] * n[i], n the unit ccw normal (into the air) of the tangent."""
    out = np.empty_like(pts)
    for i in range(pts.shape[0]):
        nx, ny = -tangent[i, 1], tangent[i, 0]
        norm = np.hypot(nx, ny)
        out[i, 0] = pts[i, 0] + r[i] * (nx / norm)
        out[i, 1] = pts[i, 1] + r[i] * (ny / norm)
    return out


@nb.njit(cache=True, error_model="numpy")  # x / 0 is inf or nan, as in numpy
def corner_ramp(s: np.ndarray, corner_s: np.ndarray, ramp: float) -> np.ndarray:
    """clip(distance from each s to the nearest of the sorted `corner_s` / ramp, 0, 1)."""
    last = corner_s.size - 1
    k = np.searchsorted(corner_s, s)  # the corners either side of s are k - 1 and k
    out = np.empty_like(s)
    for i in range(s.size):
        after = min(max(k[i], 1), last + 1)
        nearest = min(abs(s[i] - corner_s[after - 1]), abs(s[i] - corner_s[min(after, last)]))
        out[i] = min(max(nearest / ramp, 0.0), 1.0)
    return out
