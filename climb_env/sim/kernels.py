"""The task of `climb_env.sim.task` as fused numba kernels, for all B environments at once.

Each piece mirrors one numpy function of the task (tests/sim/test_step_kernels.py holds them equal):

| kernel piece | numpy spelling                                        |
|--------------|-------------------------------------------------------|
| `_decode`    | `task.decode_actions` (the action table)              |
| `_measure`   | `sim.reference.measure` (SPEC §3.1 sight lines, eqs. 11-14 clearance, contacts) |
| `_terms`     | `task.reward_terms` and `task.total_reward`           |
| `_ends`      | `task.episode_ends`                                   |
| `_observe`   | `sim.reference.observe` (the observation table of `env.py`) |

`pre_step` decodes the actions; `post_step` measures, rewards, ends and observes after the
dynamics moved the UAVs; `observe` and `measure` make the first observation and measurement after
a reset with the same `_observe` and `_measure` as the step. At B = 1 the numpy spelling is ~100
small array calls, here one call; for large B the environments run in parallel.

The entry points take the step's named groups (`step_data`: `RunConstants`, `Episode`, `StepState`,
`Moved`; the walls as `wall_bank.BankArrays`) and check them (`checked=True`: ValueError naming the
field); the per-environment loops are compiled without reference counting (`_nrt=False`: they
allocate nothing), so the sensor rays' queries pay no atomic counts per ray.

A reward term that needs a new measurement touches, besides its weight in `config/schema.py`'s
`RewardWeights`: `task.py` (its `StepQuantities` field, its line in the numpy `measure` and in
`reward_terms`) and this one (an F_* or B_* row written by `_measure`, read by `_terms` and
`quantities`; the reset's infos use the same kernel): three files.
"""

from __future__ import annotations

import math

from typing import NamedTuple

import numba as nb
import numpy as np

from climb_env.flight.cascade import COMMAND_WIDTH, LEVEL_ATTITUDE, LEVEL_POSITION, LEVEL_VELOCITY
from climb_env.geometry.angles import wrap_angle
from climb_env.geometry.bank_queries import bank_blocked, bank_nearest, bank_ray
from climb_env.geometry.queries import PARALLEL_MIN_QUERIES
from climb_env.geometry.wall_bank import BankArrays
from climb_env.sim.nearest_record import NR_RAYS, note_nearest, noted_width
from climb_env.sim.step_data import Episode, Moved, RunConstants, StepState, check_groups
from climb_env.sim.task import (
    E_CLIMBER_CONTACT, E_FLIPPED, E_LOST, E_MATE_ENDED, E_NONE, E_ROCK_CONTACT, E_TIME_LIMIT, E_UAV_CONTACT,
    O_ACTION, O_CLIMBER_RANGES, O_CV, O_LOOK, O_OTHERS, O_REL, O_RATES, O_RP, O_UAV_RANGES, O_VEL, O_YAW,
    REWARD_TERMS, S_ALTITUDE, S_MAX_SPEED, S_THRUST, S_TILT, S_W_MAX, S_WAYPOINT, S_WEIGHT, S_YAW_OFFSET, S_ZC,
    T_COMPACTNESS, T_FIELD_OF_VIEW, T_FILTER_ACTIVITY, T_LINE_OF_SIGHT, T_SEPARATION, T_SMOOTHNESS, T_SPREAD,
    T_TARGET_DISTANCE, T_WALL_CONTACT, StepQuantities, TermScales,
)

# Indices of the packed float constants (`pack_constants`).
(K_REACH, K_L, K_ZC, K_MAX_SPEED, K_HALF_FOV, K_CONTACT, K_LOST, K_BAND, K_DA, K_DC, K_SLACK, K_SPREAD_UNIT,
 K_MAX_TILT, K_STANDOFF, K_UAV_CONTACT, K_CLIMBER_CONTACT) = range(16)
K_WEIGHTS = 16  #: the reward weights, in REWARD_TERMS order, follow
N_CONSTANTS = K_WEIGHTS + len(REWARD_TERMS)
# Rows of the float / bool measurement outputs.
F_DISTANCE, F_NEAREST, F_CLEARANCE, F_GAP = range(4)
N_FLOATS = 4
(B_OCCLUDED, B_IN_FOV, B_CONTACT, B_LOST, B_UAV_CONTACT, B_CLIMBER_CONTACT, B_TERMINATED, B_TRUNCATED,
 B_DIVERGED) = range(9)
N_FLAGS = 9


