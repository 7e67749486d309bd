"""A braking envelope for `baseline-plus`'s references: never at the rock or at another UAV faster than they can stop.

The goals `baseline-plus` gives its jerk-limited references are free (slots in
the sector, carrots on free paths), but a reference has momentum, and a goal
can change faster than it can turn: a path replanned round a ridge when the
reference already runs at the ridge at 4 m/s (rugged seed 420023, filter off:
a rock contact 1.4 s into the entry), or each axis reaching its speed bound at
its own time, so that the reference bows off the chord its goal was checked on.
So the velocity a reference aims for, v_d, is held inside half-spaces

    v_d . n_k <= s_k,

n_k the unit direction to the nearest rock (horizontal: the rock is the wall's
face, extruded vertically) or to another UAV's reference (3-D), and s_k the
largest approach speed from which the reference still stops within the gap g
it has left beyond a standoff d_stop:

    s t_lag + s^2 / (2 A_b) = g - d_stop,  s = A_b (sqrt(t_lag^2 + 2 (g - d_stop) / A_b) - t_lag),

with A_b a share (`BRAKE_SHARE`) of the reference's acceleration bound (the
rest is left for the UAV's tracking) and t_lag the time to build A_b at the
jerk bound plus the UAV's tracking lag. For a pair, each of the two references
takes half of the closing speed (reciprocal), so the pair stops even when both
run at each other.

Every s_k >= 0, so v_d = 0 lies in every half-space: the cyclic projection
(`project_into`) always has a point to go to, and a reference held at a
standoff hovers there. The envelope only changes the aim of the reference; its
bounds (|v| <= V, |a| <= A, |j| <= J) hold as before.

The rock near a reference is found on the wall's own segment grid (`Wall.grid`, the index the
core's WallBank rows are binned from), not a second index: the same constraints as the scipy k-d
tree of the wall's vertices it replaced, bit for bit, in 0.38 ms a step for 5 references against
0.70 ms plus 1.5 ms to build the tree per wall (8 rugged walls of ~3,170 vertices, 2026-12-24, a
loaded 2-core host).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numba as nb
import numpy as np

from agents.jerk_limited import JerkLimitedReference, JerkLimits
from climb_env.geometry.wall import Wall

#: The share of the reference's acceleration bound the envelope brakes with.
BRAKE_SHARE = 0.5
#: s the UAV's position loop lags its reference by (a few of the cascade's time constants).
TRACKING_LAG = 0.25
#: Sweeps of the cyclic projection (each constraint once per sweep).
SWEEPS = 3
#: Bearings round a reference, each with the nearest rock in it as one constraint (22.5 deg apart).
SECTORS = 16
#: m within which rock constrains a reference: beyond it the caps exceed the references' speeds.
ROCK_REACH = 8.0


@dataclass(frozen=True)
class FenceParams:
    """The standoffs a reference keeps: beyond the contact distances (0.5 m rock, 0.6 m pair) by a tracking margin."""

    rock_standoff: float = 0.9  #: m from the rock face
    pair_standoff: float = 1.2  #: m between two references' centres

    def __post_init__(self) -> None:
        for name in ("rock_standoff", "pair_standoff"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"FenceParams.{name} must be finite and > 0, got {v!r}")


def braking(limits: JerkLimits, fast: JerkLimits | None, hurry: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K,) deceleration A_b and lag t_lag of each reference: the fast bounds for hurried rows (module docstring)."""
    def terms(lim: JerkLimits) -> tuple[float, float]:
        decel = BRAKE_SHARE * lim.max_acceleration
        return decel, decel / lim.max_jerk + TRACKING_LAG

    slow_decel, slow_lag = terms(limits)
    fast_decel, fast_lag = terms(fast) if fast is not None else (slow_decel, slow_lag)
    rows = np.asarray(hurry, dtype=bool)
    return np.where(rows, fast_decel, slow_decel), np.where(rows, fast_lag, slow_lag)


