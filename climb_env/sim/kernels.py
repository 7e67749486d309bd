"""Fused numba kernels for the per-step work of `ClimbCore.step` around the dynamics.

`pre_step` turns the actions into the controller's commands (numpy reference:
`core_reference.reference_commands`). `post_step` computes, per environment and in one call,
what `core_reference.reference_post_step` computes with numpy from
`ClimbCore.measure`, `scenario.reward_terms`, `scenario.total_reward` and
`ClimbCore.observe` (those stay the readable reference;
tests/test_step_kernels.py compares the two): the sight lines (eq. 1-3), the tunnelling test, the
clearance (eqs. 11-14), the range readings, the reward terms and the
observation rows. At B = 1 the numpy path is ~100 small array calls; here
it is one call, and for large B the environments run in parallel.

The wall queries call the same numba routines as `climb_env.geometry.queries`
(`_cast`, `_side_sign`; `nearest_segment` with cell pruning) on the bank's flat arrays, without
the per-query validation: the positions are finite by construction (a
diverged UAV keeps its last finite state) and every slot holds a wall.
"""

from __future__ import annotations

import math
import numba as nb
import numpy as np

from climb_env.config.schema import EnvConfig
from climb_env.flight.cascade import COMMAND_WIDTH
from climb_env.sim.task import REWARD_TERMS
from climb_env.geometry.queries import PARALLEL_MIN_QUERIES, _cast, _cast_inv, _point_segment, _side_sign

# Indices of the packed float constants (`pack_constants`).
K_REACH, K_L, K_ZC, K_MAX_SPEED, K_HALF_FOV, K_CONTACT, K_LOST, K_BAND = range(8)
K_DA, K_DC, K_SLACK, K_SPREAD_UNIT, K_MAX_TILT, K_STANDOFF = range(8, 14)
K_WEIGHTS = 14  #: the reward weights, in REWARD_TERMS order, follow
N_CONSTANTS = K_WEIGHTS + len(REWARD_TERMS)
# Rows of the float / bool measurement outputs.
F_DISTANCE, F_NEAREST, F_CLEARANCE, F_GAP = range(4)
B_OCCLUDED, B_IN_FOV, B_CONTACT, B_LOST, B_TERMINATED, B_TRUNCATED, B_DIVERGED = range(7)
N_FLAGS = 7
# The observation's slices, in the order of `scenario.observation_slices` (starts only).
OBS_ORDER = ("relative_position", "velocity", "roll_pitch", "sin_cos_yaw", "body_rates", "sin_cos_look_error",
             "climber_velocity", "other_uavs", "uav_ranges", "climber_ranges", "last_action")


# Indices of the packed command scales (`pack_command_scales`).
C_WAYPOINT, C_ALTITUDE, C_ZC, C_YAW_OFFSET, C_MAX_SPEED, C_TILT, C_WEIGHT, C_THRUST, C_W_MAX = range(9)


def pack_command_scales(config: EnvConfig, mass: float, g: float, w_max: float) -> np.ndarray:
    """The action-to-command scales as one float64 array, indexed by the C_* constants."""
    act = config.action
    return np.array([act.waypoint_range, act.altitude_range, config.geometry.climber_height,
                     np.deg2rad(act.max_yaw_offset_deg), act.max_speed, np.deg2rad(act.max_tilt_deg),
                     mass * g, act.thrust_range, w_max])