def pack_constants(config, max_tilt: float, standoff: float) -> np.ndarray:  # noqa: ANN001 (an EnvConfig)
    """The scenario's scalars as one float64 array, indexed by the K_* constants."""
    g, s = config.geometry, config.safety
    scales = TermScales.of(config)
    out = np.empty(N_CONSTANTS)
    out[K_REACH] = config.sensors.ray_range
    out[K_L] = g.shs_radius
    out[K_ZC] = g.climber_height
    out[K_MAX_SPEED] = config.action.max_speed
    out[K_HALF_FOV] = 0.5 * np.deg2rad(config.camera.fov_deg)
    out[K_CONTACT] = s.uav_radius + s.contact_margin
    out[K_LOST] = s.lost_distance
    out[K_BAND] = s.altitude_band
    out[K_DA] = scales.da
    out[K_DC] = scales.dc
    out[K_SLACK] = scales.compactness_slack
    out[K_SPREAD_UNIT] = scales.spread_unit
    out[K_MAX_TILT] = max_tilt
    out[K_STANDOFF] = standoff
    out[K_UAV_CONTACT] = 2.0 * s.uav_radius
    out[K_CLIMBER_CONTACT] = s.uav_radius + s.climber_radius
    out[K_WEIGHTS:] = config.reward.pack()
    return out


#: The one angle wrap, as a jitted function here: called through its `register_jitable` overload, the
#: stores that `_clearance_noted` makes after it in `_measure` were dropped (numba 0.68; the
#: nearest-rock record stayed NaN, tests/sim/test_safety_shortcuts.py).
_wrap = nb.njit(cache=True, inline="always")(wrap_angle)


@nb.njit(cache=True, inline="always")
def _clip01(x):
    return min(max(x, 0.0), 1.0)


# ------------------------------------------------------------------------------ before the dynamics
@nb.njit(cache=True, inline="always")
def _decode(a, b, i, k, state, cx, cy, vx, vy, level, S, cmd):
    """task.decode_actions for UAV i of environment b (state row k): the command row k."""
    yaw = math.atan2(cy - state[k, 1], cx - state[k, 0]) + a[b, i, 3] * S[S_YAW_OFFSET]
    if level == LEVEL_POSITION:  # target xyz, feed-forward velocity xyz, yaw
        cmd[k, 0] = cx + S[S_WAYPOINT] * a[b, i, 0]
        cmd[k, 1] = cy + S[S_WAYPOINT] * a[b, i, 1]
        cmd[k, 2] = S[S_ZC] + S[S_ALTITUDE] * a[b, i, 2]
        cmd[k, 3] = vx
        cmd[k, 4] = vy
        cmd[k, 5] = 0.0
        cmd[k, 6] = yaw
    elif level == LEVEL_VELOCITY:
        for j in range(3):
            cmd[k, j] = S[S_MAX_SPEED] * a[b, i, j]
        cmd[k, 3] = yaw
    elif level == LEVEL_ATTITUDE:  # thrust, roll, pitch
        cmd[k, 0] = S[S_WEIGHT] * (1.0 + S[S_THRUST] * a[b, i, 0])
        cmd[k, 1] = S[S_TILT] * a[b, i, 1]
        cmd[k, 2] = S[S_TILT] * a[b, i, 2]
        cmd[k, 3] = yaw
    else:  # rotor speeds
        for j in range(4):
            cmd[k, j] = 0.5 * (a[b, i, j] + 1.0) * S[S_W_MAX]


@nb.njit(cache=True)
def _pre_step(actions, run, episode, step, a, t_next, prev_state, cmd):
    B, N, D = actions.shape
    state, climber, velocity = step.state, episode.climber_xy, episode.climber_velocity
    for b in range(B):
        t = min(step.step_count[b] + 1, run.max_steps)
        t_next[b] = t
        for i in range(N):
            k = b * N + i
            for j in range(D):
                a[b, i, j] = min(max(actions[b, i, j], -1.0), 1.0)
            for j in range(state.shape[1]):
                prev_state[k, j] = state[k, j]
            _decode(a, b, i, k, state, climber[b, t, 0], climber[b, t, 1], velocity[b, t, 0], velocity[b, t, 1],
                    run.level, run.command_scales, cmd)