def stopping_speed(gap: np.ndarray, standoff: float, decel: np.ndarray, lag: np.ndarray) -> np.ndarray:
    """The largest approach speed that stops `standoff` short of `gap`: s t_lag + s^2/(2 A_b) = gap - standoff, 0 inside it."""
    room = np.maximum(np.asarray(gap, dtype=np.float64) - standoff, 0.0)
    return decel * (np.sqrt(lag * lag + 2.0 * room / decel) - lag)


def project_into(v: np.ndarray, normals: np.ndarray, caps: np.ndarray, sweeps: int = SWEEPS) -> np.ndarray:
    """(K, D) velocities moved into {u : u . n_k <= s_k for all k}, normals (K, M, D) unit or zero, caps (K, M) >= 0.

    A few sweeps of cyclic projection (onto one half-space at a time, by exactly
    its excess along its normal) bring v close to the nearest point of the
    intersection; a final scaling towards 0, which lies in every half-space,
    makes the result satisfy all of them exactly. A v that satisfies
    everything is returned unchanged.
    """
    out = np.array(v, dtype=np.float64)
    _project_rows(out, np.ascontiguousarray(normals, dtype=np.float64), np.ascontiguousarray(caps, dtype=np.float64),
                  sweeps)
    return out


@nb.njit(cache=True)
def _project_rows(out: np.ndarray, normals: np.ndarray, caps: np.ndarray, sweeps: int) -> None:
    """`project_into` in place, row by row (a Python loop over the constraints cost ~1 ms a step)."""
    k, m, d = normals.shape
    for i in range(k):
        for _ in range(sweeps):
            for c in range(m):
                approach = 0.0
                for x in range(d):
                    approach += out[i, x] * normals[i, c, x]
                excess = approach - caps[i, c]
                if excess > 0.0:
                    for x in range(d):
                        out[i, x] -= excess * normals[i, c, x]
        scale = 1.0
        for c in range(m):
            approach = 0.0
            for x in range(d):
                approach += out[i, x] * normals[i, c, x]
            if approach > caps[i, c]:
                scale = min(scale, caps[i, c] / approach)
        for x in range(d):
            out[i, x] *= scale


def nearest_rock_by_sector(wall: Wall, positions: np.ndarray, reach: float = ROCK_REACH
                           ) -> tuple[np.ndarray, np.ndarray]:
    """((K, SECTORS) distance, (K, SECTORS) vertex id) of the nearest wall vertex within `reach` in each
    of SECTORS bearings round each of the (K, >= 2) positions (inf and -1 where a bearing has none).

    Bearing sector m holds the directions atan2(dy, dx) in [-pi + m w, -pi + (m + 1) w), w = 2 pi / SECTORS;
    a tie in distance goes to the lower vertex id. The search runs on the wall's own segment grid
    (`Wall.grid`, the index the core's `WallBank` rows are binned from): the cells within `reach`,
    both ends of each segment listed in them.
    """
    g = wall.grid
    pos = np.ascontiguousarray(positions[:, :2], dtype=np.float64)
    return _sector_search(wall.points, g.origin, g.cell, g.shape[0], g.shape[1], g.start, g.items, pos,
                          float(reach), SECTORS)


@nb.njit(cache=True)
def _sector_search(pts, origin, cell, nx, ny, start, items, pos, reach, sectors):  # noqa: ANN001, ANN202
    k = pos.shape[0]
    gaps = np.full((k, sectors), np.inf)
    ids = np.full((k, sectors), -1, np.int64)
    width = sectors / (2.0 * np.pi)
    for r in range(k):
        px, py = pos[r, 0], pos[r, 1]
        i0 = min(max(int((px - reach - origin[0]) / cell), 0), nx - 1)
        i1 = min(max(int((px + reach - origin[0]) / cell), 0), nx - 1)
        j0 = min(max(int((py - reach - origin[1]) / cell), 0), ny - 1)
        j1 = min(max(int((py + reach - origin[1]) / cell), 0), ny - 1)
        for ix in range(i0, i1 + 1):
            for iy in range(j0, j1 + 1):
                c = ix * ny + iy
                for q in range(start[c], start[c + 1]):
                    for v in (items[q], items[q] + 1):  # a segment's two ends: every vertex near is one of them
                        dx, dy = pts[v, 0] - px, pts[v, 1] - py
                        d = np.hypot(dx, dy)
                        if d > reach:
                            continue
                        m = int((math.atan2(dy, dx) + np.pi) * width) % sectors
                        if d < gaps[r, m] or (d == gaps[r, m] and v < ids[r, m]):
                            gaps[r, m], ids[r, m] = d, v
    return gaps, ids