@nb.njit(cache=True)
def _pre_step(actions, state, climber, velocity, step_count, max_steps, level, C, a, t_next, prev_state, cmd):
    """Clip, the next step index, the commands (as ClimbCore._command), the state before the step."""
    B, N, D = actions.shape
    for b in range(B):
        t = min(step_count[b] + 1, max_steps)
        t_next[b] = t
        cx, cy = climber[b, t, 0], climber[b, t, 1]
        for i in range(N):
            k = b * N + i
            for j in range(D):
                a[b, i, j] = min(max(actions[b, i, j], -1.0), 1.0)
            for j in range(state.shape[1]):
                prev_state[k, j] = state[k, j]
            yaw = math.atan2(cy - state[k, 1], cx - state[k, 0]) + a[b, i, 3] * C[C_YAW_OFFSET]
            if level == 0:  # waypoint: target xyz, feed-forward velocity xyz, yaw
                cmd[k, 0] = cx + C[C_WAYPOINT] * a[b, i, 0]
                cmd[k, 1] = cy + C[C_WAYPOINT] * a[b, i, 1]
                cmd[k, 2] = C[C_ZC] + C[C_ALTITUDE] * a[b, i, 2]
                cmd[k, 3] = velocity[b, t, 0]
                cmd[k, 4] = velocity[b, t, 1]
                cmd[k, 5] = 0.0
                cmd[k, 6] = yaw
            elif level == 1:  # velocity
                for j in range(3):
                    cmd[k, j] = C[C_MAX_SPEED] * a[b, i, j]
                cmd[k, 3] = yaw
            elif level == 2:  # attitude: thrust, roll, pitch
                cmd[k, 0] = C[C_WEIGHT] * (1.0 + C[C_THRUST] * a[b, i, 0])
                cmd[k, 1] = C[C_TILT] * a[b, i, 1]
                cmd[k, 2] = C[C_TILT] * a[b, i, 2]
                cmd[k, 3] = yaw
            else:  # rotor speeds
                for j in range(4):
                    cmd[k, j] = 0.5 * (a[b, i, j] + 1.0) * C[C_W_MAX]


