"""The climber: a point moving along the wall by arc length, c(t) = W(s(t)) (SPEC §2).

The environment precomputes a whole episode's trajectory at reset
(`climber_trajectory`) and then only indexes its arrays: no per-step Python.
The paper's case (§VI) is the "constant" profile; "stop_and_go" and "random"
are the harder targets a real climber gives a camera crew.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.ndimage import gaussian_filter1d

from climb_env.geometry.wall import Wall

PROFILES = ("constant", "stop_and_go", "random")
#: Time grid of the random profile, in units of its smoothness: fine enough
#: that the integral of the speed is accurate to well below a centimetre.
_RANDOM_GRID_PER_SMOOTHNESS = 20


@dataclass(frozen=True)
class ClimberParams:
    """How the climber moves along the wall (SPEC §2). Metres, seconds.

    The climber always moves towards increasing arc length (the V^l side).
    """

    speed: float = 0.5  #: m/s along the wall while moving (the mean for "random")
    profile: str = "constant"  #: "constant" | "stop_and_go" | "random"
    start_s: float = 2.0  #: arc length from w_0 at t = 0
    move_duration: float = 4.0  #: stop_and_go: seconds moving, from t = 0 ...
    stop_duration: float = 2.0  #: ... then seconds stopped, repeated
    random_smoothness: float = 2.0  #: random: correlation time of the speed (s)
    random_variation: float = 0.5  #: random: std of the speed relative to `speed`

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"profile must be one of {PROFILES}, got {self.profile!r}")
        for name, strictly in (
            ("speed", False),
            ("start_s", False),
            ("move_duration", True),
            ("stop_duration", True),
            ("random_smoothness", True),
            ("random_variation", False),
        ):
            value = getattr(self, name)
            ok = not isinstance(value, bool) and isinstance(value, (int, float)) and np.isfinite(value)
            if not ok or value < 0 or (strictly and value == 0):
                raise ValueError(f"{name} must be a finite number {'>' if strictly else '>='} 0, got {value!r}")


@dataclass(frozen=True)
class ClimberTrajectory:
    """A climber's whole episode, sampled at `times` (all arrays read-only)."""

    times: np.ndarray  #: (T,) s
    s: np.ndarray  #: (T,) arc length, clamped to [0, wall length]
    position: np.ndarray  #: (T, 2) c(t) = W(s(t))
    velocity: np.ndarray  #: (T, 2) the wall's unit tangent times the speed; 0 when stopped
    speed: np.ndarray  #: (T,) ds/dt, 0 when stopped or at the end
    reached_end: np.ndarray  #: (T,) bool, the climber is at the wall's last point

    def at_end(self, k: int | np.ndarray) -> bool | np.ndarray:
        """Whether the climber has reached the wall's end at sample(s) `k`."""
        out = self.reached_end[k]
        return bool(out) if np.ndim(out) == 0 else out

    @property
    def end_index(self) -> int | None:
        """The first sample at the wall's end, or None if it never gets there."""
        hit = np.flatnonzero(self.reached_end)
        return int(hit[0]) if hit.size else None


