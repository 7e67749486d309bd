"""What the task asks of the swarm: the per-UAV quantities, the reward terms, the observation.

Pure, batched functions over arrays with leading (B, N) axes (B environments,
N UAVs); the environment machinery lives in `core.py`. This is the split of
PettingZoo's MPE between a scenario and the env.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from climb_env.config.schema import EnvConfig

#: An action per UAV: four numbers in [-1, 1] (the action table of `env.py`).
ACTION_DIM = 4
#: The named reward terms, in the order they are reported.
REWARD_TERMS = (
    "line_of_sight",
    "field_of_view",
    "separation",
    "target_distance",
    "wall_contact",
    "compactness",
    "spread",
    "smoothness",
)


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angle wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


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


@dataclass
class StepQuantities:
    """What one control step measured, per UAV (B, N) unless noted."""

    distance_to_climber: np.ndarray  #: 3-D, m
    occluded: np.ndarray  #: bool: the sight line camera-climber meets the wall
    in_fov: np.ndarray  #: bool: the climber is inside the camera's horizontal field of view
    nearest_uav: np.ndarray  #: m, distance to the closest other UAV (inf when alone)
    wall_clearance: np.ndarray  #: m, signed distance to the rock (positive in the air)
    contact: np.ndarray  #: bool: touched or crossed the rock
    lost: np.ndarray  #: bool: flew out of the working volume
    spread_gap: np.ndarray  #: rad, the smallest angular gap to another UAV around the climber


def reward_terms(
    q: StepQuantities,
    body_rates_xy: np.ndarray,
    action_change: np.ndarray,
    config: EnvConfig,
) -> dict[str, np.ndarray]:
    """The unweighted reward terms, each (B, N); positive is good.

    line_of_sight, field_of_view: 1 when achieved. separation, target_distance:
    minus the relative depth of the violation of da, dc. wall_contact: -1 on a
    contact. compactness: minus the relative distance beyond dc, in [-1, 0].
    spread: the angular gap to the nearest neighbour over the even split of a
    straight wall's sector, pi/(n+1), capped at 1. smoothness: minus the
    squared roll/pitch rates (rad/s) and the squared action change.
    """
    g = config.geometry
    n = config.n_agents
    slack = max(g.shs_radius - g.dc, 1e-9)
    return {
        "line_of_sight": (~q.occluded).astype(np.float64),
        "field_of_view": q.in_fov.astype(np.float64),
        "separation": -np.clip((g.da - q.nearest_uav) / g.da, 0.0, 1.0),
        "target_distance": -np.clip((g.dc - q.distance_to_climber) / g.dc, 0.0, 1.0),
        "wall_contact": -q.contact.astype(np.float64),
        "compactness": -np.clip((q.distance_to_climber - g.dc) / slack, 0.0, 1.0),
        "spread": np.minimum(q.spread_gap / (np.pi / (n + 1)), 1.0),
        "smoothness": -(np.sum(body_rates_xy**2, axis=-1) + np.sum(action_change**2, axis=-1)),
    }


def total_reward(terms: dict[str, np.ndarray], config: EnvConfig) -> np.ndarray:
    """The weighted sum of the terms (weights from `config.reward`)."""
    w = config.reward
    return sum(getattr(w, name) * terms[name] for name in REWARD_TERMS)


def observation_slices(config: EnvConfig) -> dict[str, slice]:
    """The named slices of one UAV's observation, in order (the table of `env.py`).

    "shs" is empty unless `observation.include_shs`; its stop is the observation's size.
    """
    N, sensors = config.n_agents, config.sensors
    sizes = {
        "relative_position": 3,
        "velocity": 3,
        "roll_pitch": 2,
        "sin_cos_yaw": 2,
        "body_rates": 3,
        "sin_cos_look_error": 2,
        "climber_velocity": 2,
        "other_uavs": 3 * (N - 1),
        "uav_ranges": sensors.uav_rays,
        "climber_ranges": sensors.climber_rays,
        "last_action": ACTION_DIM,
        "shs": 5 if config.observation.include_shs else 0,
    }
    out, start = {}, 0
    for name, size in sizes.items():
        out[name] = slice(start, start + size)
        start += size
    return out
