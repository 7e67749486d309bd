"""The numba kernels of the safety filter (`climb_env.sim.safety`, which documents the rows).

Numba counts the references of the arrays a compiled call is passed, and of every view, with atomic
operations; measured with perf on the serial kernel, they took 40-50 % of its time when the rock rows
and the projection were calls, and 40 % of what was left once every helper was inlined. So every
helper is inlined (`inline="always"`, those of `safety_polygon` and `coarse.nearest_by_chunks` too),
none takes a view (`origin[s]`, `circles[b]`, `cast[:]`), and the per-UAV loop (`_filter_range`) is
compiled without reference counting.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from climb_env.flight.cascade import LEVEL_VELOCITY
from climb_env.geometry.bank_queries import bank_hit, bank_nearest
from climb_env.geometry.coarse import nearest_by_chunks
from climb_env.sim.nearest_record import NR_D2, NR_QX, NR_QY, NR_RAYS, NR_SEGMENT, NR_SIDE, NR_T, noted_here
from climb_env.sim.safety_polygon import (
    FACETS,
    HALF_FACETS,
    OCTAGON,
    OCTAGON_STRETCH,
    breaks,
    onto_octagon,
    project,
)

#: Environments per parallel task (their scratch buffers are allocated once per task).
CHUNK = 16
#: Rounding slack of the lazy ray test (a ray hitting the nearest point has h = h_min up to rounding).
RAY_SLACK = 1e-9

# Indices of the packed filter constants (`pack_filter`).
(S_LEVEL, S_K, S_KZ, S_RATIO, S_RATIO_Z, S_KI_XY, S_KI_Z, S_BRAKE, S_LATENCY, S_ROCK, S_PAIR, S_SPEED,
 S_ACCEL, S_VERTICAL, S_RANGE, S_VERTICAL_UP, S_CLIMBER, S_DT, S_ALL_RAYS, S_TOLERANCE, S_SENSOR_RAYS) = range(21)
N_FILTER_CONSTANTS = 21


@nb.njit(cache=True, inline="always")
def _beta(h, brake, lag):
    """The largest approach speed at distance h beyond h_safe (the braking curve, lowered by the lag)."""
    return math.sqrt(2.0 * brake * max(h, 0.0)) - brake * lag


@nb.njit(cache=True, inline="always")
def _pair_bound(dist, dz, S):
    """The bound on the approach speed towards another UAV at horizontal distance `dist` and height
    difference `dz`, horizontally and vertically alike: beta(half the 3-D gap beyond the pair's
    contact distance) x d3 / (dist + |dz|), so that the two approach speeds add up (weighted by the
    direction's components) to at most beta along the 3-D direction (module docstring of safety.py)."""
    d3 = math.sqrt(dist * dist + dz * dz)
    if not d3 > 0.0:
        return _beta(-S[S_PAIR], S[S_BRAKE], S[S_LATENCY])
    return _beta(0.5 * (d3 - S[S_PAIR]), S[S_BRAKE], S[S_LATENCY]) * d3 / (dist + abs(dz))


@nb.njit(cache=True, inline="always")
def _desired(state, integral, cmd, k, S):
    """u0 (3): the velocity the command asks for, A = k (u0 - v) at the step's start."""
    if S[S_LEVEL] == LEVEL_VELOCITY:
        return cmd[k, 0], cmd[k, 1], cmd[k, 2]
    r, rz = S[S_RATIO], S[S_RATIO_Z]
    ux = cmd[k, 3] + r * (cmd[k, 0] - state[k, 0]) + S[S_KI_XY] * integral[k, 0]
    uy = cmd[k, 4] + r * (cmd[k, 1] - state[k, 1]) + S[S_KI_XY] * integral[k, 1]
    uz = cmd[k, 5] + rz * (cmd[k, 2] - state[k, 2]) + S[S_KI_Z] * integral[k, 2]
    return ux, uy, uz


@nb.njit(cache=True, inline="always")
def _rock_beyond(origin, s, cell, nx, ny, skip, kb, x, y, reach):
    """No rock within `reach` of (x, y) on wall row s, by a lower bound of its distance: the empty
    rings of cells around its grid cell (`skip`, the chessboard distance to the nearest listed cell:
    at least (skip - 1) cells away), or its distance to the grid's box (which holds every segment)."""
    ox, oy = origin[s, 0], origin[s, 1]
    ci = min(max(int((x - ox) / cell), 0), nx - 1)
    cj = min(max(int((y - oy) / cell), 0), ny - 1)
    gx = max(ox - x, x - (ox + nx * cell), 0.0)
    gy = max(oy - y, y - (oy + ny * cell), 0.0)
    return max((skip[kb + ci * ny + cj] - 1) * cell, math.sqrt(gx * gx + gy * gy)) >= reach


@nb.njit(cache=True, inline="always")
def _nearest_rock(bank, b, k, x, y, reach, noted):
    """(distance, segment, t, side, qx, qy) of the rock nearest to UAV k at (x, y) on the wall of slot b:
    the answer `post_step` noted for it (`nearest_record`) if noted at this very point, else the same
    search again; the distance is inf where the grid shows no rock within `reach`."""
    if noted_here(noted, k, x, y):
        return (math.sqrt(noted[k, NR_D2]), int(noted[k, NR_SEGMENT]), noted[k, NR_T], noted[k, NR_SIDE],
                noted[k, NR_QX], noted[k, NR_QY])
    s = bank.slot_row[b]
    if _rock_beyond(bank.origin, s, bank.cells[s], bank.shape[s, 0], bank.shape[s, 1], bank.skip,
                    s * bank.skip_stride, x, y, reach):
        return np.inf, 0, 0.0, 1.0, x, y
    j, t, d2, side, qx, qy = bank_nearest(bank, b, x, y)
    return math.sqrt(d2), j, t, side, qx, qy


@nb.njit(cache=True, inline="always")
def _fixed_rows(bank, b, N, i, state, S, climber, step, reserve, noted, G, H):
    """The speed, nearest-rock, wall-end, UAV and climber rows of UAV i of environment b into G, H:
    (count, inside the rock, h_min: the lower bound of every ray row's h, inf beyond the range, and
    (lo, hi), the vertical speeds it may command: `_pair_bound` on the UAVs above it (its climb
    towards them) and below (its descent), within the engagement range). The
    ray rows are made on the coarse copy (distances within S_TOLERANCE of the wall's, the kept
    distance raised by it): h_min = beta(d - h_safe - 2 S_TOLERANCE).
    A UAV beyond the engagement range from every rock (on either side) is taken to be in the air:
    one that deep in the rock was terminated at its contact."""
    points = bank.points
    k = b * N + i
    x, y = state[k, 0], state[k, 1]
    brake, lag, reach = S[S_BRAKE], S[S_LATENCY], S[S_RANGE]
    m = 0
    for f in range(OCTAGON):
        G[m, 0], G[m, 1], H[m] = FACETS[f, 0], FACETS[f, 1], S[S_SPEED]
        m += 1
    s = bank.slot_row[b]
    h_min = np.inf
    inside = False
    d, j, t, side, qx, qy = _nearest_rock(bank, b, k, x, y, reach, noted)
    if d < reach:  # beyond the engagement range no rock row can bind
        inside = side < 0.0
        h_min = _beta(d - S[S_ROCK] - 2.0 * S[S_TOLERANCE], brake, lag)
        if d > 0.0:
            G[m, 0], G[m, 1], H[m] = (qx - x) / d, (qy - y) / d, _beta(d - S[S_ROCK], brake, lag)
            m += 1
        last = bank.n_points[s] - 2
        pb = s * bank.point_stride + j
        if (j == 0 and t <= 0.0) or (j == last and t >= 1.0):
            # Beyond a wall's end the rock is the end segment's half-plane (as `queries.signed_distance`).
            ex, ey = points[pb + 1, 0] - points[pb, 0], points[pb + 1, 1] - points[pb, 1]
            length = math.sqrt(ex * ex + ey * ey)
            nx, ny = -ey / length, ex / length  # into the air (left)
            line = nx * (x - points[pb, 0]) + ny * (y - points[pb, 1])
            G[m, 0], G[m, 1], H[m] = -nx, -ny, _beta(line - S[S_ROCK], brake, lag)
            m += 1
    fastest = S[S_SPEED] * OCTAGON_STRETCH
    lo, hi = -np.inf, np.inf
    for o in range(N):
        if o == i:
            continue
        q = b * N + o
        dx, dy, dz = state[q, 0] - x, state[q, 1] - y, state[q, 2] - state[k, 2]
        dist = math.sqrt(dx * dx + dy * dy)
        bound = _pair_bound(dist, dz, S)
        if bound < fastest:
            if dist > 0.0:
                G[m, 0], G[m, 1], H[m] = dx / dist, dy / dist, bound
                m += 1
            if dz > 0.0:
                hi = min(hi, bound)
            elif dz < 0.0:
                lo = max(lo, -bound)
    # The climber: its displacement over the coming control period is v_c dt.
    now, end = step[b], climber.shape[1] - 1
    later = min(now + 1, end)
    cx, cy = climber[b, now, 0], climber[b, now, 1]
    vcx, vcy = (climber[b, later, 0] - cx) / S[S_DT], (climber[b, later, 1] - cy) / S[S_DT]
    dx, dy = cx - x, cy - y
    dist = math.sqrt(dx * dx + dy * dy)
    if dist > 0.0:
        wx, wy = dx / dist, dy / dist
        bound = _beta(dist - S[S_CLIMBER], brake, lag) - reserve[b] + wx * vcx + wy * vcy
        if bound < fastest:
            G[m, 0], G[m, 1], H[m] = wx, wy, bound
            m += 1
    return m, inside, h_min, lo, hi


@nb.njit(cache=True, inline="always")
def _relevant_reach(speed, S):
    """The farthest hit on the coarse copy whose row, h = beta(hit - h_safe - S_TOLERANCE), can fall
    below `speed` (rounding slack included), within the range: a row beyond it is met by every u with
    g . u <= speed."""
    if S[S_ALL_RAYS] != 0.0:
        return S[S_RANGE]
    lead = max(speed + S[S_BRAKE] * S[S_LATENCY], 0.0)
    return min(S[S_ROCK] + S[S_TOLERANCE] + lead * lead / (2.0 * S[S_BRAKE]) * (1.0 + 1e-9) + 1e-9, S[S_RANGE])


@nb.njit(cache=True, inline="always")
def _ray_reach(dx, dy, p0x, p0y, vx, vy, S):
    """How far along the unit (dx, dy) a hit can matter: its row can bind only if d . p0 > h (p0
    breaks it) or d . v + the acceleration disc's radius > h (it can flag the band, a_b / k, or cut
    the acceleration octagon, within a_h / k cos(pi/8) of v)."""
    cut = S[S_ACCEL] / S[S_K] * OCTAGON_STRETCH
    return _relevant_reach(max(dx * p0x + dy * p0y, dx * vx + dy * vy + cut), S)


@nb.njit(cache=True, inline="always")
def _first_hit(bank, b, x, y, dx, dy, inv_dx, inv_dy, reach):
    """The distance to the first rock along the unit (dx, dy) from (x, y), if below `reach`."""
    return bank_hit(bank, b, x, y, dx, dy, inv_dx, inv_dy, reach, 0.0)


@nb.njit(cache=True, inline="always")
def _cast_rays(bank, b, k, x, y, S, rays, G, H, m, cast, rx, ry, offset, sx, sy, h_min, p0x, p0y, vx, vy, noted,
               known):
    """The rows of the fixed rays not yet used whose direction r has r . (rx, ry) + offset > h_min or
    r . (sx, sy) > h_min (all of them with S_ALL_RAYS) and whose first hit on the wall `bank` can
    matter (`_ray_reach`): the new row count. Where `known` (the rays are the range sensors' and UAV k
    is still where `post_step` measured them) the hits are its readings, noted[k, NR_RAYS + r], and a
    reading beyond the engagement range (open air that way, half of them along a wall) ends there;
    else the ray is cast again."""
    every = S[S_ALL_RAYS] != 0.0
    for r in range(rays.shape[0]):
        if known and not cast[r] and noted[k, NR_RAYS + r] >= S[S_RANGE]:
            cast[r] = True  # no row: a hit that can matter lies within the range
            continue
        if cast[r] or not (every or rays[r, 0] * rx + rays[r, 1] * ry + offset > h_min - RAY_SLACK
                           or rays[r, 0] * sx + rays[r, 1] * sy > h_min - RAY_SLACK):
            continue
        cast[r] = True
        reach = _ray_reach(rays[r, 0], rays[r, 1], p0x, p0y, vx, vy, S)
        hit = noted[k, NR_RAYS + r] if known else _first_hit(bank, b, x, y, rays[r, 0], rays[r, 1], rays[r, 2],
                                                             rays[r, 3], reach)
        if hit < reach:
            G[m, 0], G[m, 1], H[m] = rays[r, 0], rays[r, 1], _beta(hit - S[S_ROCK], S[S_BRAKE], S[S_LATENCY])
            m += 1
    return m


@nb.njit(cache=True, inline="always")
def _cast_along(coarse, b, x, y, S, G, H, m, p0x, p0y, vx, vy):
    """The ray along the velocity (the rock the UAV flies at, which can lie between the sensors'
    rays, at a ridge's tip), cast on the coarse copy as far as a hit can matter: its row if it hits."""
    norm = math.sqrt(vx * vx + vy * vy)
    if not norm > 0.0:
        return m
    dx, dy = vx / norm, vy / norm
    inv_dx = 1.0 / dx if dx != 0.0 else np.inf
    inv_dy = 1.0 / dy if dy != 0.0 else np.inf
    reach = _ray_reach(dx, dy, p0x, p0y, vx, vy, S)
    hit = _first_hit(coarse, b, x, y, dx, dy, inv_dx, inv_dy, reach)
    if hit < reach:
        G[m, 0], G[m, 1], H[m] = dx, dy, _beta(hit - S[S_ROCK] - S[S_TOLERANCE], S[S_BRAKE], S[S_LATENCY])
        m += 1
    return m


@nb.njit(cache=True, inline="always")
def _look_ahead(coarse, b, x, y, vx, vy, p0x, p0y, S, G, H, m):
    """The rock nearest to where the UAV will be, p + v tau (tau = L + |v| / (2 a_b): mid-way through a
    stop): its row, seen from p. A ridge's tip beside the path, missed by every ray, becomes the
    nearest point only once it is too close to brake for; seen from ahead it is found in time.
    Not searched where the grid shows no rock within `relevant` + |v| tau of p + v tau: then the
    rock nearest to it is at least `relevant` from p, where its row (direction w, |w . p0| <= |p0|,
    w . v <= |v|) can neither bind nor cut the acceleration octagon (`_ray_reach`). `coarse`: the
    coarse copies' `geometry.coarse.CoarseWalls` (the bank record with each slot's circles over runs of
    segments and their counts); the search runs over the circles (`coarse.nearest_by_chunks`: the grid
    search's answer)."""
    points, origin, cells, shape, skip = coarse.points, coarse.origin, coarse.cells, coarse.shape, coarse.skip
    speed = math.sqrt(vx * vx + vy * vy)
    if not speed > 0.0:
        return m
    tau = S[S_LATENCY] + 0.5 * speed / S[S_BRAKE]
    s = coarse.slot_row[b]
    np_, nk_ = coarse.point_stride, coarse.skip_stride
    ax, ay = x + vx * tau, y + vy * tau
    relevant = _relevant_reach(max(math.sqrt(p0x * p0x + p0y * p0y), speed + S[S_ACCEL] / S[S_K] * OCTAGON_STRETCH), S)
    if _rock_beyond(origin, s, cells[s], shape[s, 0], shape[s, 1], skip, s * nk_, ax, ay, relevant + speed * tau):
        return m
    j, t, _ = nearest_by_chunks(points, s * np_, coarse.n_points[s], coarse.circles, b, coarse.counts[b], ax, ay)
    pb = s * np_ + j
    qx = points[pb, 0] + t * (points[pb + 1, 0] - points[pb, 0])
    qy = points[pb, 1] + t * (points[pb + 1, 1] - points[pb, 1])
    d = math.sqrt((qx - x) ** 2 + (qy - y) ** 2)
    if 0.0 < d < S[S_RANGE]:
        G[m, 0], G[m, 1], H[m] = (qx - x) / d, (qy - y) / d, _beta(d - S[S_ROCK] - S[S_TOLERANCE], S[S_BRAKE],
                                                                    S[S_LATENCY])
        m += 1
    return m


@nb.njit(cache=True, inline="always")
def _binding(G, H, m, ux, uy, vx, vy, S):
    """A rock, UAV or climber row binds: the command breaks it, or the velocity is within a_b / k of
    it (the speed band where the UAV relies on the loop's deceleration, which the tilt clamp could
    shrink)."""
    band = S[S_BRAKE] / S[S_K]
    for r in range(OCTAGON, m):
        if G[r, 0] * ux + G[r, 1] * uy > H[r] or G[r, 0] * vx + G[r, 1] * vy > H[r] - band:
            return True
    return False


@nb.njit(cache=True, inline="always")
def _lazy_rock_rows(bank, coarse, b, k, x, y, vx, vy, p0x, p0y, S, rays, G, H, m, cast, h_min, binding, noted):
    """Append the velocity ray's, the look-ahead's and the fixed rays' rows that can change the
    result (all of them with S_ALL_RAYS): (row count, binding). The velocity ray and the look-ahead
    are queried on `coarse`, the wall's coarse copy; the sensors' rays are read from `noted` or cast
    on `bank`. Each has h >= h_min. While no row binds, those that could break p0 or flag the band
    (direction r: r . p0 > h_min or r . v > h_min - a_b / k; the look-ahead's direction is unknown
    before its search: |p0|, |v| bound it). Once one
    binds, the result lies in the acceleration octagon, inside the disc of radius `cut` around v: a
    row with r . v + cut <= h_min cannot cut it, whether or not it breaks p0. A ray cast while none
    bound reaches as far as a hit can matter either way; one cast after, as far as it can cut."""
    every = S[S_ALL_RAYS] != 0.0
    known = S[S_SENSOR_RAYS] != 0.0 and noted_here(noted, k, x, y)
    speed = math.sqrt(vx * vx + vy * vy)
    along = ahead = False  # the velocity ray and the look-ahead row cast
    if not binding:
        band = S[S_BRAKE] / S[S_K]
        flags_band = speed + band > h_min - RAY_SLACK
        if every or flags_band or (speed > 0.0 and (vx * p0x + vy * p0y) / speed > h_min - RAY_SLACK):
            m, along = _cast_along(coarse, b, x, y, S, G, H, m, p0x, p0y, vx, vy), True
        if every or flags_band or math.sqrt(p0x * p0x + p0y * p0y) > h_min - RAY_SLACK:
            m, ahead = _look_ahead(coarse, b, x, y, vx, vy, p0x, p0y, S, G, H, m), True
        m = _cast_rays(bank, b, k, x, y, S, rays, G, H, m, cast, vx, vy, band, p0x, p0y, h_min, p0x, p0y, vx, vy, noted,
                       known)
        binding = _binding(G, H, m, p0x, p0y, vx, vy, S)
    if binding:
        cut = S[S_ACCEL] / S[S_K] * OCTAGON_STRETCH
        can_cut = every or speed + cut > h_min - RAY_SLACK  # for the velocity ray: r . v = |v|
        # p0 no longer matters: v stands in for it in the reach of a hit that can matter (d . v < d . v + cut).
        if not along and can_cut:
            m = _cast_along(coarse, b, x, y, S, G, H, m, vx, vy, vx, vy)
        if not ahead and can_cut:
            m = _look_ahead(coarse, b, x, y, vx, vy, vx, vy, S, G, H, m)
        m = _cast_rays(bank, b, k, x, y, S, rays, G, H, m, cast, vx, vy, cut, vx, vy, h_min, vx, vy, vx, vy, noted,
                       known)
    return m, binding


@nb.njit(cache=True, inline="always")
def _add_accel_rows(G, H, m, vx, vy, S):
    """The acceleration octagon around v: |k (u - v)| inside the tilt budget."""
    reach = S[S_ACCEL] / S[S_K]
    for f in range(OCTAGON):
        c, s = HALF_FACETS[f, 0], HALF_FACETS[f, 1]
        G[m, 0], G[m, 1], H[m] = c, s, c * vx + s * vy + reach
        m += 1
    return m


@nb.njit(cache=True, inline="always")
def _filter_uav(b, i, N, bank, coarse, state, integral, cmd, S, rays, climber, step, reserve, noted, G, H, poly, cast):
    """Filter UAV i of environment b's command in place: (active, braking, the rows used in G, H)."""
    k = b * N + i
    u0x, u0y, u0z = _desired(state, integral, cmd, k, S)
    x, y = state[k, 0], state[k, 1]
    vx, vy, vz = state[k, 3], state[k, 4], state[k, 5]
    m, inside, h_min, lo, hi = _fixed_rows(bank, b, N, i, state, S, climber, step, reserve, noted, G, H)
    # The command within the speed limit: u0's projection p0 onto the speed octagon.
    p0x, p0y = u0x, u0y
    if breaks(G, H, 0, OCTAGON, u0x, u0y):
        p0x, p0y = onto_octagon(u0x, u0y, S[S_SPEED])
    rocky = h_min < np.inf and not inside
    binding = _binding(G, H, m, p0x, p0y, vx, vy, S)
    if rocky:
        for r in range(len(cast)):  # not cast[:] = False: a view, which costs atomic counts where they are kept
            cast[r] = False
        m, binding = _lazy_rock_rows(bank, coarse, b, k, x, y, vx, vy, p0x, p0y, S, rays, G, H, m, cast, h_min,
                                     binding, noted)
    kz_reach = S[S_VERTICAL] / S[S_KZ]
    # Sandwiched closer than the braking curve allows on both sides (not reachable when all obey): midway.
    uz = min(max(u0z, lo), hi) if lo <= hi else 0.5 * (lo + hi)
    if binding:
        m = _add_accel_rows(G, H, m, vx, vy, S)
        uz = min(max(uz, vz - kz_reach), vz + S[S_VERTICAL_UP] / S[S_KZ])
    broken = breaks(G, H, 0, m, u0x, u0y)
    if not inside and uz == u0z and not broken:
        return False, False, m
    ux, uy, feasible = u0x, u0y, True  # only the vertical budget applies unless a row is broken
    if broken and binding:  # the acceleration octagon (rows m - OCTAGON..m - 1) first: rows outside it cut nothing
        ux, uy, feasible = project(G, H, m, u0x, u0y, poly, m - OCTAGON, vx, vy,
                                   S[S_ACCEL] / S[S_K] * OCTAGON_STRETCH, True)
    elif broken:  # u0 left the speed octagon only: p0 meets every row, so it is the projection onto C
        ux, uy = p0x, p0y
    braking = inside or not feasible
    if braking:
        # No command meets every row: brake to a hover within the tilt budget.
        speed = math.sqrt(vx * vx + vy * vy)
        cut = min(speed, S[S_ACCEL] / S[S_K])
        ux, uy = (vx - cut * vx / speed, vy - cut * vy / speed) if speed > 0.0 else (0.0, 0.0)
        uz = min(max(0.0, vz - kz_reach), vz + S[S_VERTICAL_UP] / S[S_KZ])
    if S[S_LEVEL] == LEVEL_VELOCITY:
        cmd[k, 0], cmd[k, 1], cmd[k, 2] = ux, uy, uz
    else:  # move the waypoint only: A = k1 (p* - p) + ..., so u moves by (k1 / k2) dp*
        cmd[k, 0] += (ux - u0x) / S[S_RATIO]
        cmd[k, 1] += (uy - u0y) / S[S_RATIO]
        cmd[k, 2] += (uz - u0z) / S[S_RATIO_Z]
    return True, braking, m


@nb.njit(cache=True, inline="always")
def _capacity(rays, N):
    """Rows: the speed octagon, nearest rock, wall end, the ray along v, the look-ahead rock, the fixed
    rays, N - 1 UAVs, the climber, the accel octagon."""
    return 2 * OCTAGON + 4 + rays.shape[0] + N


@nb.njit(cache=True)
def _filter_envs(lo, hi, run, bank, coarse, episode, step, cmd, active, braking):
    """Environments lo..hi-1, with one set of scratch buffers."""
    rows = _capacity(run.filter_rays, run.others.shape[0])
    G, H = np.empty((rows, 2)), np.empty(rows)
    poly = np.empty((4, rows + OCTAGON))
    cast = np.empty(run.filter_rays.shape[0], np.bool_)
    _filter_range(lo, hi, run, bank, coarse, episode, step, cmd, active, braking, G, H, poly, cast)


@nb.njit(cache=True, _nrt=False)
def _filter_range(lo, hi, run, bank, coarse, episode, step, cmd, active, braking, G, H, poly, cast):
    """The per-UAV loop of `_filter_envs`, compiled without numba's reference counting (`_nrt=False`:
    it allocates nothing, and every array it touches is owned by the caller): with it, the counts of
    the arrays bound to the inlined helpers' arguments took 40 % of the loop's time (perf)."""
    N = run.others.shape[0]
    for b in range(lo, hi):
        for i in range(N):
            active[b, i], braking[b, i], _ = _filter_uav(b, i, N, bank, coarse, step.state, step.integral, cmd,
                                                         run.filter, run.filter_rays, episode.climber_xy,
                                                         step.step_count, episode.climber_reserve, step.noted, G, H,
                                                         poly, cast)


@nb.njit(cache=True, parallel=True)
def filter_envs_parallel(run, bank, coarse, episode, step, cmd, active, braking):
    B = active.shape[0]
    for c in nb.prange((B + CHUNK - 1) // CHUNK):
        _filter_envs(c * CHUNK, min(B, (c + 1) * CHUNK), run, bank, coarse, episode, step, cmd, active, braking)


@nb.njit(cache=True)
def filter_envs_serial(run, bank, coarse, episode, step, cmd, active, braking):
    _filter_envs(0, active.shape[0], run, bank, coarse, episode, step, cmd, active, braking)


@nb.njit(cache=True)
def rows_of_uav(run, bank, coarse, episode, step, cmd, b, i):
    N = run.others.shape[0]
    rays, S = run.filter_rays, run.filter
    rows = _capacity(rays, N)
    G, H = np.empty((rows, 2)), np.empty(rows)
    poly = np.empty((4, rows + OCTAGON))
    cast = np.empty(rays.shape[0], np.bool_)
    k = b * N + i
    state, integral = step.state, step.integral
    u0x, u0y, _ = _desired(state, integral, cmd, k, S)
    inside = _fixed_rows(bank, b, N, i, state, S, episode.climber_xy, step.step_count, episode.climber_reserve,
                         step.noted, G, H)[1]
    _, _, m = _filter_uav(b, i, N, bank, coarse, state, integral, cmd.copy(), S, rays, episode.climber_xy,
                          step.step_count, episode.climber_reserve, step.noted, G, H, poly, cast)
    return G[:m].copy(), H[:m].copy(), np.array([u0x, u0y]), inside