def pre_step(
    actions: np.ndarray, state: np.ndarray, climber: np.ndarray, velocity: np.ndarray, step_count: np.ndarray,
    max_steps: int, level: int, scales: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The control inputs of one step (the action scalings of the env's action table):
    clipped actions (B, N, 4), next step indices (B,), a copy of `state`, commands (B*N, width)."""
    B, N, D = actions.shape
    a = np.empty((B, N, D))
    t_next = np.empty(B, np.int64)
    prev_state = np.empty_like(state)
    cmd = np.empty((B * N, COMMAND_WIDTH[level]))
    _pre_step(actions, state, climber, velocity, step_count, max_steps, level, scales, a, t_next, prev_state, cmd)
    return a, t_next, prev_state, cmd


def pack_constants(config: EnvConfig, max_tilt: float, standoff: float) -> np.ndarray:
    """The scenario's scalars as one float64 array, indexed by the K_* constants."""
    g, s = config.geometry, config.safety
    out = np.empty(N_CONSTANTS)
    out[K_REACH] = config.sensors.ray_range
    out[K_L] = g.shs_radius
    out[K_ZC] = g.climber_height
    out[K_MAX_SPEED] = config.action.max_speed
    out[K_HALF_FOV] = 0.5 * np.deg2rad(config.camera.fov_deg)
    out[K_CONTACT] = s.uav_radius + s.contact_margin
    out[K_LOST] = s.lost_distance
    out[K_BAND] = s.altitude_band
    out[K_DA] = g.da
    out[K_DC] = g.dc
    out[K_SLACK] = max(g.shs_radius - g.dc, 1e-9)
    out[K_SPREAD_UNIT] = np.pi / (config.n_agents + 1)
    out[K_MAX_TILT] = max_tilt
    out[K_STANDOFF] = standoff
    out[K_WEIGHTS:] = [getattr(config.reward, name) for name in REWARD_TERMS]
    return out


@nb.njit(cache=True, inline="always")
def _wrap(a):
    """As scenario.wrap_angle: [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@nb.njit(cache=True, inline="always")
def _clip01(x):
    return min(max(x, 0.0), 1.0)


@nb.njit(cache=True, inline="always")
def _ray(bank, s, ox, oy, direction, reach):
    """As spatial._ray_cast_kernel for one query: distance to the first hit, capped at reach.
    `direction` is a row of a `ray_table`: a unit vector and its reciprocals."""
    points, n_points, origin, cells, shape, start, items, skip, np_, nc_, ni_, nk_, slot_row = bank
    s = slot_row[s]
    t = _cast_inv(points, s * np_, origin[s], cells[s], shape[s, 0], shape[s, 1], start, s * nc_, items, s * ni_,
                  skip, s * nk_, ox, oy, direction[0], direction[1], direction[2], direction[3], reach, 0.0)
    return min(t, reach)


def ray_table(directions: np.ndarray) -> np.ndarray:
    """(R, 4) rows (dx, dy, 1 / dx, 1 / dy) of the unit vectors along `directions` (R, 2), for `_ray`:
    the normalisation and the reciprocals of a fixed sensor, done once rather than per ray."""
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 2)
    unit = d / np.hypot(d[:, 0], d[:, 1])[:, None]
    with np.errstate(divide="ignore"):
        inverse = np.where(unit != 0.0, 1.0 / unit, np.inf)
    return np.ascontiguousarray(np.hstack([unit, inverse]))


@nb.njit(cache=True, inline="always")
def _blocked(bank, s, px, py, qx, qy):
    """As spatial._blocked_kernel for one query: the open segment p-q meets the wall."""
    points, n_points, origin, cells, shape, start, items, skip, np_, nc_, ni_, nk_, slot_row = bank
    s = slot_row[s]
    dx = qx - px
    dy = qy - py
    length = np.hypot(dx, dy)
    if length == 0.0:
        return False
    t = _cast(points, s * np_, origin[s], cells[s], shape[s, 0], shape[s, 1], start, s * nc_, items, s * ni_,
              skip, s * nk_, px, py, dx / length, dy / length, length, 1e-12 * max(length, 1.0))
    return t < length * (1.0 - 1e-12)


@nb.njit(cache=True, inline="always")
def _scan_cell(pts, pb, start, items, ib, c, px, py, best, best_j, best_t):
    """Fold cell c's segments into the best (squared distance, then lowest id) so far."""
    for k in range(start[c], start[c + 1]):
        j = items[ib + k]
        d2, t = _point_segment(px, py, pts[pb + j, 0], pts[pb + j, 1], pts[pb + j + 1, 0], pts[pb + j + 1, 1])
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


@nb.njit(cache=True)
def nearest_segment_pruned(pts, origin, cell, nx, ny, start, items, px, py, pb, sb, ib, skip, kb):
    """spatial.nearest_segment (same rings, same stop, same answer: segment, t, squared distance),
    skipping the parts of a ring (edge columns, edge rows, cells) farther from p than the best so far.

    A segment's nearest point to p lies in a cell the segment is listed in, so a skipped box
    hides no segment closer than the best; the best after each ring, hence the stop, is the
    reference's. The margin keeps rounding on the safe side, and ties resolve by the lowest id
    whatever the order, as in the reference.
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
def _clearance(bank, s, x, y, reach):
    """As spatial._sdf_kernel for one query: signed distance to the wall, capped at +-reach."""
    points, n_points, origin, cells, shape, start, items, skip, np_, nc_, ni_, nk_, slot_row = bank
    s = slot_row[s]
    j, t, d2 = nearest_segment_pruned(points, origin[s], cells[s], shape[s, 0], shape[s, 1], start, items,
                                      x, y, s * np_, s * nc_, s * ni_, skip, s * nk_)
    sign = _side_sign(points, s * np_, n_points[s] - 1, j, t, x, y)
    return sign * min(np.sqrt(d2), reach)


@nb.njit(cache=True)
def _post_step_env(b, bank, state, integral, prev_state, climber, normal, velocity, t, max_steps, action, last_action,
                   others, uav_dirs, climber_dirs, obs_start, K, obs, f, flags, terms, rewards, needs_reset):
    """Environment b of `post_step` (one row of every output)."""
    N = action.shape[1]
    R_u = uav_dirs.shape[0]
    R_c = climber_dirs.shape[0]
    reach = K[K_REACH]
    l = K[K_L]
    zc = K[K_ZC]
    vmax = K[K_MAX_SPEED]
    # A UAV whose state diverged inside the step keeps its last finite state (and is terminated).
    for i in range(N):
        k = b * N + i
        finite = True
        for j in range(state.shape[1]):
            finite = finite and math.isfinite(state[k, j])
        for j in range(integral.shape[1]):
            finite = finite and math.isfinite(integral[k, j])
        flags[B_DIVERGED, b, i] = not finite
        if not finite:
            for j in range(state.shape[1]):
                state[k, j] = prev_state[k, j]
            for j in range(integral.shape[1]):
                integral[k, j] = 0.0
    cx = climber[b, t[b], 0]
    cy = climber[b, t[b], 1]
    ex = cx + K[K_STANDOFF] * normal[b, t[b], 0]
    ey = cy + K[K_STANDOFF] * normal[b, t[b], 1]
    o_rel, o_vel, o_rp, o_yaw, o_rates, o_look, o_cv, o_oth, o_ur, o_cr, o_act = (
        obs_start[0], obs_start[1], obs_start[2], obs_start[3], obs_start[4], obs_start[5], obs_start[6],
        obs_start[7], obs_start[8], obs_start[9], obs_start[10])
    # The climber's range readings, shared by the env's UAVs.
    for r in range(R_c):
        h = _ray(bank, b, ex, ey, climber_dirs[r], reach) / reach
        for i in range(N):
            obs[b, i, o_cr + r] = h
    failed = False
    for i in range(N):
        k = b * N + i
        x, y, z = state[k, 0], state[k, 1], state[k, 2]
        roll, pitch, yaw = state[k, 6], state[k, 7], state[k, 8]
        # measure()
        occluded = _blocked(bank, b, ex, ey, x, y)
        crossed = _blocked(bank, b, prev_state[k, 0], prev_state[k, 1], x, y)
        look = math.atan2(ey - y, ex - x) - yaw
        in_fov = abs(_wrap(look)) <= K[K_HALF_FOV]
        clear = _clearance(bank, b, x, y, reach)
        contact = clear < K[K_CONTACT] or crossed
        rx, ry, rz = x - ex, y - ey, z - zc
        dist = np.sqrt(rx * rx + ry * ry + rz * rz)
        lost = np.hypot(rx, ry) > K[K_LOST] or abs(rz) > K[K_BAND]
        nearest = np.inf
        gap = np.pi
        if N > 1:
            gap = np.inf
            own = math.atan2(ry, rx)
            for j in range(N):
                if j == i:
                    continue
                m = b * N + j
                dx, dy, dz = state[m, 0] - x, state[m, 1] - y, state[m, 2] - z
                nearest = min(nearest, np.sqrt(dx * dx + dy * dy + dz * dz))
                gap = min(gap, abs(_wrap(own - math.atan2(state[m, 1] - ey, state[m, 0] - ex))))
        flipped = abs(roll) > K[K_MAX_TILT] or abs(pitch) > K[K_MAX_TILT]
        terminated = contact or lost or flipped or flags[B_DIVERGED, b, i]
        failed = failed or terminated
        f[F_DISTANCE, b, i] = dist
        f[F_NEAREST, b, i] = nearest
        f[F_CLEARANCE, b, i] = clear
        f[F_GAP, b, i] = gap
        flags[B_OCCLUDED, b, i] = occluded
        flags[B_IN_FOV, b, i] = in_fov
        flags[B_CONTACT, b, i] = contact
        flags[B_LOST, b, i] = lost
        flags[B_TERMINATED, b, i] = terminated
        # reward_terms() and total_reward(), in REWARD_TERMS order
        smooth = state[k, 9] ** 2 + state[k, 10] ** 2
        change = 0.0
        for a in range(action.shape[2]):
            change += (action[b, i, a] - last_action[b, i, a]) ** 2
        terms[0, b, i] = 0.0 if occluded else 1.0
        terms[1, b, i] = 1.0 if in_fov else 0.0
        terms[2, b, i] = -_clip01((K[K_DA] - nearest) / K[K_DA])
        terms[3, b, i] = -_clip01((K[K_DC] - dist) / K[K_DC])
        terms[4, b, i] = -1.0 if contact else -0.0
        terms[5, b, i] = -_clip01((dist - K[K_DC]) / K[K_SLACK])
        terms[6, b, i] = min(gap / K[K_SPREAD_UNIT], 1.0)
        terms[7, b, i] = -(smooth + change)
        total = 0.0
        for n in range(terms.shape[0]):
            total += K[K_WEIGHTS + n] * terms[n, b, i]
        rewards[b, i] = total
        # observe()
        obs[b, i, o_rel] = (x - cx) / l
        obs[b, i, o_rel + 1] = (y - cy) / l
        obs[b, i, o_rel + 2] = (z - zc) / l
        for a in range(3):
            obs[b, i, o_vel + a] = state[k, 3 + a] / vmax
            obs[b, i, o_rates + a] = state[k, 9 + a] / np.pi
        obs[b, i, o_rp] = roll
        obs[b, i, o_rp + 1] = pitch
        obs[b, i, o_yaw] = np.sin(yaw)
        obs[b, i, o_yaw + 1] = np.cos(yaw)
        obs[b, i, o_look] = np.sin(look)
        obs[b, i, o_look + 1] = np.cos(look)
        obs[b, i, o_cv] = velocity[b, t[b], 0] / vmax
        obs[b, i, o_cv + 1] = velocity[b, t[b], 1] / vmax
        for n in range(N - 1):
            m = b * N + others[i, n]
            for a in range(3):
                obs[b, i, o_oth + 3 * n + a] = (state[m, a] - state[k, a]) / l
        for r in range(R_u):
            obs[b, i, o_ur + r] = _ray(bank, b, x, y, uav_dirs[r], reach) / reach
        for a in range(action.shape[2]):
            obs[b, i, o_act + a] = action[b, i, a]
    # The episode ends for all UAVs when one is terminated (the others truncated) or at the time limit.
    time_up = t[b] >= max_steps and not failed
    for i in range(N):
        flags[B_TRUNCATED, b, i] = (failed and not flags[B_TERMINATED, b, i]) or time_up
    if failed or time_up:
        needs_reset[b] = True


@nb.njit(cache=True, parallel=True)
def _post_step_parallel(bank, state, integral, prev_state, climber, normal, velocity, t, max_steps, action,
                        last_action, others, uav_dirs, climber_dirs, obs_start, K, obs, f, flags, terms, rewards,
                        needs_reset):
    for b in nb.prange(action.shape[0]):
        _post_step_env(b, bank, state, integral, prev_state, climber, normal, velocity, t, max_steps, action,
                       last_action, others, uav_dirs, climber_dirs, obs_start, K, obs, f, flags, terms, rewards,
                       needs_reset)


@nb.njit(cache=True)
def _post_step_serial(bank, state, integral, prev_state, climber, normal, velocity, t, max_steps, action,
                      last_action, others, uav_dirs, climber_dirs, obs_start, K, obs, f, flags, terms, rewards,
                      needs_reset):
    for b in range(action.shape[0]):
        _post_step_env(b, bank, state, integral, prev_state, climber, normal, velocity, t, max_steps, action,
                       last_action, others, uav_dirs, climber_dirs, obs_start, K, obs, f, flags, terms, rewards,
                       needs_reset)


def post_step(
    bank: tuple, state: np.ndarray, integral: np.ndarray, prev_state: np.ndarray, climber: np.ndarray,
    normal: np.ndarray, velocity: np.ndarray, t: np.ndarray, max_steps: int, action: np.ndarray,
    last_action: np.ndarray, others: np.ndarray, uav_dirs: np.ndarray, climber_dirs: np.ndarray,
    obs_start: np.ndarray, constants: np.ndarray, obs_dim: int, needs_reset: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Measurements (SPEC §3.1 sight lines, eqs. 11-14 clearance), reward terms, episode ends and
    observations of all B environments at step indices `t`, after the dynamics moved the UAVs from
    `prev_state` to `state`, under the clipped `action` (B, N, 4) following `last_action`.

    `bank` is `WallBank._arrays()`; `uav_dirs` and `climber_dirs` are the sensors' `ray_table`s.
    Updates in place: `state` and `integral` (a diverged UAV's rows
    restored), `needs_reset` (set for the environments that ended). Returns observations
    (B, N, obs_dim) float32 (columns past the last slice are left for the caller: the SHS),
    floats (4, B, N) [F_*], flags (7, B, N) [B_*], terms (8, B, N) in REWARD_TERMS order, rewards (B, N).
    """
    B, N = action.shape[:2]
    obs = np.empty((B, N, obs_dim), np.float32)
    f = np.empty((4, B, N))
    flags = np.empty((N_FLAGS, B, N), np.bool_)
    terms = np.empty((len(REWARD_TERMS), B, N))
    rewards = np.empty((B, N))
    queries = B * (N * (len(uav_dirs) + 3) + len(climber_dirs))
    kernel = _post_step_parallel if queries >= PARALLEL_MIN_QUERIES else _post_step_serial
    kernel(bank, state, integral, prev_state, climber, normal, velocity, t, max_steps, action, last_action,
           others, uav_dirs, climber_dirs, obs_start, constants, obs, f, flags, terms, rewards, needs_reset)
    return obs, f, flags, terms, rewards

