"""The scenario: every number the environment uses, as validated dataclasses.

A scenario file (`configs/paper.yaml`, `configs/rugged.yaml`) holds any subset
of these keys; the rest keep their defaults. `load_config` refuses unknown
keys and bad values, naming the key and the file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from climb_env.geometry.climber import ClimberParams
from climb_env.config.limits import check_scenario_limits
from climb_env.config.loading import ConfigError, load_dataclass, merge_overrides, read_yaml
from climb_env.config.packaged import scenario_file
from climb_env.flight.cascade import CascadeGains
from climb_env.flight.dynamics import substeps_per_control
from climb_env.geometry.generator import WallParams

#: The action types, the rows of the action table (`climb_env.sim.task.ACTION_TYPES` spells how each
#: decodes, in this order): named here so that a scenario is checked without importing the simulation.
ACTION_TYPE_NAMES = ("waypoint", "velocity", "attitude", "rotor")


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _non_negative(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class GeometryConfig:
    """Safety distances and the SHS (SPEC §3-4; the paper flies 5-20 m from the climber)."""

    dc: float = 5.0  #: UAV-climber safety distance, m (eq. 11)
    da: float = 3.0  #: UAV-UAV safety distance, m (eq. 12)
    shs_radius: float = 20.0  #: l, the SHS radius, m (eq. 1)
    margin: float | None = None  #: distance kept from the sector's edges; None = da/2 (eq. 16)
    climber_height: float = 20.0  #: z_c, the height of the wall's cross-section, m

    def __post_init__(self) -> None:
        for name in ("dc", "da", "shs_radius"):
            _positive(f"geometry.{name}", getattr(self, name))
        if self.margin is not None:
            _non_negative("geometry.margin", self.margin)
        if not math.isfinite(self.climber_height):
            raise ValueError("geometry.climber_height must be finite")
        if self.dc >= self.shs_radius:
            raise ValueError(f"geometry.dc ({self.dc}) must be below geometry.shs_radius ({self.shs_radius})")


@dataclass(frozen=True)
class CameraConfig:
    """Each UAV's pinhole camera, looking along its yaw."""

    fov_deg: float = 90.0  #: horizontal field of view
    focal_px: float = 800.0  #: focal length in pixels
    pixel_noise: float = 1.0  #: image noise, pixels (1 sigma)

    def __post_init__(self) -> None:
        if not 0 < self.fov_deg < 360:
            raise ValueError(f"camera.fov_deg must be in (0, 360), got {self.fov_deg}")
        _positive("camera.focal_px", self.focal_px)
        _positive("camera.pixel_noise", self.pixel_noise)


@dataclass(frozen=True)
class SensorConfig:
    """Range readings of the local wall, so a policy sees the free space without a map."""

    uav_rays: int = 16  #: rays from each UAV, evenly spaced in the world frame
    climber_rays: int = 16  #: rays from the climber, evenly spaced
    ray_range: float = 20.0  #: m; a ray that hits nothing reads this

    def __post_init__(self) -> None:
        for name in ("uav_rays", "climber_rays"):
            if not _is_int(getattr(self, name)) or getattr(self, name) < 0:
                raise ValueError(f"sensors.{name} must be >= 0, got {getattr(self, name)}")
        _positive("sensors.ray_range", self.ray_range)


@dataclass(frozen=True)
class ObservationConfig:
    include_shs: bool = False  #: append (alpha, a0 - c, a_end - c): privileged information


@dataclass(frozen=True)
class ActionConfig:
    """How the normalised [-1, 1] actions scale to physical commands."""

    waypoint_range: float = 20.0  #: m; waypoint x, y offsets from the climber
    altitude_range: float = 5.0  #: m; waypoint / velocity z around the climber's height
    max_speed: float = 4.0  #: m/s, velocity action
    max_tilt_deg: float = 30.0  #: attitude action's roll and pitch
    thrust_range: float = 0.5  #: attitude action's u1 = m g (1 + thrust_range * a)
    max_yaw_offset_deg: float = 180.0  #: yaw action, relative to the bearing to the climber

    def __post_init__(self) -> None:
        for name in ("waypoint_range", "altitude_range", "max_speed", "max_tilt_deg", "thrust_range"):
            _positive(f"action.{name}", getattr(self, name))
        if not 0 < self.max_tilt_deg < 80:
            raise ValueError(f"action.max_tilt_deg must be in (0, 80), got {self.max_tilt_deg}")
        if not 0 <= self.max_yaw_offset_deg <= 180:
            raise ValueError(f"action.max_yaw_offset_deg must be in [0, 180], got {self.max_yaw_offset_deg}")


