"""What the task asks of the swarm, in one place: the actions, the reward terms, the episode ends
and the observation (the hooks of a VMAS scenario, or the scenario half of PettingZoo's MPE).

Everything here is pure numpy over arrays with leading (B, N) axes (B environments, N UAVs). The
batched step runs the same definitions as fused numba pieces in `climb_env.sim.kernels`, which
mirror the functions below one for one (`decode_actions` ~ `_decode`, `measure` ~ `_measure`,
`reward_terms` ~ `_terms`, `episode_ends` ~ `_ends`, `observation_slices` ~ `_observe`);
tests/sim/test_step_kernels.py holds each kernel to its numpy spelling here.

Adding a reward term: a field of `RewardWeights` in `climb_env.config.schema` (its weight; the
name list `REWARD_TERMS` and the indices below follow), its numpy spelling in `reward_terms`, and
its line in `kernels._terms`. One that needs a new measurement also adds its `StepQuantities`
field and its line in `measure` here, and its F_* / B_* row in `kernels` (written by `_measure`,
read by `_terms` and `quantities`): three files in all. Adding an action type: its name in
`config.schema.ACTION_TYPE_NAMES`, an `ActionType` in `ACTION_TYPES` with its decode and encode
here, and its branch in `kernels._decode`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Callable

import numpy as np

from climb_env.config.schema import REWARD_TERMS, EnvConfig, RewardWeights
from climb_env.flight import cascade
from climb_env.flight.dynamics import EULER, POS, QuadrotorParams
from climb_env.geometry.angles import wrap_angle
from climb_env.geometry.queries import segment_blocked, signed_distance
from climb_env.geometry.wall_bank import WallBank

# ------------------------------------------------------------------------------------ actions
#: An action per UAV: four numbers in [-1, 1] (the action table of `env.py`).
ACTION_DIM = 4


@dataclass(frozen=True)
class ActionScales:
    """The numbers that turn a normalised action into the controller's command."""

    waypoint_range: float  #: m, waypoint x, y offsets from the climber
    altitude_range: float  #: m, waypoint z offset from z_c
    climber_height: float  #: z_c, m
    max_yaw_offset: float  #: rad, yaw offset from the bearing to the climber
    max_speed: float  #: m/s, velocity action
    max_tilt: float  #: rad, attitude action's roll and pitch
    weight: float  #: m g, N
    thrust_range: float  #: u1 = m g (1 + thrust_range a)
    w_max: float  #: rad/s, the rotors' top speed

    @classmethod
    def of(cls, config: EnvConfig, params: QuadrotorParams) -> ActionScales:
        act = config.action
        return cls(act.waypoint_range, act.altitude_range, config.geometry.climber_height,
                   math.radians(act.max_yaw_offset_deg), act.max_speed, math.radians(act.max_tilt_deg),
                   params.mass * params.g, act.thrust_range, params.w_max)

    def pack(self) -> np.ndarray:
        """The scales as a float64 array in field order (the kernel reads them by the S_* indices)."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=np.float64)


(S_WAYPOINT, S_ALTITUDE, S_ZC, S_YAW_OFFSET, S_MAX_SPEED, S_TILT, S_WEIGHT, S_THRUST,
 S_W_MAX) = range(len(fields(ActionScales)))


@dataclass(frozen=True)
class ActionContext:
    """Where the UAVs and the climber are when actions are decoded or encoded, (K, ...) per UAV."""

    uav_xy: np.ndarray  #: (K, 2) the UAVs' positions
    climber_xy: np.ndarray  #: (K, 2) the climber at the step the command is for
    climber_velocity: np.ndarray  #: (K, 2) its velocity then (the waypoint's feed-forward)


@dataclass(frozen=True)
class ActionType:
    """One row of the action table: the controller level it commands and how a[0..3] map to it."""

    name: str
    level: int  #: cascade.LEVEL_*
    columns: tuple[str, str, str, str]  #: what a[0], a[1], a[2], a[3] command (the env's table)
    decode: Callable[[np.ndarray, ActionContext, ActionScales], np.ndarray]  #: (K, 4) -> (K, width)
    encode: Callable[[np.ndarray, ActionContext, ActionScales], np.ndarray]  #: (K, width) -> (K, 4)

    @property
    def command_width(self) -> int:
        return cascade.COMMAND_WIDTH[self.level]


def look_offset_yaw(a3: np.ndarray, ctx: ActionContext, s: ActionScales) -> np.ndarray:
    """psi* = bearing(p, c) + a[3] max_yaw_offset: a[3] = 0 looks at the climber."""
    return bearing(ctx.uav_xy, ctx.climber_xy) + a3 * s.max_yaw_offset


def encode_look_offset(yaw: np.ndarray, ctx: ActionContext, s: ActionScales) -> np.ndarray:
    if s.max_yaw_offset == 0:
        return np.zeros(len(yaw))
    return np.clip(wrap_angle(yaw - bearing(ctx.uav_xy, ctx.climber_xy)) / s.max_yaw_offset, -1.0, 1.0)


def _decode_waypoint(a: np.ndarray, ctx: ActionContext, s: ActionScales) -> np.ndarray:
    cmd = np.zeros((len(a), 7))  # target xyz, feed-forward velocity xyz, yaw
    cmd[:, 0:2] = ctx.climber_xy + s.waypoint_range * a[:, :2]
    cmd[:, 2] = s.climber_height + s.altitude_range * a[:, 2]
    cmd[:, 3:5] = ctx.climber_velocity
    cmd[:, 6] = look_offset_yaw(a[:, 3], ctx, s)
    return cmd


def _encode_waypoint(cmd: np.ndarray, ctx: ActionContext, s: ActionScales) -> np.ndarray:
    """Target xyz (and yaw in column 6) to actions; a planar offset beyond the range keeps its direction."""
    out = np.zeros((len(cmd), ACTION_DIM))
    planar = (cmd[:, 0:2] - ctx.climber_xy) / s.waypoint_range
    out[:, :2] = planar / np.maximum(1.0, np.abs(planar).max(axis=1, keepdims=True))
    out[:, 2] = (cmd[:, 2] - s.climber_height) / s.altitude_range
    out[:, 3] = encode_look_offset(cmd[:, 6], ctx, s)
    return out


def _decode_velocity(a: np.ndarray, ctx: ActionContext, s: ActionScales) -> np.ndarray:
    return np.c_[s.max_speed * a[:, :3], look_offset_yaw(a[:, 3], ctx, s)]


def _encode_velocity(cmd: np.ndarray, ctx: ActionContext, s: ActionScales) -> np.ndarray:
    return np.c_[np.clip(cmd[:, :3] / s.max_speed, -1.0, 1.0), encode_look_offset(cmd[:, 3], ctx, s)]


def _decode_attitude(a: np.ndarray, ctx: ActionContext, s: ActionScales) -> np.ndarray:
    thrust = s.weight * (1.0 + s.thrust_range * a[:, 0])
    return np.c_[thrust, s.max_tilt * a[:, 1:3], look_offset_yaw(a[:, 3], ctx, s)]


def _encode_attitude(cmd: np.ndarray, ctx: ActionContext, s: ActionScales) -> np.ndarray:
    thrust = (cmd[:, 0] / s.weight - 1.0) / s.thrust_range
    return np.clip(np.c_[thrust, cmd[:, 1:3] / s.max_tilt, encode_look_offset(cmd[:, 3], ctx, s)], -1.0, 1.0)


def _decode_rotor(a: np.ndarray, ctx: ActionContext, s: ActionScales) -> np.ndarray:
    return 0.5 * (a + 1.0) * s.w_max


def _encode_rotor(cmd: np.ndarray, ctx: ActionContext, s: ActionScales) -> np.ndarray:
    return np.clip(2.0 * cmd / s.w_max - 1.0, -1.0, 1.0)


#: The action table (the env docstring's table is checked against it).
ACTION_TYPES: dict[str, ActionType] = {
    t.name: t
    for t in (
        ActionType("waypoint", cascade.LEVEL_POSITION,
                   ("x - x_c / range", "y - y_c / range", "z - z_c / alt. range", "yaw offset"),
                   _decode_waypoint, _encode_waypoint),
        ActionType("velocity", cascade.LEVEL_VELOCITY,
                   ("v_x / max_speed", "v_y / max_speed", "v_z / max_speed", "yaw offset"),
                   _decode_velocity, _encode_velocity),
        ActionType("attitude", cascade.LEVEL_ATTITUDE,
                   ("thrust: m g (1 + thrust_range a)", "roll / max_tilt", "pitch / max_tilt", "yaw offset"),
                   _decode_attitude, _encode_attitude),
        ActionType("rotor", cascade.LEVEL_ROTOR,
                   ("rotor 1 speed: (a + 1) / 2 w_max", "rotor 2", "rotor 3", "rotor 4"),
                   _decode_rotor, _encode_rotor),
    )
}


def decode_actions(action_type: str, a: np.ndarray, ctx: ActionContext, scales: ActionScales) -> np.ndarray:
    """Commands (K, width) for the cascade from actions (K, 4) clipped to [-1, 1]."""
    return ACTION_TYPES[action_type].decode(np.clip(a, -1.0, 1.0), ctx, scales)


# ------------------------------------------------------------------------------------ rewards
#: Each term's row in REWARD_TERMS (the weights and the names are the scenario's: `config.schema.RewardWeights`).
(T_LINE_OF_SIGHT, T_FIELD_OF_VIEW, T_SEPARATION, T_TARGET_DISTANCE, T_WALL_CONTACT, T_COMPACTNESS,
 T_SPREAD, T_SMOOTHNESS, T_FILTER_ACTIVITY) = (REWARD_TERMS.index(name) for name in (
    "line_of_sight", "field_of_view", "separation", "target_distance", "wall_contact", "compactness",
    "spread", "smoothness", "filter_activity"))


@dataclass
class StepQuantities:
    """What one control step measured, per UAV (B, N)."""

    distance_to_climber: np.ndarray  #: 3-D, m, to the climber's body centre
    occluded: np.ndarray  #: bool: the sight line camera-climber meets the wall
    in_fov: np.ndarray  #: bool: the climber is inside the camera's horizontal field of view
    nearest_uav: np.ndarray  #: m, distance to the closest other UAV (inf when alone)
    wall_clearance: np.ndarray  #: m, signed distance to the rock (positive in the air)
    contact: np.ndarray  #: bool: touched or crossed the rock
    lost: np.ndarray  #: bool: flew out of the working volume
    spread_gap: np.ndarray  #: rad, the smallest angular gap to another UAV around the climber
    uav_contact: np.ndarray  #: bool: centres closer than two airframe radii to another UAV
    climber_contact: np.ndarray  #: bool: closer to the climber than the two radii


def measure(bank: WallBank, state: np.ndarray, eye: np.ndarray, config: EnvConfig,
            prev_xy: np.ndarray | None = None) -> StepQuantities:
    """What the step measures of each UAV (sight lines, distances, contacts), from the flight
    `state` (B*N, STATE_DIM) and the climber's body centre `eye` (B, 2) on the walls of `bank`;
    `prev_xy` (B*N, 2), the positions before the step, adds the crossing test (tunnelling).
    The numpy spelling of `kernels._measure`."""
    B, N = len(eye), config.n_agents
    pos = state[:, POS].reshape(B, N, 3)
    xy = pos[..., :2]
    eye3 = np.c_[eye, np.full(B, config.geometry.climber_height)]
    slots = np.repeat(np.arange(B), N)
    flat_xy = xy.reshape(B * N, 2)
    eye_rep = np.repeat(eye, N, axis=0)
    occluded = segment_blocked(bank, slots, eye_rep, flat_xy).reshape(B, N)
    crossed = np.zeros((B, N), dtype=bool)
    if prev_xy is not None:
        crossed = segment_blocked(bank, slots, prev_xy, flat_xy).reshape(B, N)
    yaw = state[:, EULER][:, 2].reshape(B, N)
    in_fov = np.abs(wrap_angle(bearing(xy, eye[:, None, :]) - yaw)) <= 0.5 * np.deg2rad(config.camera.fov_deg)
    clearance = signed_distance(bank, slots, flat_xy, config.sensors.ray_range).reshape(B, N)
    contact = (clearance < config.safety.uav_radius + config.safety.contact_margin) | crossed
    rel = pos - eye3[:, None, :]
    distance = np.sqrt(np.einsum("bnk,bnk->bn", rel, rel))
    lost = ((np.hypot(rel[..., 0], rel[..., 1]) > config.safety.lost_distance)
            | (np.abs(rel[..., 2]) > config.safety.altitude_band))
    nearest = pairwise_distances(pos).min(axis=2) if N > 1 else np.full((B, N), np.inf)
    gaps = angular_gaps(np.arctan2(rel[..., 1], rel[..., 0]))
    uav_contact = nearest < 2.0 * config.safety.uav_radius
    climber_contact = distance < config.safety.uav_radius + config.safety.climber_radius
    return StepQuantities(distance, occluded, in_fov, nearest, clearance, contact, lost, gaps, uav_contact,
                          climber_contact)


@dataclass(frozen=True)
class TermScales:
    """The scenario's numbers the reward terms use."""

    da: float
    dc: float
    compactness_slack: float  #: l - dc: the distance beyond dc where compactness reaches -1
    spread_unit: float  #: pi / (n + 1): a straight wall's sector split evenly

    @classmethod
    def of(cls, config: EnvConfig) -> TermScales:
        g = config.geometry
        return cls(g.da, g.dc, max(g.shs_radius - g.dc, 1e-9), np.pi / (config.n_agents + 1))


