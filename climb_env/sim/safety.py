"""The safety filter of the batched step: a braking-distance barrier on the commanded velocity.

At the `waypoint` and `velocity` levels the position loop commands an acceleration
A = k (u - v) at the start of the step, with u the *equivalent commanded velocity*:
u = v* at the velocity level (k = vel_k); u = v_ff + (k1 e + ki I) / k2 at the waypoint level
(k = k2, e = p* - p, I the integral state). The filter projects u (horizontal part) onto

    C = { u : g_j . u <= h_j for every row j },

the smallest change (Euclidean in u; at the waypoint level a change of the waypoint alone, by
(k2 / k1) (u - u0)), with rows:

- rock: for a rock point q at distance d in direction w (unit, from the UAV), the approach speed
  w . u <= beta(d - h_safe), where beta(h) = sqrt(2 a_b max(h, 0)) - a_b L (the braking curve of
  deceleration a_b, lowered by a_b times the loop's latency L). The points: the exact nearest
  one (the signed distance's gradient, so this row is the barrier of the clearance itself) and
  the first hit of `safety.filter_rays` rays within the engagement range (the rock that can
  become the nearest: the other wall of a chimney or of an inside corner); beyond a wall's end,
  the end segment's line (the rock is its half-plane there, as for `queries.signed_distance`);
- UAVs: each UAV treats another as rock at half their horizontal gap beyond the pair's contact
  distance (reciprocal: if both obey, each stops before the midpoint);
- speed: an octagon of apothem `safety.max_speed` (so the braking distance stays within the
  sensing range `sensors.ray_range`);
- acceleration, while a rock or UAV row binds (the command breaks it, or the current velocity
  comes within a_b / k of breaking it):
  an octagon inscribed in |A| <= a_h = (g - a_z) tan(max_tilt) around v, with the vertical
  command's downward acceleration limited to a_z (a descent lowers the tilt budget) and, at the
  waypoint level, its upward one too (thrust kept for the tilt; see `pack_filter`), so that the
  tilt clamp of the cascade never shrinks the braking acceleration.

beta follows from the closed loop v' = k (u - v): along the braking curve the required
deceleration is a_b, which a first-order loop tracks with a lag of a_b / k in speed; the
attitude loop (a ramp lag of att_k2 / att_k1), the motor lag and the held command (one control
period) add their delays, so L = 1 / k + att_k2 / att_k1 + tau_motor + dt + latency_margin.

C is a convex polygon in the plane: it is built by clipping the speed octagon with every other
row (Sutherland-Hodgman), and the projection is the nearest point of its boundary: exact, in a
bounded number of operations, with no iteration to converge. An empty polygon means no command
meets every row: the UAV brakes to a hover (deceleration a_h cos(pi/8) opposite its velocity)
and `braking` says so. A command in C passes unchanged, bit for bit.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from climb_env.config.schema import EnvConfig
from climb_env.flight.cascade import LEVEL_POSITION, LEVEL_VELOCITY
from climb_env.flight.dynamics import QuadrotorParams
from climb_env.geometry.queries import PARALLEL_MIN_QUERIES, cast_ray_inv, side_sign
from climb_env.geometry.bank_queries import nearest_segment_pruned, ray_table

#: The levels the filter acts on; `attitude` and `rotor` commands pass unfiltered.
FILTERED_LEVELS = (LEVEL_POSITION, LEVEL_VELOCITY)
#: Facets of the speed and acceleration octagons.
OCTAGON = 8
#: An octagon of apothem a lies inside the disc of radius a / cos(pi / 8).
OCTAGON_STRETCH = 1.0 / math.cos(math.pi / OCTAGON)

# Indices of the packed filter constants (`pack_filter`).
(S_LEVEL, S_K, S_KZ, S_RATIO, S_RATIO_Z, S_KI_XY, S_KI_Z, S_BRAKE, S_LATENCY, S_ROCK, S_PAIR, S_SPEED,
 S_ACCEL, S_VERTICAL, S_RANGE, S_VERTICAL_UP) = range(16)
N_FILTER_CONSTANTS = 16


def latency(config: EnvConfig, params: QuadrotorParams) -> float:
    """L, s: the velocity loop's lag 1 / k, the attitude loop's ramp lag att_k2 / att_k1, the motor
    lag, one control period (the command is held) and `safety.latency_margin`."""
    c = config.control
    k = c.vel_k if config.action_type == "velocity" else c.xy_k2
    return (1.0 / k + c.att_k2 / c.att_k1 + params.motor_time_constant + config.control_dt
            + config.safety.latency_margin)


def hover_standoff(config: EnvConfig, params: QuadrotorParams) -> float:
    """Beyond h_safe, the distance where beta = 0: the closest a UAV may hover to the rock, m."""
    return 0.5 * config.safety.brake_accel * latency(config, params) ** 2


def engagement_range(config: EnvConfig, params: QuadrotorParams) -> float:
    """The rock distance beyond which no rock row can bind a command within the speed octagon, m."""
    s = config.safety
    fastest = s.max_speed * OCTAGON_STRETCH + s.brake_accel * latency(config, params)
    return rock_distance(config) + fastest**2 / (2.0 * s.brake_accel)


def rock_distance(config: EnvConfig) -> float:
    """h_safe: the rock distance the barrier keeps (contact distance plus `safety.filter_margin`), m."""
    s = config.safety
    return s.uav_radius + s.contact_margin + s.filter_margin


def check_feasible(config: EnvConfig, params: QuadrotorParams) -> None:
    """ValueError naming the keys of a safety configuration that cannot be met."""
    s, c = config.safety, config.control
    if config.action_type not in ("waypoint", "velocity") or not s.filter:
        return
    g = params.g
    if not s.vertical_accel < (1.0 - c.min_thrust_ratio) * g:
        raise ValueError(f"safety.vertical_accel ({s.vertical_accel}) must be below (1 - control.min_thrust_ratio)"
                         f" g = {(1.0 - c.min_thrust_ratio) * g:.3g} m/s^2")
    budget = (g - s.vertical_accel) * math.tan(c.max_tilt) / OCTAGON_STRETCH
    if s.brake_accel > budget:
        raise ValueError(f"safety.brake_accel ({s.brake_accel} m/s^2) exceeds what the tilt limit allows while "
                         f"braking, (g - safety.vertical_accel) tan(control.max_tilt) cos(pi/8) = {budget:.3g}")
    thrust = params.mass * (g + s.vertical_accel) / math.cos(c.max_tilt)
    available = 4.0 * params.kl * params.w_max**2
    if thrust > 0.9 * available:
        raise ValueError(f"safety.vertical_accel ({s.vertical_accel}) with control.max_tilt needs {thrust:.3g} N, "
                         f"more than 90% of the rotors' {available:.3g} N")
    reach = engagement_range(config, params)
    if reach > config.sensors.ray_range:
        raise ValueError(
            f"the braking distance from safety.max_speed ({s.max_speed} m/s) at safety.brake_accel "
            f"({s.brake_accel} m/s^2), {reach:.3g} m with the latency, exceeds sensors.ray_range "
            f"({config.sensors.ray_range} m)")
    # The starts (ClimbCore._start_positions): rock clearance 2 (uav_radius + contact_margin) + 0.5,
    # spacing da + 0.5; a UAV at rest there must be allowed to hover (beta >= 0).
    standoff = hover_standoff(config, params)
    start_clearance = 2.0 * (s.uav_radius + s.contact_margin) + 0.5
    if rock_distance(config) + standoff >= start_clearance:
        raise ValueError(
            f"safety.filter_margin ({s.filter_margin} m) with safety.brake_accel and safety.latency_margin keeps "
            f"{rock_distance(config) + standoff:.3g} m from the rock, not below the start clearance "
            f"{start_clearance:.3g} m (2 (safety.uav_radius + safety.contact_margin) + 0.5): no start satisfies it")
    pair = 2.0 * s.uav_radius + s.pair_margin + 2.0 * standoff
    if pair >= config.geometry.da + 0.5:
        raise ValueError(f"safety.pair_margin ({s.pair_margin} m) keeps UAVs {pair:.3g} m apart, not below the "
                         f"start spacing geometry.da + 0.5 = {config.geometry.da + 0.5} m: no start satisfies it")


def pack_filter(config: EnvConfig, params: QuadrotorParams) -> np.ndarray:
    """The filter's scalars (S_* indices) for the config's level; checks feasibility first."""
    check_feasible(config, params)
    s, c = config.safety, config.control
    out = np.zeros(N_FILTER_CONSTANTS)
    velocity = config.action_type == "velocity"
    out[S_LEVEL] = LEVEL_VELOCITY if velocity else LEVEL_POSITION
    out[S_K] = c.vel_k if velocity else c.xy_k2
    out[S_KZ] = c.vel_k if velocity else c.z_k2
    out[S_RATIO] = c.xy_k1 / c.xy_k2
    out[S_RATIO_Z] = c.z_k1 / c.z_k2
    out[S_KI_XY] = c.ki / c.xy_k2
    out[S_KI_Z] = c.ki / c.z_k2
    out[S_BRAKE] = s.brake_accel
    out[S_LATENCY] = latency(config, params)
    out[S_ROCK] = rock_distance(config)
    out[S_PAIR] = 2.0 * s.uav_radius + s.pair_margin
    out[S_SPEED] = s.max_speed
    out[S_ACCEL] = (params.g - s.vertical_accel) * math.tan(c.max_tilt) / OCTAGON_STRETCH
    out[S_VERTICAL] = s.vertical_accel
    out[S_RANGE] = engagement_range(config, params)
    # The upward limit keeps thrust in reserve for the tilt (a waypoint far above asks for tens of m/s^2,
    # and the mixer's thrust priority would take the roll/pitch authority the braking needs). At the
    # velocity level it is left open: limited there, random vertical commands sank UAVs out of the
    # altitude band (measured with scripts/random_contact_check.py), and vel_k (u - v) stays moderate.
    out[S_VERTICAL_UP] = np.inf if velocity else s.vertical_accel
    return out


def filter_rays(config: EnvConfig) -> np.ndarray:
    """The filter's ray table (`bank_queries.ray_table`): `safety.filter_rays` directions, offset by half
    a step from the sensors' so that the two sample the rock at different angles."""
    k = config.safety.filter_rays
    ang = 2.0 * np.pi * (np.arange(k) + 0.5) / max(k, 1)
    return ray_table(np.c_[np.cos(ang), np.sin(ang)]) if k else np.zeros((0, 4))


