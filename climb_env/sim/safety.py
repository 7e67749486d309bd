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
  one (the signed distance's gradient, so this row is the barrier of the clearance itself), the
  first hit of a ray along the velocity, the rock nearest to the look-ahead point p + v tau
  (tau = L + |v| / (2 a_b); a ridge's tip beside the path, between the rays, becomes the nearest
  point only once it is too close to brake for: rugged seed 9, the baseline at 4.7 m/s), and of
  the range sensors' rays (`sensors.uav_rays`, the readings the last step measured; with fewer
  than `safety.filter_rays` sensors, that many rays of its own) within the engagement range (the rock
  that can become the nearest: the other wall of a chimney or of an inside corner); the velocity
  ray and the look-ahead query the wall's coarse copy (`geometry.coarse`: within
  `safety.filter_tolerance` of the wall, the kept distance raised by it); beyond a wall's end,
  the end segment's line (the rock is its half-plane there, as for `queries.signed_distance`);
- UAVs, in 3-D: for another UAV at horizontal distance d_h (direction w) and height difference dz,
  3-D gap d3, the bound b = beta((d3 - pair) / 2) d3 / (d_h + |dz|) holds both the horizontal
  approach w . u <= b (a row) and the vertical one, sign(dz) u_z <= b (a clamp of the vertical
  command, in `_fixed_rows`). Weighted by the direction's components the two add up to at most
  beta((d3 - pair) / 2) along the 3-D direction: each UAV treats the other as rock at half their
  3-D gap (reciprocal: if both obey, each stops before the midpoint). At one altitude this is the
  row on the horizontal gap; a pair stacked in altitude layers keeps its horizontal freedom, which a
  row on the horizontal gap alone took away (and it left the vertical approach unchecked);
- the climber: at horizontal distance d in direction w, moving at v_c (its displacement over the
  coming control period, so the row is exact for a climber at constant velocity),
  w . (u - v_c) <= beta(d - h_climber) - r_c: the same braking curve on the relative velocity,
  h_climber = uav_radius + climber_radius + the climber's body standoff + filter_margin (the
  contact is 3-D, to the body centre at z_c: a horizontal row is conservative). r_c, the
  reserve, is the largest change of the climber's velocity within the loop's recovery time
  (`climber_reserve`, from each trajectory: a start or stop of `stop_and_go`, a turn): a sudden
  change no larger than r_c leaves the relative approach speed on the braking curve;
- speed: an octagon of apothem `safety.max_speed` (so the braking distance stays within the
  sensing range `sensors.ray_range`);
- acceleration, while a rock, UAV or climber row binds (p0, the command's projection onto the
  speed octagon, breaks it, or the current velocity comes within a_b / k of breaking it):
  an octagon inscribed in |A| <= a_h = (g - a_z) tan(max_tilt) around v, with the vertical
  command's downward acceleration limited to a_z (a descent lowers the tilt budget) and, at the
  waypoint level, its upward one too (thrust kept for the tilt; see `pack_filter`), so that the
  tilt clamp of the cascade never shrinks the braking acceleration.

beta follows from the closed loop v' = k (u - v): along the braking curve the required
deceleration is a_b, which a first-order loop tracks with a lag of a_b / k in speed; the
attitude loop (a ramp lag of att_k2 / att_k1), the motor lag and the held command (one control
period) add their delays, so L = 1 / k + att_k2 / att_k1 + tau_motor + dt + latency_margin.

C is a convex polygon (`safety_polygon.project`: exact, no iteration). An empty polygon means no
command meets every row: the UAV brakes to a hover (deceleration a_h cos(pi/8) opposite its
velocity) and `braking` says so. A command in C passes unchanged, bit for bit.

Rays, the velocity ray and the look-ahead search run lazily, with the result of running all of
them (`S_ALL_RAYS`; tests/sim/test_safety.py compares the two): every such row has
h >= beta(d - h_safe - 2 e) = h_min (its rock is no nearer than the nearest rock, d; e =
`safety.filter_tolerance`: a hit on the coarse copy is at least d - e away and its row keeps e
more). While no row of
the nearest rock, the UAVs or the climber binds, a row along r is needed only if it could break
p0 or flag the band, r . p0 > h_min or r . v > h_min - a_b / k (for the look-ahead, whose
direction is unknown before its search, |p0| and |v| bound r . p0 and r . v). Once a row binds
the result lies in the acceleration octagon, inside the disc of radius a_h / (k cos(pi/8))
around v: only rows with r . v + that radius > h_min can cut it. A ray is cast only as far as a
hit can matter (beta(hit - h_safe) below the larger of those bounds), the look-ahead is not
searched where the grid shows no rock that near, and the projection clips the acceleration
octagon first and skips rows that cannot cut its disc. When no row binds, p0 meets every row
and is the projection.