def rock_constraints(wall: Wall, positions: np.ndarray, standoff: float, decel: np.ndarray, lag: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """((K, SECTORS, 3) unit directions to the nearest wall vertex in each of SECTORS bearings round
    each reference, (K, SECTORS) their speed caps; a bearing without rock within `ROCK_REACH` is
    left free (a zero normal, an infinite cap).

    One constraint per bearing, not only the nearest rock: a ridge tip ahead is not the nearest
    rock while the reference runs along the face beside it (rugged dev seed 33). The wall's
    vertices are `e` (0.1 m) apart, so the nearest vertex stands for the face.
    """
    gaps, ids = nearest_rock_by_sector(wall, positions)
    found = ids >= 0
    normals = np.zeros(gaps.shape + (3,))
    rel = wall.points[ids[found]] - positions[np.nonzero(found)[0], :2]
    normals[found, :2] = rel / np.maximum(gaps[found], 1e-9)[:, None]
    caps = np.where(found, stopping_speed(np.where(found, gaps, 0.0), standoff, decel[:, None], lag[:, None]), np.inf)
    return normals, caps


def pair_constraints(positions: np.ndarray, velocities: np.ndarray, standoff: float, decel: np.ndarray,
                     lag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((K, K-1, 3) unit directions n_ij to the other references, (K, K-1) caps on v_i . n_ij).

    Reciprocal on the closing speed: reference i keeps v_i . n_ij <= s_ij / 2 + m_ij . n_ij, m_ij
    the pair's mean velocity now, and j the mirror image, so that (v_i - v_j) . n_ij <= s_ij while
    a formation moving as one (v_i = v_j) is not held back (a cap on v_i alone slowed every
    transition: rugged dev seeds 0-7, SHS containment 0.952 against 0.957). A cap is never below
    0, so standing still stays allowed.
    """
    k = positions.shape[0]
    others = ~np.eye(k, dtype=bool)
    rel = (positions[None, :, :] - positions[:, None, :])[others].reshape(k, k - 1, 3)  # p_j - p_i
    mean = (0.5 * (velocities[None, :, :] + velocities[:, None, :]))[others].reshape(k, k - 1, 3)
    gap = np.linalg.norm(rel, axis=-1)
    normals = rel / np.maximum(gap, 1e-9)[..., None]
    closing = stopping_speed(gap, standoff, decel[:, None], lag[:, None])
    return normals, np.maximum(0.5 * closing + (mean * normals).sum(axis=-1), 0.0)


def envelope(reference: JerkLimitedReference, wall: Wall, hurry: np.ndarray, rock_rows: np.ndarray,
             params: FenceParams) -> Callable[[np.ndarray], np.ndarray]:
    """The `aim` of `JerkLimitedReference.step` that holds each reference's v_d in its half-spaces
    as the references are now: the rock's where `rock_rows`, every other reference's always;
    `hurry` says which rows brake with the fast bounds."""
    decel, lag = braking(reference.limits, reference.fast, hurry)
    normals, caps = rock_constraints(wall, reference.position, params.rock_standoff, decel, lag)
    caps[~np.asarray(rock_rows, dtype=bool)] = np.inf
    pair_normals, pair_caps = pair_constraints(reference.position, reference.velocity, params.pair_standoff,
                                               decel, lag)
    normals, caps = np.concatenate([normals, pair_normals], axis=1), np.concatenate([caps, pair_caps], axis=1)
    return lambda wanted: project_into(wanted, normals, caps)
