"""The batched simulation core: B environments x N quadrotors in arrays.

The PettingZoo `ParallelEnv` (`env.py`) is its B = 1 view and the SB3 VecEnv
(`vec_env.py`) its B * N-slot view, so training pays no Python per agent or
per environment in `step`. Per-environment Python runs only at reset (a new
wall, the climber's trajectory, the start positions).

The core's state is data: `run` (a run's constants), `episode` (the climbers' trajectories),
`step_state` (flight state, integrators, step counts, last actions, reset flags, the nearest-rock
record of `nearest`) and the walls' records (`wall_record()`, `coarse_walls()`), the named groups of
`step_data` its kernels take; `advance` reads as decode -> filter -> fly -> measure, rewards, ends,
observe (one kernel) -> the step counts move.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from climb_env.flight import cascade
from climb_env.flight import dynamics
from climb_env.sim import reset_kernels
from climb_env.sim import kernels
from climb_env.sim import safety
from climb_env.sim import starts
from climb_env.sim.known_map import KnownMap, KnownMaps
from climb_env.sim.nearest_record import NearestRecord
from climb_env.sim.step_data import Episode, Moved, RunConstants, StepState
from climb_env.geometry.climber import climber_trajectory
from climb_env.config.limits import StartPlacementError, check_episode_length
from climb_env.config.loading import ConfigError
from climb_env.config.presets import load_quadrotor_params
from climb_env.config.schema import EnvConfig
from climb_env.geometry.bank_queries import ray_table
from climb_env.sim.task import (
    ACTION_DIM,
    ACTION_TYPES,
    OBSERVED_BY_KERNEL,
    REWARD_TERMS,
    ActionScales,
    StepQuantities,
    bearing,
    observation_slices,
)
from climb_env.geometry.shs import SHS, compute_shs
from climb_env.geometry.shs_batch import safe_hovering_spaces
from climb_env.geometry.queries import ray_cast
from climb_env.geometry.coarse import COARSE_CELL, CoarseWalls, chunk_circles, coarse_wall
from climb_env.geometry.segment_grid import DEFAULT_CELL
from climb_env.geometry.wall_bank import GRID_CACHE_SIZE, BankArrays, WallBank
from climb_env.geometry.generator import generate_wall
from climb_env.geometry.wall import Wall

#: The climber's body centre sits this far into the air from the rock, so that
#: sight lines and rays from it do not start exactly on a wall segment.
CLIMBER_STANDOFF = 0.05
#: Chord half-length used to smooth the wall's normal at the climber, m.
NORMAL_SMOOTHING = 1.0
#: Beyond this roll or pitch a UAV has lost control (and Euler angles near 90 deg are singular).
MAX_TILT = np.deg2rad(75.0)
#: Climber starts drawn before a reset gives up placing the UAVs.
START_DRAWS = 20
#: Walls kept in memory, by seed, so that repeated seeds do not regenerate them.
WALL_CACHE_SIZE = 256


@dataclass
class StepResult:
    """One control step of all B environments."""

    observations: np.ndarray  #: (B, N, obs_dim) float32
    rewards: np.ndarray  #: (B, N)
    terminated: np.ndarray  #: (B, N) bool: wall contact, lost, flipped
    truncated: np.ndarray  #: (B, N) bool: time limit, or another UAV of the env terminated
    end_cause: np.ndarray  #: (B, N) int8 index into `task.END_CAUSES` ("none" while flying)
    terms: dict[str, np.ndarray]  #: the unweighted reward terms, (B, N) each
    quantities: StepQuantities  #: the measurements behind the terms
    filter_active: np.ndarray | None = None  #: (B, N) bool: the safety filter changed the command
    filter_braking: np.ndarray | None = None  #: (B, N) bool: no command met every constraint: braking to a hover


class ClimbCore:
    """B environments of N UAVs filming a climber, advanced together.

    Args:
        config: the scenario.
        num_envs: B.
    """

    def __init__(self, config: EnvConfig, num_envs: int = 1) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        try:
            check_episode_length(config, int(num_envs))  # before the (B, T + 1, 2) arrays below
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        self.config = config
        self.num_envs = num_envs
        self.n_agents = config.n_agents
        self.params = load_quadrotor_params(config.quadrotor)
        self.gains = config.control
        self._packed_params, self._packed_gains = self.params.pack(), self.gains.pack()
        self.substeps = config.substeps
        self.max_steps = config.max_steps
        self.level = ACTION_TYPES[config.action_type].level
        B, N, T = num_envs, config.n_agents, config.max_steps
        self.bank: WallBank | None = None  # sized by the first walls, see _place_wall
        #: The walls' coarse copies the filter's rays and look-ahead query (`geometry.coarse`); the bank
        #: itself when `safety.filter_tolerance` is 0.
        self.coarse_bank: WallBank | None = None
        #: Each slot's circles over runs of its coarse copy's segments (`coarse.chunk_circles`) and their count:
        #: the look-ahead's nearest-rock search (`coarse.nearest_by_chunks`).
        self.coarse_circles = np.zeros((B, 1, 3))
        self.coarse_circle_count = np.zeros(B, np.int64)
        self._coarse_walls: OrderedDict[int, tuple[Wall, Wall, np.ndarray]] = OrderedDict()  # id(wall) -> entry
        self.walls: list[Wall | None] = [None] * B
        self.wall_seeds = np.zeros(B, dtype=np.int64)
        self.times = np.arange(T + 1) * config.control_dt  #: the control steps' times, s
        self._rngs: list[np.random.Generator] = [np.random.default_rng() for _ in range(B)]
        self._wall_cache: OrderedDict[int, Wall] = OrderedDict()
        self._env_index = np.arange(B)
        #: The unit directions of the UAVs' and the climber's range sensors, (R, 2) and (Rc, 2).
        self.uav_ray_dirs = _unit_circle(config.sensors.uav_rays)
        self.climber_ray_dirs = _unit_circle(config.sensors.climber_rays)
        #: Named slices of the observation vector (the table in `env.py`).
        self.obs_slices = observation_slices(config)
        self.obs_dim = self.obs_slices["shs"].stop
        # The climber's rays for all environments, for `global_state` (made once: it is called every step).
        self._climber_ray_slots = np.repeat(self._env_index, len(self.climber_ray_dirs))
        self._climber_ray_dirs_all = np.tile(self.climber_ray_dirs, (B, 1))
        self.state_dim = self._state_size()
        #: The safety filter (sim/safety.py) acts on this run's commands.
        self.filter_on = config.safety.filter and self.level in safety.FILTERED_LEVELS
        #: The run's constants, the episodes' data and the step state: the named groups the kernels take
        #: (`step_data`); their arrays are updated in place, so these records stay the core's live state.
        self.run = self._run_constants()
        self.episode = Episode(np.zeros((B, T + 1, 2)), np.zeros((B, T + 1, 2)), np.zeros((B, T + 1, 2)), np.zeros(B))
        #: Each UAV's nearest rock as the last step's measurement found it: the filter reuses it where the
        #: UAV is still at that point (a reset or a new bank forgets it).
        self.nearest = NearestRecord(B * N, len(self.uav_ray_dirs))
        self.step_state = StepState(np.zeros((B * N, dynamics.STATE_DIM)), np.zeros((B * N, 3)),
                                    np.zeros(B, dtype=np.int64), np.zeros((B, N, ACTION_DIM)), np.ones(B, dtype=bool),
                                    self.nearest.array)
        self._walls_record: BankArrays | None = None
        self._coarse_record: CoarseWalls | None = None
        starts.check_start_room(config)
        if config.wall_file is not None:
            # Parse now, so a bad file fails at construction, naming the file and line.
            self._wall_cache["file"] = Wall.from_csv(config.wall_file, max_spacing=config.wall.e, resample=True)

    def _run_constants(self) -> RunConstants:
        cfg, N = self.config, self.n_agents
        uav_rays = ray_table(self.uav_ray_dirs)
        others = np.array([[(i + k) % N for k in range(1, N)] for i in range(N)], dtype=np.intp).reshape(N, N - 1)
        # The filter's constants are checked here (ValueError naming the keys).
        filter_constants = (safety.pack_filter(cfg, self.params, CLIMBER_STANDOFF) if self.filter_on
                            else np.zeros(safety.N_FILTER_CONSTANTS))
        return RunConstants(
            level=int(self.level), max_steps=int(self.max_steps), obs_dim=int(self.obs_dim),
            command_scales=ActionScales.of(cfg, self.params).pack(),
            task=kernels.pack_constants(cfg, MAX_TILT, CLIMBER_STANDOFF), filter=filter_constants,
            uav_rays=uav_rays, climber_rays=ray_table(self.climber_ray_dirs),
            filter_rays=np.ascontiguousarray(safety.filter_rays(cfg, uav_rays)), others=others,
            obs_start=np.array([self.obs_slices[name].start for name in OBSERVED_BY_KERNEL], dtype=np.int64),
        )

    # The step state's arrays under their usual names (the same objects as in `step_state`, `episode`).
    state = property(lambda self: self.step_state.state, doc="(B*N, STATE_DIM) flight state")
    integral = property(lambda self: self.step_state.integral, doc="(B*N, 3) the position loop's integrators")
    step_count = property(lambda self: self.step_state.step_count, doc="(B,) control steps taken")
    last_action = property(lambda self: self.step_state.last_action, doc="(B, N, 4) the previous clipped action")
    needs_reset = property(lambda self: self.step_state.needs_reset, doc="(B,) ended or never started")
    climber_xy = property(lambda self: self.episode.climber_xy, doc="(B, T + 1, 2) the climber's wall points")
    climber_velocity = property(lambda self: self.episode.climber_velocity, doc="(B, T + 1, 2)")
    climber_normal = property(lambda self: self.episode.climber_normal, doc="(B, T + 1, 2) normals into the air")
    climber_reserve = property(lambda self: self.episode.climber_reserve, doc="(B,) r_c, m/s")

    def wall_record(self) -> BankArrays:
        """The wall bank's record for the kernels (`WallBank.arrays()`, remade when the bank is)."""
        if self._walls_record is None:
            self._walls_record = self.bank.arrays()
        return self._walls_record

    # ------------------------------------------------------------------ reset
    def reset(self, env_ids: np.ndarray, seeds: list[int | None]) -> None:
        """Start new episodes in the environments `env_ids`, each from its seed (None: fresh)."""
        for b, seed in zip(np.atleast_1d(env_ids), seeds):
            self._reset_one(int(b), seed)

    def _reset_one(self, b: int, seed: int | None) -> None:
        cfg = self.config
        if seed is None:
            # An unseeded reset continues the environment's own stream, so one seed fixes a whole run.
            seed = int(self._rngs[b].integers(2**62))
        rng = np.random.default_rng(seed)
        self._rngs[b] = rng
        wall_seed = cfg.wall_seed_offset + int(rng.integers(cfg.wall_pool_size or 2**31 - 1))
        wall = self.wall_of_seed(wall_seed)
        self.walls[b] = wall
        self.wall_seeds[b] = wall_seed
        self._place_wall(b, wall)

        times = self.times
        # A climber deep in a narrow spot may leave no room for the UAVs: draw another start.
        for _ in range(START_DRAWS if cfg.random_start else 1):
            climber = cfg.climber
            if cfg.random_start:
                # Leave room for the whole episode's travel before the wall's far end.
                margin = min(cfg.wall.end_margin, 0.25 * wall.length)
                last = max(margin, wall.length - margin - climber.speed * cfg.episode_seconds)
                climber = replace(climber, start_s=float(rng.uniform(margin, last)))
            traj = climber_trajectory(wall, climber, times, seed=int(rng.integers(2**31 - 1)))
            self.climber_xy[b] = traj.position
            self.climber_velocity[b] = traj.velocity
            self.climber_normal[b] = reset_kernels.air_normals(wall, traj.s, NORMAL_SMOOTHING)
            start_xy = starts.start_positions(cfg, self.bank, b, self.climber_xy[b, 0], rng)
            if start_xy is not None:
                break
        else:
            raise StartPlacementError(
                f"could not place {self.n_agents} UAVs in the air around the climber of wall seed "
                f"{wall_seed} (too little free space for da={cfg.geometry.da})"
            )
        if self.filter_on:
            self.climber_reserve[b] = safety.climber_reserve(self.climber_xy[b], cfg, self.params)
        z = np.full((self.n_agents, 1), cfg.geometry.climber_height)
        yaw = bearing(start_xy, self.climber_xy[b, 0])
        rows = slice(b * self.n_agents, (b + 1) * self.n_agents)
        self.state[rows] = dynamics.hover_state(np.hstack([start_xy, z]), yaw, self.params)
        self.integral[rows] = 0.0
        self.last_action[b] = 0.0
        self.step_count[b] = 0
        self.needs_reset[b] = False

    def _place_wall(self, b: int, wall: Wall) -> None:
        """Put the wall in slot b of the bank (and its coarse copy in the coarse bank, with its circles)."""
        self._walls_record = self._coarse_record = None  # a new bank or a regrown circle table: new records
        self.bank = self._placed(self.bank, b, wall, lambda w: w)
        if not self.filter_on:
            self.coarse_bank = self.bank
            return
        if self.config.safety.filter_tolerance == 0.0:
            self.coarse_bank = self.bank
        else:
            # Few vertices over the wall's area: the wall bank's cell budget keeps its cells at COARSE_CELL.
            self.coarse_bank = self._placed(self.coarse_bank, b, wall, self._coarse_wall, COARSE_CELL,
                                            self.bank.max_cells)
        circles = self._coarse_entry(wall)[2]
        if len(circles) > self.coarse_circles.shape[1]:
            grown = np.zeros((self.num_envs, int(1.5 * len(circles)), 3))
            grown[:, : self.coarse_circles.shape[1]] = self.coarse_circles
            self.coarse_circles = grown
        self.coarse_circles[b, : len(circles)] = circles
        self.coarse_circle_count[b] = len(circles)

    def coarse_walls(self) -> CoarseWalls:
        """What the filter queries its velocity ray and look-ahead on: the coarse bank's record with
        each slot's circles over its runs of segments and their counts."""
        if self._coarse_record is None:
            self._coarse_record = CoarseWalls(*self.coarse_bank.arrays(), self.coarse_circles,
                                              self.coarse_circle_count)
        return self._coarse_record

    def _placed(self, bank: WallBank | None, b: int, wall: Wall, copy: Callable[[Wall], Wall],
                cell: float = DEFAULT_CELL, max_cells: int | None = None) -> WallBank:
        """`bank` with `copy(wall)` in slot b, a new bank (of `cell`, `max_cells`) holding every
        slot's copy if it does not fit."""
        stored = copy(wall)
        if bank is None or len(stored) > bank.max_points:
            # Headroom so that walls of the same scenario rarely force a regrowth.
            capacity = int(1.5 * max(len(stored), bank.max_points if bank else 0))
            cells = None if max_cells is None else max(max_cells, 4 * capacity)
            bank = WallBank(self.num_envs, capacity, cell=cell, max_cells=cells)
            for other, w in enumerate(self.walls):
                if w is not None and other != b:
                    bank.set_wall(other, copy(w))
        bank.set_wall(b, stored)
        return bank

    def _coarse_wall(self, wall: Wall) -> Wall:
        """The wall's coarse copy, one object per wall (the bank shares rows by identity)."""
        return self._coarse_entry(wall)[1]

    def _coarse_entry(self, wall: Wall) -> tuple[Wall, Wall, np.ndarray]:
        """(wall, its coarse copy, the copy's `chunk_circles`), made once per wall (cached)."""
        entry = self._coarse_walls.get(id(wall))
        if entry is None or entry[0] is not wall:
            copy = coarse_wall(wall, self.config.safety.filter_tolerance, 0.99 * COARSE_CELL)
            entry = (wall, copy, chunk_circles(copy.points))
            self._coarse_walls[id(wall)] = entry
            if len(self._coarse_walls) > GRID_CACHE_SIZE:
                self._coarse_walls.popitem(last=False)
        self._coarse_walls.move_to_end(id(wall))
        return entry

    def wall_of_seed(self, wall_seed: int) -> Wall:
        """The wall of `wall_seed` (the scenario's file if it has one), cached."""
        if self.config.wall_file is not None:
            return self._wall_cache["file"]
        wall = self._wall_cache.get(wall_seed)
        if wall is None:
            wall = generate_wall(wall_seed, self.config.wall)
            self._wall_cache[wall_seed] = wall
            if len(self._wall_cache) > WALL_CACHE_SIZE:
                self._wall_cache.popitem(last=False)
        self._wall_cache.move_to_end(wall_seed)
        return wall

    # ------------------------------------------------------------------- step
    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every environment by one control step; `actions` is (B, N, 4), clipped to [-1, 1].

        Raises ValueError for a wrong shape or a NaN/inf action (naming the
        environment and UAV), RuntimeError if an environment has ended.
        """
        if self.needs_reset.any():
            b = int(np.argmax(self.needs_reset))
            raise RuntimeError(f"environment {b} has ended (or never started): call reset before step")
        B, N = self.num_envs, self.n_agents
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (B, N, ACTION_DIM):
            raise ValueError(f"actions must have shape ({B}, {N}, {ACTION_DIM}), got {actions.shape}")
        if not np.isfinite(actions).all():
            b, i = np.argwhere(~np.isfinite(actions).all(axis=2))[0]
            raise ValueError(f"action of environment {b}, uav_{i} is not finite: {actions[b, i].tolist()}")
        return self.advance(actions)

    def advance(self, actions: np.ndarray) -> StepResult:
        """`step` without its checks, for a caller that made them (the ParallelEnv, naming the
        agent): `actions` (B, N, 4) finite float64, every environment running."""
        run, walls, episode, step = self.run, self.wall_record(), self.episode, self.step_state
        action, t_next, prev_state, command = kernels.pre_step(actions, run, episode, step, checked=False)  # decode
        if self.filter_on:  # filter, reusing the nearest-rock record where its wall is unchanged
            self.nearest.for_bank(self.bank, self.n_agents)
            filtered, braking = safety.filter_commands(run, walls, self.coarse_walls(), episode, step, command,
                                                       checked=False)
        else:
            filtered = braking = np.zeros((self.num_envs, self.n_agents), dtype=bool)
        cascade.advance(step.state, step.integral, command, self.level, self._packed_params, self._packed_gains,
                        self.config.physics_dt, self.substeps)  # fly
        # Measure, rewards, ends (setting needs_reset) and observe in one kernel call, as task.py spells
        # them; a UAV whose state diverged inside the step keeps its last finite state and is terminated.
        out = kernels.post_step(run, walls, episode, step, Moved(action, prev_state, t_next, filtered), checked=False)
        step.step_count[:] = t_next
        step.last_action[:] = action
        if self.config.observation.include_shs:
            out.obs[..., self.obs_slices["shs"]] = self.shs_features(self._env_index)[:, None, :]
        return StepResult(out.obs, out.rewards, out.flags[kernels.B_TERMINATED], out.flags[kernels.B_TRUNCATED],
                          out.cause, dict(zip(REWARD_TERMS, out.terms)), kernels.quantities(out.f, out.flags),
                          filtered, braking)

    # ------------------------------------------------------------ measurement
    def nearest_noted(self) -> np.ndarray:
        """The nearest-rock record (`nearest_record.NearestRecord.for_bank`: the rows of an environment
        whose wall changed since the step that made them forgotten)."""
        return self.nearest.for_bank(self.bank, self.n_agents)

    def measure_now(self, env_ids: np.ndarray | None = None) -> StepQuantities:
        """The measurements of the environments `env_ids` (all by default) now, by the step's kernel
        (`kernels.measure`): what a reset reports before any step measured."""
        idx = self._env_index if env_ids is None else np.asarray(env_ids, dtype=np.intp)
        return kernels.measure(idx, self.run, self.wall_record(), self.episode, self.step_state, checked=False)

    def known_map(self, b: int) -> KnownMap:
        """Environment b's wall and climber now: the known map a scripted planner may use."""
        if self.walls[b] is None:
            raise RuntimeError("known_map() before reset(): there is no wall yet")
        c, v = self.climber_now()
        return KnownMap(self.walls[b], c[b].copy(), v[b].copy(), self.config.geometry.climber_height,
                        float(self.step_count[b] * self.config.control_dt))

    def known_maps(self) -> KnownMaps:
        """Every environment's `known_map`, in arrays (for batched planners)."""
        if any(w is None for w in self.walls):
            raise RuntimeError("known_maps() before every environment's reset(): there is no wall yet")
        c, v = self.climber_now()
        return KnownMaps(tuple(self.walls), c.copy(), v.copy(), self.config.geometry.climber_height,
                         self.step_count * self.config.control_dt)

    def climber_now(self) -> tuple[np.ndarray, np.ndarray]:
        """(B, 2) climber positions and velocities at the current step."""
        t = self.step_count
        return self.climber_xy[self._env_index, t], self.climber_velocity[self._env_index, t]

    def climber_eye(self) -> np.ndarray:
        """(B, 2) the climber's body centre, CLIMBER_STANDOFF into the air."""
        t = self.step_count
        return self.climber_xy[self._env_index, t] + CLIMBER_STANDOFF * self.climber_normal[self._env_index, t]

    def shs(self, b: int) -> SHS:
        """The safe hovering space of environment b at the current step (SPEC §3)."""
        c = self.climber_xy[b, self.step_count[b]]
        return compute_shs(self.walls[b], c, self.config.geometry.shs_radius)

    # ------------------------------------------------------------ observation
    def observe(self, env_ids: np.ndarray | None = None) -> np.ndarray:
        """(len(env_ids), N, obs_dim) float32 observations (all envs by default), by the step's kernel."""
        idx = self._env_index if env_ids is None else np.asarray(env_ids, dtype=np.intp)
        out = kernels.observe(idx, self.run, self.wall_record(), self.episode, self.step_state, checked=False)
        if self.config.observation.include_shs:
            out[..., self.obs_slices["shs"]] = self.shs_features(idx)[:, None, :]
        return out

    def global_state(self) -> np.ndarray:
        """(B, state_dim) float32 for centralised critics: the climber, every UAV, the free space."""
        cfg = self.config
        B, N = self.num_envs, self.n_agents
        pos = self.state[:, dynamics.POS].reshape(B, N, 3)
        vel = self.state[:, dynamics.VEL].reshape(B, N, 3)
        euler = self.state[:, dynamics.EULER].reshape(B, N, 3)
        c, vc = self.climber_now()
        c3 = np.column_stack([c, np.full(B, cfg.geometry.climber_height)])
        per_uav = np.concatenate(
            [(pos - c3[:, None, :]) / cfg.geometry.shs_radius, vel / cfg.action.max_speed,
             euler[..., :2], np.sin(euler[..., 2:]), np.cos(euler[..., 2:])],
            axis=-1,
        ).reshape(B, N * 10)
        ranges = self._climber_ranges()
        return np.concatenate([vc / cfg.action.max_speed, per_uav, ranges], axis=-1).astype(np.float32)

    def _climber_ranges(self) -> np.ndarray:
        """(B, climber_rays) the climber's range readings / ray_range, for every environment."""
        reach = self.config.sensors.ray_range
        if len(self.climber_ray_dirs) == 0:
            return np.zeros((self.num_envs, 0))
        origins = np.repeat(self.climber_eye(), len(self.climber_ray_dirs), axis=0)
        hits = ray_cast(self.bank, self._climber_ray_slots, origins, self._climber_ray_dirs_all, reach) / reach
        return hits.reshape(self.num_envs, -1)

    def shs_features(self, idx: np.ndarray) -> np.ndarray:
        """(len(idx), 5): alpha / 2 pi, (a0 - c) / l, (a_end - c) / l. Computes the SHS, so only on request."""
        idx = np.asarray(idx, dtype=np.intp)
        l = self.config.geometry.shs_radius
        s = safe_hovering_spaces(self.bank, idx, self.climber_xy[idx, self.step_count[idx]], l)
        return np.column_stack([s.alpha / (2 * np.pi), (s.a0 - s.climber) / l, (s.a_end - s.climber) / l])

    def _state_size(self) -> int:
        return 2 + 10 * self.n_agents + len(self.climber_ray_dirs)


def _unit_circle(k: int) -> np.ndarray:
    ang = 2.0 * np.pi * np.arange(k) / max(k, 1)
    return np.c_[np.cos(ang), np.sin(ang)]