# ------------------------------------------------------------------ kernels
@nb.njit(cache=True, inline="always")
def _beta(h, brake, lag):
    """The largest approach speed at distance h beyond h_safe (the braking curve, lowered by the lag)."""
    return math.sqrt(2.0 * brake * max(h, 0.0)) - brake * lag


@nb.njit(cache=True)
def _desired(state, integral, cmd, k, S):
    """u0 (3): the velocity the command asks for, A = k (u0 - v) at the step's start."""
    if S[S_LEVEL] == LEVEL_VELOCITY:
        return cmd[k, 0], cmd[k, 1], cmd[k, 2]
    r, rz = S[S_RATIO], S[S_RATIO_Z]
    ux = cmd[k, 3] + r * (cmd[k, 0] - state[k, 0]) + S[S_KI_XY] * integral[k, 0]
    uy = cmd[k, 4] + r * (cmd[k, 1] - state[k, 1]) + S[S_KI_XY] * integral[k, 1]
    uz = cmd[k, 5] + rz * (cmd[k, 2] - state[k, 2]) + S[S_KI_Z] * integral[k, 2]
    return ux, uy, uz


@nb.njit(cache=True)
def _rows(bank, b, N, i, state, S, rays, G, H):
    """The speed, rock and UAV rows of UAV i of environment b into G, H: (count, inside the rock)."""
    points, n_points, origin, cells, shape, start, items, skip, np_, nc_, ni_, nk_, slot_row = bank
    k = b * N + i
    x, y = state[k, 0], state[k, 1]
    brake, lag, reach = S[S_BRAKE], S[S_LATENCY], S[S_RANGE]
    m = 0
    for f in range(OCTAGON):
        a = 2.0 * math.pi * f / OCTAGON
        G[m, 0], G[m, 1], H[m] = math.cos(a), math.sin(a), S[S_SPEED]
        m += 1
    s = slot_row[b]
    j, t, d2 = nearest_segment_pruned(points, origin[s], cells[s], shape[s, 0], shape[s, 1], start, items, x, y,
                                      s * np_, s * nc_, s * ni_, skip, s * nk_)
    last = n_points[s] - 2
    inside = side_sign(points, s * np_, last + 1, j, t, x, y) < 0.0
    d = math.sqrt(d2)
    if d >= reach:  # no rock within the engagement range: no rock row can bind
        pass
    elif d > 0.0:
        pb = s * np_ + j
        qx = points[pb, 0] + t * (points[pb + 1, 0] - points[pb, 0])
        qy = points[pb, 1] + t * (points[pb + 1, 1] - points[pb, 1])
        G[m, 0], G[m, 1], H[m] = (qx - x) / d, (qy - y) / d, _beta(d - S[S_ROCK], brake, lag)
        m += 1
    if d < reach and ((j == 0 and t <= 0.0) or (j == last and t >= 1.0)):
        # Beyond a wall's end the rock is the end segment's half-plane (as `queries.signed_distance`).
        pb = s * np_ + j
        ex, ey = points[pb + 1, 0] - points[pb, 0], points[pb + 1, 1] - points[pb, 1]
        length = math.sqrt(ex * ex + ey * ey)
        nx, ny = -ey / length, ex / length  # into the air (left)
        line = nx * (x - points[pb, 0]) + ny * (y - points[pb, 1])
        G[m, 0], G[m, 1], H[m] = -nx, -ny, _beta(line - S[S_ROCK], brake, lag)
        m += 1
    for r in range(rays.shape[0] if d < reach else 0):
        hit = cast_ray_inv(points, s * np_, origin[s], cells[s], shape[s, 0], shape[s, 1], start, s * nc_, items,
                        s * ni_, skip, s * nk_, x, y, rays[r, 0], rays[r, 1], rays[r, 2], rays[r, 3], reach, 0.0)
        if hit < reach:
            G[m, 0], G[m, 1], H[m] = rays[r, 0], rays[r, 1], _beta(hit - S[S_ROCK], brake, lag)
            m += 1
    fastest = S[S_SPEED] * OCTAGON_STRETCH
    for o in range(N):
        if o == i:
            continue
        q = b * N + o
        dx, dy = state[q, 0] - x, state[q, 1] - y
        dist = math.sqrt(dx * dx + dy * dy)
        bound = _beta(0.5 * (dist - S[S_PAIR]), brake, lag)
        if dist > 0.0 and bound < fastest:
            G[m, 0], G[m, 1], H[m] = dx / dist, dy / dist, bound
            m += 1
    return m, inside