The nearest rock (the most expensive query) is the one `kernels.post_step` found for the
clearance at the end of the last step, and the sensors' readings are the ones it measured for the
observation: `nearest_record.NearestRecord` owns that record and the filter uses it only for a UAV
still at the very point it was found for (compared bit for bit; a reset or a new wall bank
forgets it), else searches and casts again: the same queries, the same answers.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from climb_env.config.limits import START_SLACK
from climb_env.config.schema import EnvConfig
from climb_env.flight.cascade import LEVEL_POSITION, LEVEL_VELOCITY
from climb_env.flight.dynamics import QuadrotorParams
from climb_env.geometry.bank_queries import ray_table
from climb_env.geometry.queries import PARALLEL_MIN_QUERIES
from climb_env.geometry.coarse import CoarseWalls
from climb_env.geometry.wall_bank import BankArrays
from climb_env.sim.nearest_record import NR_RAYS
from climb_env.sim.step_data import Episode, RunConstants, StepState, check_groups
from climb_env.sim.safety_kernels import (
    N_FILTER_CONSTANTS,
    S_ACCEL,
    S_ALL_RAYS,
    S_BRAKE,
    S_CLIMBER,
    S_DT,
    S_K,
    S_KI_XY,
    S_KI_Z,
    S_KZ,
    S_LATENCY,
    S_LEVEL,
    S_PAIR,
    S_RANGE,
    S_RATIO,
    S_RATIO_Z,
    S_ROCK,
    S_SENSOR_RAYS,
    S_SPEED,
    S_TOLERANCE,
    S_VERTICAL,
    S_VERTICAL_UP,
    filter_envs_parallel,
    filter_envs_serial,
    rows_of_uav,
)
from climb_env.sim.safety_polygon import OCTAGON_STRETCH

#: The levels the filter acts on; `attitude` and `rotor` commands pass unfiltered.
FILTERED_LEVELS = (LEVEL_POSITION, LEVEL_VELOCITY)
def latency(config: EnvConfig, params: QuadrotorParams) -> float:
    """L, s: the velocity loop's lag 1 / k, the attitude loop's ramp lag att_k2 / att_k1, the motor
    lag, one control period (the command is held) and `safety.latency_margin`."""
    c = config.control
    k = c.vel_k if config.action_type == "velocity" else c.xy_k2
    return (1.0 / k + c.att_k2 / c.att_k1 + params.motor_time_constant + config.control_dt
            + config.safety.latency_margin)


def beta(h: float, config: EnvConfig, params: QuadrotorParams) -> float:
    """beta(h), m/s: the largest approach speed at distance h beyond the kept distance."""
    a = config.safety.brake_accel
    return math.sqrt(2.0 * a * max(h, 0.0)) - a * latency(config, params)


def hover_standoff(config: EnvConfig, params: QuadrotorParams) -> float:
    """Beyond h_safe, the distance where beta = 0: the closest a UAV may hover to the rock, m."""
    return 0.5 * config.safety.brake_accel * latency(config, params) ** 2


def engagement_range(config: EnvConfig, params: QuadrotorParams) -> float:
    """The rock distance beyond which no rock row can bind a command within the speed octagon, m."""
    s = config.safety
    fastest = s.max_speed * OCTAGON_STRETCH + s.brake_accel * latency(config, params)
    return rock_distance(config) + s.filter_tolerance + fastest**2 / (2.0 * s.brake_accel)


def rock_distance(config: EnvConfig) -> float:
    """h_safe: the rock distance the barrier keeps (contact distance plus `safety.filter_margin`), m."""
    s = config.safety
    return s.uav_radius + s.contact_margin + s.filter_margin


def start_clearance(config: EnvConfig) -> float:
    """The rock clearance of a UAV's start position (`starts.start_positions`), m: twice the contact
    distance (uav_radius + contact_margin) plus the start sampler's slack `limits.START_SLACK`."""
    s = config.safety
    return 2.0 * (s.uav_radius + s.contact_margin) + START_SLACK