@dataclass(frozen=True)
class SafetyConfig:
    """Contact, loss, and the safety filter of the step (`climb_env.sim.safety`, waypoint and
    velocity levels). Whether the filter's margins can be met is checked when the core is built
    (`safety.check_feasible`: it needs the quadrotor's lag and thrust)."""

    uav_radius: float = 0.3  #: m, the airframe's radius; two UAVs closer than 2 radii touch
    climber_radius: float = 0.5  #: m; a UAV centre closer than uav_radius + this to the climber touches
    contact_margin: float = 0.2  #: m; closer than radius + margin to the rock is a contact
    lost_distance: float = 60.0  #: m from the climber: the UAV is lost (terminated)
    altitude_band: float = 15.0  #: m above or below the climber's height: lost
    filter: bool = True  #: filter the waypoint / velocity commands so that no UAV touches rock or another UAV
    filter_margin: float = 0.2  #: m kept from the rock beyond the contact distance (tracking error)
    pair_margin: float = 0.3  #: m kept between two UAVs' centres beyond two airframe radii
    brake_accel: float = 3.0  #: m/s^2, a_b: the deceleration the braking barrier plans with
    max_speed: float = 5.0  #: m/s, the filtered command's horizontal speed cap (braking within ray_range)
    vertical_accel: float = 3.0  #: m/s^2, the downward acceleration allowed while the filter brakes
    latency_margin: float = 0.05  #: s added to the loop's modelled latency (unmodelled delays)
    #: the fewest fixed rays the filter reads the rock with: the range sensors' (their readings are the
    #: step's own) when sensors.uav_rays is at least this, else this many rays of its own (0: none)
    filter_rays: int = 6
    #: m: the filter's velocity ray and look-ahead query a coarse copy of the wall within this of it (0: the wall)
    filter_tolerance: float = 0.02

    def __post_init__(self) -> None:
        for name in ("uav_radius", "climber_radius", "lost_distance", "altitude_band", "brake_accel", "max_speed"):
            _positive(f"safety.{name}", getattr(self, name))
        for name in ("contact_margin", "filter_margin", "pair_margin", "vertical_accel", "latency_margin",
                     "filter_tolerance"):
            _non_negative(f"safety.{name}", getattr(self, name))
        if not isinstance(self.filter, bool):
            raise ValueError(f"safety.filter must be true or false, got {self.filter!r}")
        if isinstance(self.filter_rays, bool) or not isinstance(self.filter_rays, int) or not 0 <= self.filter_rays <= 64:
            raise ValueError(f"safety.filter_rays must be an integer in [0, 64], got {self.filter_rays!r}")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the named reward terms (`climb_env.sim.task.reward_terms`), each >= 0; the field
    order is the terms' order."""

    line_of_sight: float = 1.0
    field_of_view: float = 0.5
    separation: float = 2.0
    target_distance: float = 2.0
    wall_contact: float = 20.0
    compactness: float = 0.5
    spread: float = 0.5
    smoothness: float = 0.05
    filter_activity: float = 0.0  #: off by default: a policy trained with it learns to need the filter less

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"reward.{f.name} must be a finite number >= 0, got {value!r}")

    def pack(self) -> np.ndarray:
        return np.array([getattr(self, name) for name in REWARD_TERMS], dtype=np.float64)


#: The named reward terms, in the order they are reported (the weights' field order).
REWARD_TERMS = tuple(f.name for f in fields(RewardWeights))