def climber_trajectory(
    wall: Wall, params: ClimberParams, times: np.ndarray, seed: int = 0
) -> ClimberTrajectory:
    """The climber's arc length, position and velocity at every time (SPEC §2, c(t) = W(s(t))).

    Args:
        wall: the wall it climbs along.
        params: its motion.
        times: (T,) finite, non-decreasing, >= 0 (s); t = 0 is at `start_s`.
        seed: a non-negative integer; only the "random" profile draws from it.

    The climber stops at the wall's last point (speed and velocity 0 from
    then on); reaching it is not an error.

    Raises:
        ValueError: naming `times`, `seed` or `params.start_s` (beyond the wall).
    """
    if not isinstance(params, ClimberParams):
        raise ValueError(f"params must be a ClimberParams, got {type(params).__name__}")
    t = np.asarray(times, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"times must be a non-empty 1-D array, got shape {t.shape}")
    if not np.isfinite(t).all() or t[0] < 0 or (np.diff(t) < 0).any():
        raise ValueError("times must be finite, >= 0 and non-decreasing")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if params.start_s > wall.length:
        raise ValueError(f"start_s={params.start_s} is beyond the wall's length {wall.length:.4g} m")

    if params.profile == "constant":
        travelled = params.speed * t
        speed = np.full_like(t, params.speed)
    elif params.profile == "stop_and_go":
        cycle = params.move_duration + params.stop_duration
        n_cycles = np.floor(t / cycle)
        into = t - n_cycles * cycle
        travelled = params.speed * (n_cycles * params.move_duration + np.minimum(into, params.move_duration))
        speed = np.where(into < params.move_duration, params.speed, 0.0)
    else:
        travelled, speed = _random_profile(params, t, np.random.default_rng(int(seed)))

    length = wall.length
    raw = params.start_s + travelled
    reached_end = raw >= length
    s = np.minimum(raw, length)
    speed = np.where(reached_end, 0.0, speed)
    position, velocity = _along_wall(wall.cumulative_length, wall.points, wall.segment_vectors,
                                     wall.segment_lengths, s, speed)
    out = ClimberTrajectory(
        times=t.copy(), s=s, position=position, velocity=velocity, speed=speed, reached_end=reached_end
    )
    for a in (out.times, out.s, out.position, out.velocity, out.speed, out.reached_end):
        a.setflags(write=False)
    return out


@nb.njit(cache=True, error_model="numpy")  # x / 0 is inf or nan, as in numpy
def _along_wall(cum, pts, vec, seg_len, s, speed):
    """c = W(s) and the velocity speed * unit tangent at each s: `Wall.point_at` and
    `Wall.tangent_at` (the same arithmetic), one segment lookup per sample."""
    last = cum.size - 1
    position = np.empty((s.size, 2))
    velocity = np.empty((s.size, 2))
    j = 0  # np.searchsorted(cum, x, side="right"): the number of vertices at arc length <= x
    for k in range(s.size):
        # np.clip(s, 0, length), in numpy's comparison order: (x > lo ? x : lo) < hi ? ... : hi.
        x = s[k] if s[k] > 0.0 else 0.0
        x = x if x < cum[last] else cum[last]
        # From the previous sample's count: a few steps, as the climber moves forward.
        while j <= last and cum[j] <= x:
            j += 1
        while j > 0 and cum[j - 1] > x:
            j -= 1
        i = min(max(j - 1, 0), last - 1)
        u = (x - cum[i]) / seg_len[i]
        position[k, 0] = pts[i, 0] + u * vec[i, 0]
        position[k, 1] = pts[i, 1] + u * vec[i, 1]
        velocity[k, 0] = speed[k] * (vec[i, 0] / seg_len[i])
        velocity[k, 1] = speed[k] * (vec[i, 1] / seg_len[i])
    return position, velocity


def _random_profile(
    params: ClimberParams, t: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Distance travelled and speed at `t` for a smooth random speed >= 0.

    speed(t) = speed * max(0, 1 + variation * g(t)), g a unit-variance
    Gaussian-smoothed white noise of correlation time `random_smoothness`,
    piecewise linear on a fine grid and integrated exactly.
    """
    dt = params.random_smoothness / _RANDOM_GRID_PER_SMOOTHNESS
    n = max(int(np.ceil(t[-1] / dt)), 1) + 1
    grid = np.arange(n) * dt
    g = gaussian_filter1d(rng.normal(size=n), sigma=_RANDOM_GRID_PER_SMOOTHNESS, mode="reflect")
    g /= max(float(g.std()), 1e-12)
    v = params.speed * np.maximum(0.0, 1.0 + params.random_variation * g)
    v = np.r_[v, v[-1]]  # one more node, so that t[-1] falls inside a cell
    dist = np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)]
    # The speed is piecewise linear on the grid; integrate it exactly within
    # each cell, so that ds/dt is the returned speed (not a cell average).
    k = np.minimum((t / dt).astype(np.intp), n - 1)
    tau = t - grid[k]
    slope = (v[k + 1] - v[k]) / dt
    return dist[k] + v[k] * tau + 0.5 * slope * tau**2, v[k] + slope * tau
