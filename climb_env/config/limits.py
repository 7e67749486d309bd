"""Bounds a scenario must respect to be built at all, checked when the config is loaded.

Three kinds of check, all raising ValueError naming the keys:

- Size bounds: `n_agents <= MAX_AGENTS`, `sensors.*_rays <= MAX_RAYS`. The core holds
  (B, N, N) pair arrays and (B * N, R) ray arrays; beyond these bounds a scenario is a
  typo, not an experiment (10^10 UAVs asked numpy for 1.16 TiB).
- The episode's length: at least one control step (`episode_seconds * control_rate >= 1`),
  and at most what the per-array memory budget (`climb_env.memory`) holds of the core's
  per-step arrays: the climber's trajectory, velocity and normals, (B, T + 1, 2) float64
  each, T = episode_seconds * control_rate (`episode_seconds: 1e9` asked for 373 GiB).
  Checked for one environment when the config is loaded, for B when a core is built.
  (The generated wall's size, `wall.length / wall.e` vertices, is bounded by `WallParams`
  itself, and a wall CSV's by `Wall.from_csv`.)
- Room for the UAVs: a necessary condition for n points, pairwise >= gap apart, to fit
  in the free half-annulus radius_in..radius_out around a climber on a straight wall
  (the free half-plane; a wall's convex features can free more, its concave ones less).
  Both the start positions (`sim.starts.start_positions`: radii dc + 0.5 ..
  max(dc + 1, l), spacing da + 0.5) and the formation (eqs. 8-12: radii dc .. l,
  spacing da) must pass it. Sound (never refuses a placement that exists), not
  sufficient: the random start sampler needs some slack above it.

The bound on the count, `max_points_in_half_annulus`, is the smaller of
  - Oler's inequality (N. Oler, Canad. Math. Bull. 4, 1961): in a compact convex set K,
    points pairwise >= 1 apart number at most 2 A(K) / sqrt(3) + P(K) / 2 + 1. Scaled by
    the gap, on the half-disc of radius radius_out (A = pi R^2 / 2, P = (pi + 2) R) that
    contains the half-annulus;
  - the angular bound: two points of the half-annulus at bearings phi apart are at most
    D(phi) = max(2 R^2 (1 - cos phi), R^2 + r^2 - 2 R r cos phi) apart (the distance is
    convex in each radius, so its maximum is at the corners), so consecutive bearings
    differ by at least phi_min with D(phi_min) = gap^2, and N <= floor(pi / phi_min) + 1.
    This is the binding one for thin annuli (dc near l) or wide spacings (da near l).
"""

from __future__ import annotations

import math
import numbers
from typing import Any

from climb_env.memory import over_budget

#: Largest n_agents accepted.
MAX_AGENTS = 1024
#: Largest sensors.uav_rays / sensors.climber_rays accepted.
MAX_RAYS = 4096
#: Relative slack of the count bounds against floating-point rounding (they stay upper bounds).
BOUND_ROUNDING = 1e-9
#: The start sampler's slack (`sim.starts.start_positions`): radii from dc + START_SLACK,
#: spacing da + START_SLACK, outer radius at least dc + 2 * START_SLACK.
START_SLACK = 0.5


class StartPlacementError(RuntimeError):
    """No room to place the UAVs at the start of an episode: the scenario passed the necessary
    condition above, but the start sampler found no placement on this wall."""


def max_points_in_half_annulus(radius_in: float, radius_out: float, gap: float) -> int:
    """An upper bound on how many points, pairwise >= gap apart, fit in a half-annulus."""
    if radius_out < radius_in:
        return 0
    area = 0.5 * math.pi * radius_out**2
    perimeter = (math.pi + 2.0) * radius_out
    oler = _floor_up(2.0 * area / (math.sqrt(3.0) * gap**2) + perimeter / (2.0 * gap) + 1.0)
    return min(oler, _angular_bound(radius_in, radius_out, gap))