def reward_terms(q: StepQuantities, body_rates_xy: np.ndarray, action_change: np.ndarray,
                 s: TermScales, filter_active: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The unweighted reward terms, each (B, N); positive is good.

    line_of_sight, field_of_view: 1 when achieved. separation, target_distance: minus the
    relative depth of the violation of da (eq. 12), dc (eq. 11). wall_contact: -1 on a rock
    contact. compactness: minus the relative distance beyond dc, in [-1, 0]. spread: the angular
    gap to the nearest neighbour over pi/(n+1), capped at 1. smoothness: minus the squared
    roll/pitch rates (rad/s) and the squared action change. filter_activity: -1 when the safety
    filter changed the UAV's command this step (`filter_active`, (B, N) bool; None: it did not).
    """
    filtered = np.zeros(q.contact.shape, dtype=bool) if filter_active is None else filter_active
    return {
        "line_of_sight": (~q.occluded).astype(np.float64),
        "field_of_view": q.in_fov.astype(np.float64),
        "separation": -np.clip((s.da - q.nearest_uav) / s.da, 0.0, 1.0),
        "target_distance": -np.clip((s.dc - q.distance_to_climber) / s.dc, 0.0, 1.0),
        "wall_contact": -q.contact.astype(np.float64),
        "compactness": -np.clip((q.distance_to_climber - s.dc) / s.compactness_slack, 0.0, 1.0),
        "spread": np.minimum(q.spread_gap / s.spread_unit, 1.0),
        "smoothness": -(np.sum(body_rates_xy**2, axis=-1) + np.sum(action_change**2, axis=-1)),
        "filter_activity": -filtered.astype(np.float64),
    }


def total_reward(terms: dict[str, np.ndarray], weights: RewardWeights) -> np.ndarray:
    """The weighted sum of the terms."""
    return sum(getattr(weights, name) * terms[name] for name in REWARD_TERMS)


# --------------------------------------------------------------------------------- episode end
#: Why a UAV's episode ended (StepResult.end_cause indexes this; "none": still flying). A
#: terminated UAV has one of the first five after "none"; its mates are "mate_ended".
END_CAUSES = ("none", "rock_contact", "uav_contact", "climber_contact", "flipped", "lost", "time_limit",
              "mate_ended")
(E_NONE, E_ROCK_CONTACT, E_UAV_CONTACT, E_CLIMBER_CONTACT, E_FLIPPED, E_LOST, E_TIME_LIMIT,
 E_MATE_ENDED) = range(len(END_CAUSES))
#: The causes that count as a crash (`crash_rate`).
CRASH_CAUSES = (E_ROCK_CONTACT, E_UAV_CONTACT, E_CLIMBER_CONTACT)


def episode_ends(q: StepQuantities, flipped: np.ndarray, time_up: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Terminated (B, N), truncated (B, N) and end causes (B, N) int8.

    A UAV is terminated by a rock, UAV or climber contact, a flip (or a diverged state, in
    `flipped`) or when lost; the first of these in END_CAUSES order is its cause. When one UAV of
    an environment is terminated, its mates are truncated ("mate_ended"); at the time limit
    (`time_up`, (B,)) every UAV of a running environment is truncated ("time_limit").
    """
    causes = np.stack([q.contact, q.uav_contact, q.climber_contact, flipped, q.lost])
    terminated = causes.any(axis=0)
    cause = np.where(terminated, 1 + np.argmax(causes, axis=0), E_NONE).astype(np.int8)
    failed = terminated.any(axis=1)
    time_up = time_up & ~failed
    truncated = (failed[:, None] & ~terminated) | time_up[:, None]
    cause[failed[:, None] & ~terminated] = E_MATE_ENDED
    cause[np.broadcast_to(time_up[:, None], cause.shape)] = E_TIME_LIMIT
    return terminated, truncated, cause


# -------------------------------------------------------------------------------- observation
def observation_slices(config: EnvConfig) -> dict[str, slice]:
    """The named slices of one UAV's observation, in order (the table of `env.py`).

    "shs" is empty unless `observation.include_shs`; its stop is the observation's size.
    """
    n_agents, sensors = config.n_agents, config.sensors
    uav_rays, climber_rays = sensors.uav_rays, sensors.climber_rays
    include_shs = config.observation.include_shs
    sizes = {
        "relative_position": 3,
        "velocity": 3,
        "roll_pitch": 2,
        "sin_cos_yaw": 2,
        "body_rates": 3,
        "sin_cos_look_error": 2,
        "climber_velocity": 2,
        "other_uavs": 3 * (n_agents - 1),
        "uav_ranges": uav_rays,
        "climber_ranges": climber_rays,
        "last_action": ACTION_DIM,
        "shs": 5 if include_shs else 0,
    }
    out, start = {}, 0
    for name, size in sizes.items():
        out[name] = slice(start, start + size)
        start += size
    return out


#: The observation slices the step kernel writes, in order (the SHS columns are the core's).
OBSERVED_BY_KERNEL = ("relative_position", "velocity", "roll_pitch", "sin_cos_yaw", "body_rates",
                      "sin_cos_look_error", "climber_velocity", "other_uavs", "uav_ranges", "climber_ranges",
                      "last_action")
(O_REL, O_VEL, O_RP, O_YAW, O_RATES, O_LOOK, O_CV, O_OTHERS, O_UAV_RANGES, O_CLIMBER_RANGES,
 O_ACTION) = range(len(OBSERVED_BY_KERNEL))


# ------------------------------------------------------------------------------------ helpers
def bearing(from_xy: np.ndarray, to_xy: np.ndarray) -> np.ndarray:
    """Heading of `to - from` in the xy-plane (the camera yaw of eq. 17)."""
    d = to_xy - from_xy
    return np.arctan2(d[..., 1], d[..., 0])


def pairwise_distances(positions: np.ndarray) -> np.ndarray:
    """(B, N, N) distances between the UAVs of each environment, inf on the diagonal."""
    diff = positions[:, :, None, :] - positions[:, None, :, :]
    dist = np.sqrt(np.einsum("bijk,bijk->bij", diff, diff))
    n = positions.shape[1]
    dist[:, np.arange(n), np.arange(n)] = np.inf
    return dist


def angular_gaps(bearings_from_climber: np.ndarray) -> np.ndarray:
    """(B, N) smallest angle between each UAV's bearing from the climber and any other's.

    pi when a UAV is alone (nothing to be spread from).
    """
    n = bearings_from_climber.shape[1]
    if n == 1:
        return np.full(bearings_from_climber.shape, np.pi)
    gap = np.abs(wrap_angle(bearings_from_climber[:, :, None] - bearings_from_climber[:, None, :]))
    gap[:, np.arange(n), np.arange(n)] = np.inf
    return gap.min(axis=2)