def climber_distance(config: EnvConfig, body_standoff: float) -> float:
    """h_climber: the horizontal distance from the climber's wall point the barrier keeps, m: the
    contact distance (uav_radius + climber_radius, to the body centre `body_standoff` into the air)
    plus `safety.filter_margin`."""
    s = config.safety
    return s.uav_radius + s.climber_radius + body_standoff + s.filter_margin


def nominal_climber_speed(config: EnvConfig) -> float:
    """The climber's top speed the start check assumes, m/s: `climber.speed` (`constant`,
    `stop_and_go`); for `random`, speed (1 + 2 random_variation) (two standard deviations)."""
    c = config.climber
    return c.speed * (1.0 + 2.0 * c.random_variation) if c.profile == "random" else c.speed


def reserve_window(config: EnvConfig, params: QuadrotorParams) -> float:
    """The loop's recovery time, s: the latency plus the time to brake from the top speed."""
    s = config.safety
    return latency(config, params) + s.max_speed * OCTAGON_STRETCH / s.brake_accel


def climber_reserve(positions: np.ndarray, config: EnvConfig, params: QuadrotorParams) -> float:
    """r_c, m/s: an upper bound of the change of the climber's velocity (its displacements over
    the control periods, from `positions` (T + 1, 2)) within any `reserve_window`: the diameter of
    the box the velocity spans in each window, and at most twice its top speed."""
    dt = config.control_dt
    velocity = np.diff(positions, axis=0) / dt
    if len(velocity) < 2:
        return 0.0
    lags = math.ceil(reserve_window(config, params) / dt)
    size = min(lags + 1 + lags % 2, 2 * (len(velocity) // 2) + 1)  # odd: a centred window holds any lag <= lags
    span = [maximum_filter1d(velocity[:, a], size, mode="nearest") - minimum_filter1d(velocity[:, a], size,
            mode="nearest") for a in range(2)]
    top = float(np.sqrt((velocity**2).sum(axis=1)).max())
    return min(float(np.sqrt(span[0] ** 2 + span[1] ** 2).max()), 2.0 * top)


def check_feasible(config: EnvConfig, params: QuadrotorParams, body_standoff: float) -> None:
    """ValueError naming the keys of a safety configuration that cannot be met (`body_standoff`:
    the climber's body centre from its wall point, m)."""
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
    # The starts keep `start_clearance` from the rock and da + 0.5 from each other; a UAV at rest there
    # must be allowed to hover (beta >= 0).
    standoff = hover_standoff(config, params)
    start_room = start_clearance(config)
    # The rows made on the coarse copy keep up to 2 filter_tolerance more (geometry/coarse.py).
    kept = rock_distance(config) + 2.0 * s.filter_tolerance + standoff
    if kept >= start_room:
        raise ValueError(
            f"safety.filter_margin ({s.filter_margin} m) with safety.filter_tolerance, safety.brake_accel and "
            f"safety.latency_margin keeps {kept:.3g} m from the rock, not below the start clearance "
            f"{start_room:.3g} m (2 (safety.uav_radius + safety.contact_margin) + 0.5): no start satisfies it")
    # The starts lie >= geometry.dc + 0.5 from the climber: a UAV at rest there must meet the climber
    # row with the climber at its top speed V towards it and the largest reserve, 2 V.
    speed = nominal_climber_speed(config)
    room = beta(config.geometry.dc + 0.5 - climber_distance(config, body_standoff), config, params)
    if room < 3.0 * speed:
        raise ValueError(
            f"climber.speed ({config.climber.speed} m/s, a top speed of {speed:.3g}) needs 3 x {speed:.3g} m/s of "
            f"braking room at the start distance geometry.dc + 0.5 = {config.geometry.dc + 0.5} m from the climber, "
            f"which keeps safety.uav_radius + safety.climber_radius + safety.filter_margin (+ {body_standoff} m) "
            f"and leaves {room:.3g} m/s: no start satisfies the climber row")
    pair = 2.0 * s.uav_radius + s.pair_margin + 2.0 * standoff
    if pair >= config.geometry.da + 0.5:
        raise ValueError(f"safety.pair_margin ({s.pair_margin} m) keeps UAVs {pair:.3g} m apart, not below the "
                         f"start spacing geometry.da + 0.5 = {config.geometry.da + 0.5} m: no start satisfies it")


def pack_filter(config: EnvConfig, params: QuadrotorParams, body_standoff: float) -> np.ndarray:
    """The filter's scalars (S_* indices) for the config's level; checks feasibility first."""
    check_feasible(config, params, body_standoff)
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
    out[S_CLIMBER] = climber_distance(config, body_standoff)
    out[S_DT] = config.control_dt
    out[S_ALL_RAYS] = 0.0
    out[S_TOLERANCE] = s.filter_tolerance
    out[S_SENSOR_RAYS] = float(uses_sensor_rays(config))
    return out


def uses_sensor_rays(config: EnvConfig) -> bool:
    """The filter's fixed rays are the range sensors' (`sensors.uav_rays` >= `safety.filter_rays`)."""
    return config.sensors.uav_rays >= config.safety.filter_rays


def filter_rays(config: EnvConfig, sensor_table: np.ndarray) -> np.ndarray:
    """The filter's fixed rays (`bank_queries.ray_table`): the range sensors' `sensor_table` when
    `uses_sensor_rays`, else `safety.filter_rays` directions of its own (cast every step), offset by
    half a step from the sensors' so that the two sample the rock at different angles."""
    k = config.safety.filter_rays
    if uses_sensor_rays(config) or k == 0:
        return sensor_table if k else np.zeros((0, 4))
    ang = 2.0 * np.pi * (np.arange(k) + 0.5) / k
    return ray_table(np.c_[np.cos(ang), np.sin(ang)])


def filter_commands(run: RunConstants, bank: BankArrays, coarse: CoarseWalls, episode: Episode, step: StepState,
                    command: np.ndarray, checked: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Filter the (B*N, width) commands in place, before the cascade, with the constants
    `run.filter` (`pack_filter`) and rays `run.filter_rays` (`filter_rays`); `coarse` is what the
    velocity ray and the look-ahead query (`ClimbCore.coarse_walls`: the walls' coarse copies,
    `geometry.coarse.coarse_wall` at `safety.filter_tolerance`, with each slot's `chunk_circles`);
    the climber at the steps `step.step_count` now, its reserves r_c `episode.climber_reserve`;
    `step.noted`, the nearest rock and the range readings `kernels.post_step` found for each UAV,
    reused where the UAV is still at the point they were found for. Returns (active, braking),
    (B, N) bool: the command was changed; no command met every row and the UAV brakes to a hover.
    `checked`: validate the groups first (ValueError naming the field)."""
    num_envs, n_agents = step.last_action.shape[:2]
    if checked:
        _check_filter_groups(run, bank, coarse, episode, step)
    active = np.empty((num_envs, n_agents), np.bool_)
    braking = np.empty((num_envs, n_agents), np.bool_)
    kernel = filter_envs_parallel if num_envs * n_agents >= PARALLEL_MIN_QUERIES else filter_envs_serial
    kernel(run, bank, coarse, episode, step, command, active, braking)
    return active, braking


def _check_filter_groups(run: RunConstants, bank: BankArrays, coarse: CoarseWalls, episode: Episode,
                         step: StepState) -> None:
    """ValueError naming the field of a group the filter cannot read (`step_data.check_groups`), or a
    record `step.noted` with too few columns for the sensor readings the filter reads from it."""
    num_envs, n_agents = step.last_action.shape[:2]
    check_groups(num_envs, n_agents, run=run, bank=bank, coarse=coarse, episode=episode, step=step)
    if len(run.filter) != N_FILTER_CONSTANTS:
        raise ValueError(f"run.filter has {len(run.filter)} entries, not {N_FILTER_CONSTANTS} (safety.pack_filter)")
    n_rays = len(run.filter_rays) if run.filter[S_SENSOR_RAYS] else 0
    if step.noted.shape[1] < NR_RAYS + n_rays:
        raise ValueError(f"step.noted has {step.noted.shape[1]} columns, not >= {NR_RAYS + n_rays} for {n_rays} "
                         f"sensor rays")


def constraint_rows(run: RunConstants, bank: BankArrays, coarse: CoarseWalls, episode: Episode, step: StepState,
                    command: np.ndarray, env: int, uav: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """The horizontal rows (G, h) the filter imposes on one UAV's command (the rays it casts), its u0
    (2,) and whether it is inside the rock: for tests and diagnostics (the filter projects u0 onto
    G u <= h). Arguments as `filter_commands`."""
    _check_filter_groups(run, bank, coarse, episode, step)
    return rows_of_uav(run, bank, coarse, episode, step, command, env, uav)