@nb.njit(cache=True, inline="always")
def _breaks(G, H, lo, hi, ux, uy):
    """Some row in lo..hi-1 is broken by (ux, uy)."""
    for r in range(lo, hi):
        if G[r, 0] * ux + G[r, 1] * uy > H[r]:
            return True
    return False


@nb.njit(cache=True, inline="always")
def _binding(G, H, m, ux, uy, vx, vy, S):
    """A rock or UAV row binds: the command breaks it, or the velocity is within a_b / k of it (the
    speed band where the UAV relies on the loop's deceleration, which the tilt clamp could shrink)."""
    if _breaks(G, H, OCTAGON, m, ux, uy):
        return True
    band = S[S_BRAKE] / S[S_K]
    for r in range(OCTAGON, m):
        if G[r, 0] * vx + G[r, 1] * vy > H[r] - band:
            return True
    return False


@nb.njit(cache=True)
def _add_accel_rows(G, H, m, vx, vy, S):
    """The acceleration octagon around v: |k (u - v)| inside the tilt budget."""
    reach = S[S_ACCEL] / S[S_K]
    for f in range(OCTAGON):
        a = 2.0 * math.pi * (f + 0.5) / OCTAGON
        c, s = math.cos(a), math.sin(a)
        G[m, 0], G[m, 1], H[m] = c, s, c * vx + s * vy + reach
        m += 1
    return m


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