def pre_step(actions: np.ndarray, run: RunConstants, episode: Episode, step: StepState,
             checked: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The control inputs of one step: clipped actions (B, N, 4), the next step indices (B,), a copy
    of the flight state, and the commands (B*N, width) for the climber at the next step. `checked`:
    validate the groups first (`step_data.check_groups`; the core's own groups are valid by
    construction)."""
    B, N, D = actions.shape
    if checked:
        check_groups(B, N, run=run, episode=episode, step=step)
    a = np.empty((B, N, D))
    t_next = np.empty(B, np.int64)
    prev_state = np.empty_like(step.state)
    cmd = np.empty((B * N, COMMAND_WIDTH[run.level]))
    _pre_step(actions, run, episode, step, a, t_next, prev_state, cmd)
    return a, t_next, prev_state, cmd


# ------------------------------------------------------------------------------- after the dynamics
@nb.njit(cache=True, inline="always")
def _restore_diverged(b, N, state, integral, prev_state, flags):
    """A UAV whose state diverged inside the step keeps its last finite state (and is terminated)."""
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


@nb.njit(cache=True, inline="always")
def _clearance_noted(bank, b, k, x, y, reach, noted):
    """`bank_queries.bank_clearance` at (x, y), noting the nearest rock in row k of the record
    (`nearest_record`)."""
    j, t, d2, sign, qx, qy = bank_nearest(bank, b, x, y)
    note_nearest(noted, k, x, y, j, t, d2, sign, qx, qy)
    return sign * min(np.sqrt(d2), reach)


@nb.njit(cache=True, inline="always")
def _measure(bank, b, i, N, state, prev_state, ex, ey, K, f, flags, noted):
    """reference.measure for UAV i of environment b: writes its rows of f and flags."""
    k = b * N + i
    x, y, z = state[k, 0], state[k, 1], state[k, 2]
    occluded = bank_blocked(bank, b, ex, ey, x, y)
    crossed = bank_blocked(bank, b, prev_state[k, 0], prev_state[k, 1], x, y)
    in_fov = abs(_wrap(math.atan2(ey - y, ex - x) - state[k, 8])) <= K[K_HALF_FOV]
    clear = _clearance_noted(bank, b, k, x, y, K[K_REACH], noted)
    rx, ry, rz = x - ex, y - ey, z - K[K_ZC]
    dist = np.sqrt(rx * rx + ry * ry + rz * rz)
    nearest = np.inf
    gap = np.pi
    if N > 1:
        gap = np.inf
        own = math.atan2(ry, rx)
        for o in range(N):
            if o == i:
                continue
            m = b * N + o
            dx, dy, dz = state[m, 0] - x, state[m, 1] - y, state[m, 2] - z
            nearest = min(nearest, np.sqrt(dx * dx + dy * dy + dz * dz))
            gap = min(gap, abs(_wrap(own - math.atan2(state[m, 1] - ey, state[m, 0] - ex))))
    f[F_DISTANCE, b, i] = dist
    f[F_NEAREST, b, i] = nearest
    f[F_CLEARANCE, b, i] = clear
    f[F_GAP, b, i] = gap
    flags[B_OCCLUDED, b, i] = occluded
    flags[B_IN_FOV, b, i] = in_fov
    flags[B_CONTACT, b, i] = clear < K[K_CONTACT] or crossed
    flags[B_LOST, b, i] = np.hypot(rx, ry) > K[K_LOST] or abs(rz) > K[K_BAND]
    flags[B_UAV_CONTACT, b, i] = nearest < K[K_UAV_CONTACT]
    flags[B_CLIMBER_CONTACT, b, i] = dist < K[K_CLIMBER_CONTACT]


@nb.njit(cache=True, inline="always")
def _terms(b, i, k, state, action, last_action, K, f, flags, filtered, terms, rewards):
    """task.reward_terms and task.total_reward for UAV i of environment b."""
    nearest, dist = f[F_NEAREST, b, i], f[F_DISTANCE, b, i]
    change = 0.0
    for a in range(action.shape[2]):
        change += (action[b, i, a] - last_action[b, i, a]) ** 2
    terms[T_LINE_OF_SIGHT, b, i] = 0.0 if flags[B_OCCLUDED, b, i] else 1.0
    terms[T_FIELD_OF_VIEW, b, i] = 1.0 if flags[B_IN_FOV, b, i] else 0.0
    terms[T_SEPARATION, b, i] = -_clip01((K[K_DA] - nearest) / K[K_DA])
    terms[T_TARGET_DISTANCE, b, i] = -_clip01((K[K_DC] - dist) / K[K_DC])
    terms[T_WALL_CONTACT, b, i] = -1.0 if flags[B_CONTACT, b, i] else -0.0
    terms[T_COMPACTNESS, b, i] = -_clip01((dist - K[K_DC]) / K[K_SLACK])
    terms[T_SPREAD, b, i] = min(f[F_GAP, b, i] / K[K_SPREAD_UNIT], 1.0)
    terms[T_SMOOTHNESS, b, i] = -(state[k, 9] ** 2 + state[k, 10] ** 2 + change)
    terms[T_FILTER_ACTIVITY, b, i] = -1.0 if filtered[b, i] else -0.0
    total = 0.0
    for n in range(terms.shape[0]):
        total += K[K_WEIGHTS + n] * terms[n, b, i]
    rewards[b, i] = total


@nb.njit(cache=True, inline="always")
def _ends(b, N, state, t, max_steps, K, flags, cause, needs_reset):
    """task.episode_ends for environment b: terminated, truncated, the end causes, needs_reset."""
    failed = False
    for i in range(N):
        k = b * N + i
        flipped = abs(state[k, 6]) > K[K_MAX_TILT] or abs(state[k, 7]) > K[K_MAX_TILT] or flags[B_DIVERGED, b, i]
        c = E_NONE
        if flags[B_CONTACT, b, i]:
            c = E_ROCK_CONTACT
        elif flags[B_UAV_CONTACT, b, i]:
            c = E_UAV_CONTACT
        elif flags[B_CLIMBER_CONTACT, b, i]:
            c = E_CLIMBER_CONTACT
        elif flipped:
            c = E_FLIPPED
        elif flags[B_LOST, b, i]:
            c = E_LOST
        cause[b, i] = c
        flags[B_TERMINATED, b, i] = c != E_NONE
        failed = failed or c != E_NONE
    time_up = t >= max_steps and not failed
    for i in range(N):
        truncated = (failed and not flags[B_TERMINATED, b, i]) or time_up
        flags[B_TRUNCATED, b, i] = truncated
        if truncated:
            cause[b, i] = E_TIME_LIMIT if time_up else E_MATE_ENDED
    if failed or time_up:
        needs_reset[b] = True


@nb.njit(cache=True, inline="always")
def _climber_ranges(bank, b, N, ex, ey, climber_dirs, K, obs_start, obs):
    """The climber's range readings, shared by environment b's UAVs."""
    o = obs_start[O_CLIMBER_RANGES]
    for r in range(climber_dirs.shape[0]):
        h = bank_ray(bank, b, ex, ey, climber_dirs, r, K[K_REACH]) / K[K_REACH]
        for i in range(N):
            obs[b, i, o + r] = h


@nb.njit(cache=True, inline="always")
def _observe(bank, b, i, N, state, cx, cy, ex, ey, vx, vy, action, others, uav_dirs, K, obs_start, obs, noted):
    """reference.observe for UAV i of environment b, but for the climber's range readings; the range
    readings noted for the filter where `noted` has their columns (NR_RAYS + r)."""
    k = b * N + i
    l, zc, vmax, reach = K[K_L], K[K_ZC], K[K_MAX_SPEED], K[K_REACH]
    x, y, z, yaw = state[k, 0], state[k, 1], state[k, 2], state[k, 8]
    look = math.atan2(ey - y, ex - x) - yaw
    o_rel, o_vel, o_rates = obs_start[O_REL], obs_start[O_VEL], obs_start[O_RATES]
    obs[b, i, o_rel] = (x - cx) / l
    obs[b, i, o_rel + 1] = (y - cy) / l
    obs[b, i, o_rel + 2] = (z - zc) / l
    for a in range(3):
        obs[b, i, o_vel + a] = state[k, 3 + a] / vmax
        obs[b, i, o_rates + a] = state[k, 9 + a] / np.pi
    obs[b, i, obs_start[O_RP]] = state[k, 6]
    obs[b, i, obs_start[O_RP] + 1] = state[k, 7]
    obs[b, i, obs_start[O_YAW]] = np.sin(yaw)
    obs[b, i, obs_start[O_YAW] + 1] = np.cos(yaw)
    obs[b, i, obs_start[O_LOOK]] = np.sin(look)
    obs[b, i, obs_start[O_LOOK] + 1] = np.cos(look)
    obs[b, i, obs_start[O_CV]] = vx / vmax
    obs[b, i, obs_start[O_CV] + 1] = vy / vmax
    o_oth = obs_start[O_OTHERS]
    for n in range(N - 1):
        m = b * N + others[i, n]
        for a in range(3):
            obs[b, i, o_oth + 3 * n + a] = (state[m, a] - state[k, a]) / l
    o_ur = obs_start[O_UAV_RANGES]
    keep = noted.shape[1] > NR_RAYS
    for r in range(uav_dirs.shape[0]):
        hit = bank_ray(bank, b, x, y, uav_dirs, r, reach)
        obs[b, i, o_ur + r] = hit / reach
        if keep:
            noted[k, NR_RAYS + r] = hit
    for a in range(action.shape[2]):
        obs[b, i, obs_start[O_ACTION] + a] = action[b, i, a]


@nb.njit(cache=True, inline="always")
def _eye(b, t, climber, normal, K):
    """The climber's body centre at step t: CLIMBER_STANDOFF into the air from c."""
    cx, cy = climber[b, t, 0], climber[b, t, 1]
    return cx, cy, cx + K[K_STANDOFF] * normal[b, t, 0], cy + K[K_STANDOFF] * normal[b, t, 1]


def quantities(f: np.ndarray, flags: np.ndarray) -> StepQuantities:
    """The measurements in the rows of `f` [F_*] and `flags` [B_*] as `task.StepQuantities`."""
    return StepQuantities(f[F_DISTANCE], flags[B_OCCLUDED], flags[B_IN_FOV], f[F_NEAREST], f[F_CLEARANCE],
                          flags[B_CONTACT], flags[B_LOST], f[F_GAP], flags[B_UAV_CONTACT], flags[B_CLIMBER_CONTACT])


class StepOutputs(NamedTuple):
    """What `post_step` returns: observations (B, N, obs_dim) float32 (columns past the kernel's slices
    left for the caller: the SHS), floats (N_FLOATS, B, N) [F_*], flags (N_FLAGS, B, N) [B_*], end
    causes (B, N) int8 [task.E_*], terms (n_terms, B, N) in REWARD_TERMS order, rewards (B, N)."""

    obs: np.ndarray
    f: np.ndarray
    flags: np.ndarray
    cause: np.ndarray
    terms: np.ndarray
    rewards: np.ndarray


@nb.njit(cache=True, _nrt=False)
def _post_step_env(b, run, bank, episode, step, moved, out):
    """Environment b of `post_step` (one row of every output): measure -> rewards -> ends -> observe.
    Compiled without reference counting (it allocates nothing; every array belongs to the caller):
    the per-ray queries are inlined, so their array arguments would be counted per ray."""
    state, integral, noted = step.state, step.integral, step.noted
    action, K, obs_start = moved.action, run.task, run.obs_start
    f, flags = out.f, out.flags
    N = action.shape[1]
    tb = moved.t[b]
    _restore_diverged(b, N, state, integral, moved.prev_state, flags)
    cx, cy, ex, ey = _eye(b, tb, episode.climber_xy, episode.climber_normal, K)
    for i in range(N):
        _measure(bank, b, i, N, state, moved.prev_state, ex, ey, K, f, flags, noted)
    for i in range(N):
        _terms(b, i, b * N + i, state, action, step.last_action, K, f, flags, moved.filtered, out.terms, out.rewards)
    _ends(b, N, state, tb, run.max_steps, K, flags, out.cause, step.needs_reset)
    _climber_ranges(bank, b, N, ex, ey, run.climber_rays, K, obs_start, out.obs)
    vx, vy = episode.climber_velocity[b, tb, 0], episode.climber_velocity[b, tb, 1]
    for i in range(N):
        _observe(bank, b, i, N, state, cx, cy, ex, ey, vx, vy, action, run.others, run.uav_rays, K, obs_start, out.obs,
                 noted)


@nb.njit(cache=True, parallel=True)
def _post_step_parallel(run, bank, episode, step, moved, out):
    for b in nb.prange(moved.action.shape[0]):
        _post_step_env(b, run, bank, episode, step, moved, out)


@nb.njit(cache=True)
def _post_step_serial(run, bank, episode, step, moved, out):
    for b in range(moved.action.shape[0]):
        _post_step_env(b, run, bank, episode, step, moved, out)


def post_step(run: RunConstants, bank: BankArrays, episode: Episode, step: StepState, moved: Moved,
              checked: bool = True) -> StepOutputs:
    """Measurements, reward terms, episode ends and observations of all B environments at the step
    indices `moved.t`, after the dynamics moved the UAVs from `moved.prev_state` to `step.state` under
    the clipped `moved.action` following `step.last_action`.

    Updates in place: `step.state` and `step.integral` (a diverged UAV's rows restored),
    `step.needs_reset` (set for the environments that ended) and `step.noted` (each UAV's nearest rock
    and range readings, `nearest_record`, which the next step's safety filter reuses). `checked`:
    validate the groups first (`step_data.check_groups`: ValueError naming the field).
    """
    B, N = moved.action.shape[:2]
    if checked:
        check_groups(B, N, run=run, bank=bank, episode=episode, step=step, moved=moved)
        if step.noted.shape[1] != noted_width(len(run.uav_rays)):
            raise ValueError(f"step.noted has {step.noted.shape[1]} columns, not "
                             f"{noted_width(len(run.uav_rays))} for {len(run.uav_rays)} sensor rays")
    # NaN, not garbage, in a term the kernel fails to write (the kernel-vs-numpy test then fails).
    out = StepOutputs(np.empty((B, N, run.obs_dim), np.float32), np.empty((N_FLOATS, B, N)),
                      np.empty((N_FLAGS, B, N), np.bool_), np.empty((B, N), np.int8),
                      np.full((len(REWARD_TERMS), B, N), np.nan), np.empty((B, N)))
    queries = B * (N * (len(run.uav_rays) + 3) + len(run.climber_rays))
    kernel = _post_step_parallel if queries >= PARALLEL_MIN_QUERIES else _post_step_serial
    kernel(run, bank, episode, step, moved, out)
    return out


@nb.njit(cache=True, _nrt=False)
def _observe_envs(env_ids, run, bank, episode, step, unnoted, obs):
    """`_observe` for the environments `env_ids` (a reset's observation: `unnoted` has no ray columns,
    the record is the step's to make)."""
    K, obs_start, last_action = run.task, run.obs_start, step.last_action
    N = last_action.shape[1]
    for row in range(env_ids.shape[0]):
        b = env_ids[row]
        tb = step.step_count[b]
        cx, cy, ex, ey = _eye(b, tb, episode.climber_xy, episode.climber_normal, K)
        _climber_ranges(bank, b, N, ex, ey, run.climber_rays, K, obs_start, obs)
        vx, vy = episode.climber_velocity[b, tb, 0], episode.climber_velocity[b, tb, 1]
        for i in range(N):
            _observe(bank, b, i, N, step.state, cx, cy, ex, ey, vx, vy, last_action, run.others, run.uav_rays, K,
                     obs_start, obs, unnoted)


def observe(env_ids: np.ndarray, run: RunConstants, bank: BankArrays, episode: Episode, step: StepState,
            checked: bool = True) -> np.ndarray:
    """(len(env_ids), N, obs_dim) float32 observations of the environments `env_ids` now, by the
    step's own `_observe` (columns past the kernel's slices are left for the caller)."""
    B, N = step.last_action.shape[:2]
    if checked:
        check_groups(B, N, run=run, bank=bank, episode=episode, step=step)
    obs = np.empty((B, N, run.obs_dim), np.float32)
    ids = np.ascontiguousarray(env_ids, dtype=np.int64)
    _observe_envs(ids, run, bank, episode, step, np.empty((0, NR_RAYS)), obs)
    return obs[ids]


@nb.njit(cache=True, _nrt=False)
def _measure_envs(env_ids, run, bank, episode, step, scratch, f, flags):
    """`_measure` for the environments `env_ids` where they are now (no motion: nothing crossed), noting
    into `scratch`, not the step's record (its range readings are the step's to make)."""
    K, N = run.task, step.last_action.shape[1]
    for row in range(env_ids.shape[0]):
        b = env_ids[row]
        _, _, ex, ey = _eye(b, step.step_count[b], episode.climber_xy, episode.climber_normal, K)
        for i in range(N):
            _measure(bank, b, i, N, step.state, step.state, ex, ey, K, f, flags, scratch)


def measure(env_ids: np.ndarray, run: RunConstants, bank: BankArrays, episode: Episode, step: StepState,
            checked: bool = True) -> StepQuantities:
    """The measurements of the environments `env_ids` at their current step, (len(env_ids), N) each,
    by the step's own `_measure` (the reset's infos: no step has measured anything yet)."""
    B, N = step.last_action.shape[:2]
    if checked:
        check_groups(B, N, run=run, bank=bank, episode=episode, step=step)
    ids = np.ascontiguousarray(env_ids, dtype=np.int64)
    f = np.zeros((N_FLOATS, B, N))
    flags = np.zeros((N_FLAGS, B, N), np.bool_)
    _measure_envs(ids, run, bank, episode, step, np.empty((B * N, NR_RAYS)), f, flags)
    return quantities(f[:, ids], flags[:, ids])
