"""The readable numpy reference of the SHS sweep (eqs. 1-4, SPEC §3).

`compute_shs` (in `climb_env/shs.py`) is the fast kernel called every control
step; this module is SPEC §3 transcribed literally, O(m + n^2), for the tests
and the benchmark to compare it against. The conventions are those of
`climb_env/shs.py`'s docstring.
"""

from __future__ import annotations

import numpy as np

from climb_env.geometry.shs import (
    SHS,
    CROSS_EPS,
    VERTEX_SNAP,
    OUT_A0,
    OUT_AE,
    OUT_ALPHA,
    OUT_C,
    OUT_LEN,
    OUT_VL,
    OUT_VR,
    check_inputs,
    off_wall,
    shs_from_output,
)
from climb_env.geometry.wall import ON_WALL_TOLERANCE, Wall


def _snap(w: Wall, c: np.ndarray) -> tuple[np.ndarray, int, int]:
    """(snapped c, segment i, vertex index or -1), as the kernel does."""
    loc = w.locate(c)
    if loc.distance > ON_WALL_TOLERANCE:
        raise off_wall(c, loc.distance)
    i = loc.segment
    p = w.points[i] + loc.t * w.segment_vectors[i]
    for k in (i, i + 1):
        if np.hypot(*(p - w.points[k])) <= VERTEX_SNAP:
            return w.points[k].copy(), i, k
    return p, i, -1


def _principal(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Signed ccw angle from vectors a to b, in (-pi, pi]."""
    return np.arctan2(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0], np.einsum("...i,...i->...", a, b))


def _side_sequence(chain: np.ndarray, c: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Every point of the polyline `chain` (starting at c) in order: its vertices and circle crossings.

    Returns the points and whether each lies in the disk.
    """
    p, q = chain[:-1] - c, chain[1:] - c
    d = q - p
    a = np.einsum("ij,ij->i", d, d)
    b = np.einsum("ij,ij->i", p, d)
    cc = np.einsum("ij,ij->i", p, p) - radius**2
    root = np.sqrt(np.maximum(b * b - a * cc, 0.0))
    has = b * b - a * cc > 0
    # Per segment, in order: the entry crossing, the exit crossing, the end vertex.
    t = np.stack([(-b - root) / a, (-b + root) / a, np.ones_like(a)], axis=1)
    keep = np.stack([has & (t[:, 0] > 0) & (t[:, 0] < 1), has & (t[:, 1] > 0) & (t[:, 1] < 1), np.ones_like(has)], 1)
    pts = (p[:, None, :] + t[..., None] * d[:, None, :])[keep] + c
    inside = np.stack([keep[:, 0], keep[:, 1], np.einsum("ij,ij->i", q, q) <= radius**2], 1)[keep]
    return pts, inside


def _visible_mask(v: np.ndarray, c: np.ndarray, seg_a: np.ndarray, seg_b: np.ndarray) -> np.ndarray:
    """For each point v, no segment [a, b] properly crosses the open segment (c, v) (brute force)."""
    cv = (v - c)[:, None, :]
    ab = (seg_b - seg_a)[None]
    d1 = _cross(cv, seg_a[None] - c)
    d2 = _cross(cv, seg_b[None] - c)
    d3 = _cross(ab, c - seg_a[None])
    d4 = _cross(ab, v[:, None, :] - seg_a[None])
    e = CROSS_EPS * np.hypot(cv[..., 0], cv[..., 1]) * np.hypot(ab[..., 0], ab[..., 1])
    straddle_1 = ((d1 > e) & (d2 < -e)) | ((d1 < -e) & (d2 > e))
    straddle_2 = ((d3 > e) & (d4 < -e)) | ((d3 < -e) & (d4 > e))
    return ~(straddle_1 & straddle_2).any(axis=1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def compute_shs(
    wall: Wall | np.ndarray, climber: np.ndarray, radius: float, tangent_fraction: float = 0.0
) -> SHS:
    """SPEC §3 (eqs. 1-4) literally, in numpy: the reference `compute_shs` is tested against.

    The sight angle is unwrapped along every point of the wall (no gap rule),
    and each candidate's visibility is tested against every wall segment that
    reaches the disk. At a vertex, u_t is the incoming direction rotated
    towards the outgoing one by `tangent_fraction` of the corner's turn.
    """
    w, c0, r = check_inputs(wall, climber, radius)
    c, i, vertex = _snap(w, c0)
    pts = w.points
    m = len(pts)
    if vertex < 0:
        right, left = np.vstack([c, pts[i::-1]]), np.vstack([c, pts[i + 1 :]])
    else:
        right, left = pts[vertex::-1], pts[vertex:]
    if vertex < 0 or vertex in (0, m - 1):
        j = i if vertex < 0 else min(vertex, m - 2)
        u = w.segment_vectors[j] / w.segment_lengths[j]
    else:
        v_in, v_out = w.segment_vectors[vertex - 1], w.segment_vectors[vertex]
        turn = float(_principal(v_in, v_out))
        ang = np.arctan2(v_in[1], v_in[0]) + tangent_fraction * turn
        u = np.array([np.cos(ang), np.sin(ang)])
    seg_a, seg_b = pts[:-1], pts[1:]
    d = np.hypot(*(np.clip(np.einsum("ij,ij->i", c - seg_a, seg_b - seg_a) / w.segment_lengths**2, 0, 1)[:, None]
                   * (seg_b - seg_a) + seg_a - c).T)
    near_a, near_b = seg_a[d <= r], seg_b[d <= r]
    best = []
    for chain, ref, sgn in ((right, -u, -1.0), (left, u, 1.0)):
        if len(chain) < 2:
            best.append((0.0, c + sgn * r * u))
            continue
        seq, inside = _side_sequence(chain, c, r)
        # The first point's angle from u_t (resp. -u_t), then the wall's continuity.
        beta0 = sgn * float(_principal(ref, seq[0] - c))
        steps = sgn * _principal(seq[:-1] - c, seq[1:] - c)
        beta = np.concatenate([[beta0], beta0 + np.cumsum(steps)])
        cand, cand_beta = seq[inside], beta[inside]
        vis = _visible_mask(cand, c, near_a, near_b)
        k = int(np.argmax(np.where(vis, cand_beta, -np.inf)))
        best.append((float(cand_beta[k]), cand[k]))
    (beta_r, v_r), (beta_l, v_l) = best
    out = np.empty(OUT_LEN)
    out[OUT_ALPHA] = np.pi - beta_r - beta_l
    out[OUT_C] = c
    out[OUT_A0] = c + r * (v_r - c) / np.hypot(*(v_r - c))
    out[OUT_AE] = c + r * (v_l - c) / np.hypot(*(v_l - c))
    out[OUT_VR], out[OUT_VL] = v_r, v_l
    return shs_from_output(out, r)