@nb.njit(cache=True)
def project(G, H, m, ux, uy, px, py, qx, qy):
    """The nearest point to (ux, uy), outside it, of {u : G u <= H} (rows :m, the first OCTAGON the
    speed octagon, which bounds it): (x, y, feasible). Buffers px..qy hold >= m + OCTAGON vertices."""
    n = OCTAGON
    half = math.pi / OCTAGON
    for f in range(OCTAGON):  # the speed octagon's vertices, between facets f and f + 1
        a = 2.0 * math.pi * f / OCTAGON + half
        px[f], py[f] = H[0] * math.cos(a) / math.cos(half), H[0] * math.sin(a) / math.cos(half)
    for r in range(OCTAGON, m):
        n = _clip(px, py, n, G[r, 0], G[r, 1], H[r], qx, qy)
        px, py, qx, qy = qx, qy, px, py
        if n == 0:
            return ux, uy, False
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
    return bx, by, True


@nb.njit(cache=True)
def _filter_env(b, N, bank, state, integral, cmd, S, rays, G, H, px, py, qx, qy, active, braking):
    """Filter the commands of environment b's UAVs in place; set their flags."""
    for i in range(N):
        k = b * N + i
        active[b, i] = False
        braking[b, i] = False
        u0x, u0y, u0z = _desired(state, integral, cmd, k, S)
        vx, vy, vz = state[k, 3], state[k, 4], state[k, 5]
        m, inside = _rows(bank, b, N, i, state, S, rays, G, H)
        binding = _binding(G, H, m, u0x, u0y, vx, vy, S)
        kz_reach = S[S_VERTICAL] / S[S_KZ]
        uz = u0z
        if binding:
            m = _add_accel_rows(G, H, m, vx, vy, S)
            uz = min(max(u0z, vz - kz_reach), vz + S[S_VERTICAL_UP] / S[S_KZ])
        if not inside and uz == u0z and not _breaks(G, H, 0, m, u0x, u0y):
            continue
        if _breaks(G, H, 0, m, u0x, u0y):
            ux, uy, feasible = project(G, H, m, u0x, u0y, px, py, qx, qy)
        else:  # only the vertical budget applies
            ux, uy, feasible = u0x, u0y, True
        if inside or not feasible:
            # No command meets every row: brake to a hover within the tilt budget.
            braking[b, i] = True
            speed = math.sqrt(vx * vx + vy * vy)
            cut = min(speed, S[S_ACCEL] / S[S_K])
            ux, uy = (vx - cut * vx / speed, vy - cut * vy / speed) if speed > 0.0 else (0.0, 0.0)
            uz = min(max(0.0, vz - kz_reach), vz + S[S_VERTICAL_UP] / S[S_KZ])
        active[b, i] = True
        if S[S_LEVEL] == LEVEL_VELOCITY:
            cmd[k, 0], cmd[k, 1], cmd[k, 2] = ux, uy, uz
        else:  # move the waypoint only: A = k1 (p* - p) + ..., so u moves by (k1 / k2) dp*
            cmd[k, 0] += (ux - u0x) / S[S_RATIO]
            cmd[k, 1] += (uy - u0y) / S[S_RATIO]
            cmd[k, 2] += (uz - u0z) / S[S_RATIO_Z]