@dataclass(frozen=True)
class EnvConfig:
    """One scenario. See `configs/paper.yaml` for the paper's."""

    n_agents: int = 5
    action_type: str = "waypoint"  #: one of ACTION_TYPE_NAMES (the action table, `climb_env.sim.task.ACTION_TYPES`)
    control_rate: float = 25.0  #: Hz, policy steps per second
    physics_rate: float = 500.0  #: Hz, RK4 steps per second; a multiple of control_rate
    episode_seconds: float = 60.0  #: time limit (truncation); at least one control step (limits.check_episode_length)
    wall_file: str | None = None  #: a CSV profile instead of a generated wall
    wall_pool_size: int = 0  #: > 0: draw walls from this many seeds only (cached: fast resets)
    wall_seed_offset: int = 0  #: added to every wall seed: training and held-out walls differ by it
    random_start: bool = True  #: draw the climber's start along the wall; False: climber.start_s
    quadrotor: str = "hummingbird"  #: a packaged preset (climb_env/config/quadrotors/) or a YAML path
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    wall: WallParams = field(default_factory=WallParams)
    climber: ClimberParams = field(default_factory=ClimberParams)
    control: CascadeGains = field(default_factory=CascadeGains)
    camera: CameraConfig = field(default_factory=CameraConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    action: ActionConfig = field(default_factory=ActionConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    reward: RewardWeights = field(default_factory=RewardWeights)

    def __post_init__(self) -> None:
        if not _is_int(self.n_agents) or self.n_agents < 1:
            raise ValueError(f"n_agents must be >= 1, got {self.n_agents}")
        if self.action_type not in ACTION_TYPE_NAMES:
            raise ValueError(f"action_type must be one of {list(ACTION_TYPE_NAMES)}, got {self.action_type!r}")
        for name in ("control_rate", "physics_rate", "episode_seconds"):
            _positive(name, getattr(self, name))
        try:
            substeps_per_control(1.0 / self.control_rate, 1.0 / self.physics_rate)
        except ValueError as exc:
            raise ValueError(
                f"physics_rate ({self.physics_rate} Hz) must be a whole multiple of "
                f"control_rate ({self.control_rate} Hz): {exc}"
            ) from None
        if self.wall_pool_size < 0:
            raise ValueError(f"wall_pool_size must be >= 0, got {self.wall_pool_size}")
        check_scenario_limits(self)

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_rate

    @property
    def physics_dt(self) -> float:
        return 1.0 / self.physics_rate

    @property
    def substeps(self) -> int:
        return substeps_per_control(self.control_dt, self.physics_dt)

    @property
    def max_steps(self) -> int:
        return int(round(self.episode_seconds * self.control_rate))


def load_config(
    config: str | Path | Mapping[str, Any] | EnvConfig | None = None, **overrides: Any
) -> EnvConfig:
    """An `EnvConfig` from a packaged scenario's name (`"paper"`, `"rugged"`), a YAML path, a
    mapping, or an `EnvConfig`, with overrides.

    Overrides are keyword arguments, top-level (`n_agents=3`), dotted through
    `__` (`geometry__dc=4.0`) or as section mappings (`geometry={"dc": 4.0}`).
    A relative `wall_file` in a YAML file is resolved against that file's folder; one given
    as an override, a mapping or an EnvConfig against the working directory.
    """
    if isinstance(config, EnvConfig):
        from climb_env.config.loading import to_plain_dict

        data, source = to_plain_dict(config), "<EnvConfig>"
    elif isinstance(config, (str, Path)):
        path = scenario_file(config)
        data, source = read_yaml(path), str(path)
        data = _wall_file_from(data, path.resolve().parent)
    elif config is None:
        data, source = {}, "<defaults>"
    elif isinstance(config, Mapping):
        data, source = dict(config), "<mapping>"
    else:
        raise ConfigError(f"config must be a path, a mapping or an EnvConfig, got {type(config).__name__}")
    if overrides:
        data = merge_overrides(data, overrides)
        source = f"{source} (with overrides)"
    return load_dataclass(EnvConfig, _wall_file_from(data, Path.cwd()), source)


def _wall_file_from(data: dict[str, Any], base: Path) -> dict[str, Any]:
    """`data` with a relative `wall_file` made absolute against `base` (whether it exists or not:
    a missing file is then named where it was looked for)."""
    wall_file = data.get("wall_file")
    if isinstance(wall_file, str) and not Path(wall_file).is_absolute():
        data = {**data, "wall_file": str(base / wall_file)}
    return data