def _angular_bound(r: float, R: float, gap: float) -> int | float:
    if R - r >= gap:
        return math.inf  # two points on one bearing can already be gap apart
    # Each corner term of D(phi) reaches gap^2 at the bearing whose cosine is below;
    # a cosine < -1 means that term never does within a half-plane.
    cosines = [1.0 - gap**2 / (2.0 * R**2)]
    if r > 0:
        cosines.append((R**2 + r**2 - gap**2) / (2.0 * R * r))
    reachable = [c for c in cosines if c >= -1.0]
    if not reachable:
        return 1
    phi_min = math.acos(min(1.0, max(reachable)))
    return _floor_up(math.pi / phi_min) + 1 if phi_min > 0 else math.inf


def _floor_up(x: float) -> int:
    """floor(x) for an upper bound: a quotient that is an integer in exact arithmetic (pi over
    pi/3: a placement with chords exactly `gap`) may round to just below it, which would refuse a
    count that fits."""
    return math.floor(x * (1.0 + BOUND_ROUNDING))


def check_episode_length(config: Any, num_envs: int = 1) -> None:
    """Raise ValueError naming the keys if an episode of the scenario (an EnvConfig) is shorter
    than one control step, or if the core's per-step arrays of `num_envs` environments exceed
    the per-array memory budget (see the module docstring)."""
    steps = config.episode_seconds * config.control_rate  # a float: no overflow before the check
    if steps < 1.0 - BOUND_ROUNDING:
        raise ValueError(
            f"episode_seconds ({config.episode_seconds}) must be at least one control step, "
            f"1 / control_rate = {1.0 / config.control_rate:g} s"
        )
    clause = over_budget(num_envs * (round(steps) + 1) * 2 * 8)
    if clause is not None:
        envs = f"{num_envs} environments' " if num_envs > 1 else ""
        raise ValueError(
            f"episode_seconds={config.episode_seconds} at control_rate={config.control_rate} Hz is "
            f"{steps:.3g} control steps: the {envs}climber trajectory ((B, T + 1, 2) float64) {clause}"
        )


def check_scenario_limits(config: Any) -> None:
    """Raise ValueError (naming the keys) if the scenario (an EnvConfig, checked from its
    __post_init__; not imported here, schema imports this module) exceeds a bound above."""
    check_episode_length(config)
    n, g, s = config.n_agents, config.geometry, config.sensors
    if n > MAX_AGENTS:
        raise ValueError(f"n_agents must be <= {MAX_AGENTS}, got {n}")
    for name in ("uav_rays", "climber_rays"):
        if getattr(s, name) > MAX_RAYS:
            raise ValueError(f"sensors.{name} must be <= {MAX_RAYS}, got {getattr(s, name)}")
    start_out = max(g.dc + 2 * START_SLACK, g.shs_radius)
    lost = config.safety.lost_distance
    if start_out >= lost:
        raise ValueError(
            f"geometry.shs_radius ({g.shs_radius}) and the start region (UAVs start up to "
            f"{start_out:g} m from the climber) must be within safety.lost_distance ({lost})"
        )
    placements = {
        "UAV start positions": (g.dc + START_SLACK, start_out, g.da + START_SLACK),
        "formation": (g.dc, g.shs_radius, g.da),
    }
    for what, (r_in, r_out, gap) in placements.items():
        room = max_points_in_half_annulus(r_in, r_out, gap)
        if n > room:
            raise ValueError(
                f"n_agents ({n}) cannot fit: at most {room} {what} pairwise >= {gap:g} m apart fit "
                f"{r_in:g}..{r_out:g} m from a climber on a straight wall "
                f"(geometry.dc={g.dc}, geometry.da={g.da}, geometry.shs_radius={g.shs_radius})"
            )


#: The least seed an episode takes; there is no greatest: numpy's SeedSequence takes any integer >= 0.
MIN_SEED = 0


def check_seed(seed: object, argument: str = "seed") -> int:
    """`seed` as an int if it is an integer >= MIN_SEED (a Python or numpy integer, not a bool),
    else a TypeError or ValueError naming `argument`."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise TypeError(f"{argument} must be an integer >= {MIN_SEED} or None, got {seed!r} ({type(seed).__name__})")
    if seed < MIN_SEED:
        raise ValueError(f"{argument} must be an integer >= {MIN_SEED} or None, got {seed}")
    return int(seed)