@nb.njit(cache=True, parallel=True)
def _filter_parallel(bank, state, integral, cmd, S, rays, N, active, braking):
    rows = OCTAGON * 2 + 2 + rays.shape[0] + N
    for b in nb.prange(active.shape[0]):
        G, H = np.empty((rows, 2)), np.empty(rows)
        px, py, qx, qy = np.empty(rows + OCTAGON), np.empty(rows + OCTAGON), np.empty(rows + OCTAGON), np.empty(
            rows + OCTAGON)
        _filter_env(b, N, bank, state, integral, cmd, S, rays, G, H, px, py, qx, qy, active, braking)


@nb.njit(cache=True)
def _filter_serial(bank, state, integral, cmd, S, rays, N, active, braking):
    rows = OCTAGON * 2 + 2 + rays.shape[0] + N
    G, H = np.empty((rows, 2)), np.empty(rows)
    px, py, qx, qy = np.empty(rows + OCTAGON), np.empty(rows + OCTAGON), np.empty(rows + OCTAGON), np.empty(
        rows + OCTAGON)
    for b in range(active.shape[0]):
        _filter_env(b, N, bank, state, integral, cmd, S, rays, G, H, px, py, qx, qy, active, braking)


def filter_commands(
    bank: tuple, state: np.ndarray, integral: np.ndarray, command: np.ndarray, constants: np.ndarray,
    rays: np.ndarray, num_envs: int, n_agents: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Filter the (B*N, width) commands in place, before the cascade; `bank` is WallBank.arrays(),
    `constants` from `pack_filter`, `rays` from `filter_rays`. Returns (active, braking), (B, N)
    bool: the command was changed; no command met every row and the UAV brakes to a hover."""
    active = np.empty((num_envs, n_agents), np.bool_)
    braking = np.empty((num_envs, n_agents), np.bool_)
    kernel = _filter_parallel if num_envs * n_agents >= PARALLEL_MIN_QUERIES else _filter_serial
    kernel(bank, state, integral, command, constants, rays, n_agents, active, braking)
    return active, braking


@nb.njit(cache=True)
def _constraint_rows(bank, b, N, i, state, integral, cmd, S, rays):
    rows = OCTAGON * 2 + 2 + rays.shape[0] + N
    G, H = np.empty((rows, 2)), np.empty(rows)
    k = b * N + i
    u0x, u0y, _ = _desired(state, integral, cmd, k, S)
    m, inside = _rows(bank, b, N, i, state, S, rays, G, H)
    binding = _binding(G, H, m, u0x, u0y, state[k, 3], state[k, 4], S)
    if binding:
        m = _add_accel_rows(G, H, m, state[k, 3], state[k, 4], S)
    return G[:m].copy(), H[:m].copy(), np.array([u0x, u0y]), inside


def constraint_rows(
    bank: tuple, env: int, uav: int, n_agents: int, state: np.ndarray, integral: np.ndarray, command: np.ndarray,
    constants: np.ndarray, rays: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """The horizontal rows (G, h) the filter imposes on one UAV's command, its u0 (2,) and whether
    it is inside the rock: for tests and diagnostics (the filter projects u0 onto G u <= h)."""
    return _constraint_rows(bank, env, n_agents, uav, state, integral, command, constants, rays)
