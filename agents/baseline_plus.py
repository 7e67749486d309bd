"""`baseline-plus`: the paper's method (SHS -> formation -> cascade) with its open problems (§VII) solved.

Per control step, for the climber c of the known map (the same inputs as
`agents.baseline.FormationBaseline`):

1. the SHS at c (eqs. 1-4);
2. the sector to plan in: the part of the SHS that the SHS `horizon` s ahead
   along the climber's velocity also covers (`set_points.sector_intersection`),
   so a corner about to cut the sector has its UAVs already out of the cut;
3. the slots (`agents.set_points.plan_layers`): the paper's heuristic (eqs.
   6-16) planned with a buffer on dc, da, the edge margin and l, on the
   fewest altitude layers (1-3) that fit; with `spread` on (the default), on
   the number of layers whose views triangulate the climber best
   (`plan_views`, docs/baseline_plus.md);
4. the slots matched to the UAVs' references (minimum total squared 3-D
   distance, as the baseline does with its positions);
5. a goal per UAV: along the arc round the climber when its reference is in
   the sector (`set_points.arc_goal`); otherwise the nearest point of the
   planning sector's core (angle and radius clipped) when the segment there
   is free of the inflated rock and of the climber's disc, so the UAV is back
   in the sector soonest, then along the arc; else straight to the slot when
   that segment is free, else along a shortest path through the free space
   (`agents.entry_paths`);
6. a jerk-limited reference moving towards the goal at the goal's velocity
   (`agents.jerk_limited`), with faster bounds while it is outside the
   sector (`PlusParams.fast_limits`, within the filter's speed cap), fed to
   the cascade with its velocity and acceleration fed forward (see
   `feedforward_target`; the climber's velocity the env feeds forward is
   predicted one step ahead along the wall, `_climber_next`);
7. the camera looks at the climber from where the UAV is (yaw action 0).

With the SHS empty the goals are held fixed in the world (as the baseline).
Every part can be switched off (`PlusParams`) for the ablation table; all off
is the paper's set points with a look-at-climber camera.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields

import numpy as np

from agents.baseline import act_per_agent, assign_slots, reconstruct_state
from agents.entry_paths import EntryParams, FreeSpace, carrot, next_vertex
from agents.jerk_limited import JerkLimitedReference, JerkLimits
from agents.reference_fence import FenceParams, envelope
from agents.set_points import (
    SlotPlan,
    arc_goal,
    plan_layers,
    plan_views,
    sector_core,
    sector_intersection,
    sector_polar,
)
from climb_env.config.presets import load_quadrotor_params
from climb_env.env import ClimbParallelEnv
from climb_env.flight import dynamics
from climb_env.geometry.shs import SHS, compute_shs

#: Control steps between two re-plans of an entry path (the slot moves with the climber).
REPLAN_STEPS = 25
#: An entry path is re-planned at once when its slot has moved this far from the path's end, m.
REPLAN_SLOT_MOVE = 2.0
#: Halvings of the lookahead `_free_carrot` tries before it takes the path point nearest the reference.
CARROT_HALVINGS = 4
#: m inside da + buffer over which the push between two references grows to full (`separation_push`).
SEPARATION_BAND = 1.0
#: A layer count in use is kept while its predicted triangulation error is within this of the best.
LAYER_KEEP = 0.05
#: The switches (`--policy-option key=on|off`) of `PlusParams`.
SWITCHES = ("buffer", "smooth", "entry", "layers", "spread", "hurry", "nearest_entry", "fence")
#: The fields of `PlusParams` that are not `--policy-option`s.
NESTED = ("limits", "fast_limits", "entry_params", "fence_params")


@dataclass(frozen=True)
class PlusParams:
    """Options of `baseline-plus`; each switch is one row of the ablation table."""

    buffer: bool = True  #: plan with the margins below (False: on the constraints, as the paper)
    smooth: bool = True  #: jerk-limited set points with feed-forward (False: the slots themselves)
    entry: bool = True  #: free paths (straight when free, else shortest) from outside the sector
    layers: bool = True  #: altitude layers for an SHS too small (False: clip to l, as the baseline)
    spread: bool = True  #: the layer count that triangulates best (False: the fewest that fit; see docs)
    hurry: bool = True  #: `fast_limits` for a reference outside the sector
    nearest_entry: bool = True  #: from outside, to the sector's nearest core point first (False: to the slot)
    fence: bool = True  #: references aim no faster at rock or each other than they can stop (reference_fence)
    buffer_m: float = 1.0  #: m added to dc, da and the edge margin, and taken from l
    lookahead: float = 3.0  #: m, how far along the arc or path the reference's goal runs ahead
    horizon: float = 3.0  #: s ahead along the climber's velocity of the SHS the plan also fits (0: now only)
    #: Gentle in the sector: the cameras' shake is the reference's jerk over g (docs/baseline_plus.md).
    limits: JerkLimits = field(default_factory=lambda: JerkLimits(max_acceleration=1.5, max_jerk=3.0, kp=0.5))
    #: Per axis; 3.5 m/s keeps the planar speed (<= 3.5 sqrt 2) under the filter's 5 m/s cap.
    fast_limits: JerkLimits = field(default_factory=lambda: JerkLimits(max_velocity=3.5, max_acceleration=4.0,
                                                                       max_jerk=12.0, kp=1.0))
    entry_params: EntryParams = field(default_factory=EntryParams)
    fence_params: FenceParams = field(default_factory=FenceParams)

    def __post_init__(self) -> None:
        for name in SWITCHES:
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"PlusParams.{name} must be on or off (a bool), got {getattr(self, name)!r}")
        for name in ("buffer_m", "lookahead", "horizon"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise ValueError(f"PlusParams.{name} must be a finite number >= 0, got {v!r}")
        if not self.lookahead > 0:
            raise ValueError(f"PlusParams.lookahead must be > 0, got {self.lookahead!r}")

    @classmethod
    def option_names(cls) -> list[str]:
        """The keys accepted by `--policy-option` (the scalar fields)."""
        return [f.name for f in fields(cls) if f.name not in NESTED]


def feedforward_target(position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                       env_feedforward: np.ndarray, k1: np.ndarray, k2: np.ndarray) -> np.ndarray:
    """The position command that makes the env's PD loop (eq. 29) track (p, v, a) of the reference.

    The waypoint level feeds the climber's velocity forward (sim/kernels `_pre_step`), so
    `A = k1 (p* - p) + k2 (v_c - v)`. Commanding p* = p_r + (k2 (v_r - v_c) + a_r)/k1 gives
    `A = k1 (p_r - p) + k2 (v_r - v) + a_r`: the reference's velocity and acceleration fed
    forward, exactly, while the integral gain is 0 (the scenarios' default).
    """
    return position + (k2 * (velocity - env_feedforward) + acceleration) / k1


def separation_push(here: np.ndarray, reach: float, lookahead: float) -> np.ndarray:
    """(N, 3) goal corrections that part two references closer than `reach` (3-D).

    Transitions (a slot jump, an entry) can send one UAV's path through
    another's. Each close pair pushes both goals apart, in proportion to how
    far inside `reach` they are, along their separating vector plus a vertical
    tie-break (the higher index climbs), so head-on meetings pass one above
    the other instead of stalling.
    """
    n = here.shape[0]
    rel = here[:, None, :] - here[None, :, :]
    dist = np.linalg.norm(rel, axis=-1) + np.eye(n) * reach
    weight = np.clip((reach - dist) / SEPARATION_BAND, 0.0, 1.0)
    tie = np.sign(np.arange(n)[:, None] - np.arange(n)[None, :])
    away = rel / np.maximum(dist, 1e-9)[..., None]
    away[..., 2] += 0.5 * tie
    away /= np.maximum(np.linalg.norm(away, axis=-1, keepdims=True), 1e-9)
    return lookahead * (weight[..., None] * away).sum(axis=1)


def within_range(here: np.ndarray, wanted: np.ndarray, reach: float) -> np.ndarray:
    """(K, 2) waypoint offsets inside the waypoint level's box |x|, |y| <= reach round the climber.

    An offset beyond the box is taken where the chord from the UAV (`here`, offset too) to it
    leaves the box, so the UAV still flies along that chord, the way its reference goes; scaling
    the offset into the box instead would aim it at the climber, through whatever rock lies
    between (rugged seed 8, filter off: an entry path 20.4 m from the climber). A UAV itself
    outside the box is held at the box's nearest point.
    """
    step = wanted - here
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        limits = np.where(step > 0, (reach - here) / step, np.where(step < 0, (-reach - here) / step, np.inf))
    fraction = np.clip(limits.min(axis=1, initial=1.0), 0.0, 1.0)
    chord = here + fraction[:, None] * step
    outside = np.abs(here).max(axis=1) > reach
    chord[outside] = np.clip(here[outside], -reach, reach)
    return np.clip(chord, -reach, reach)


def _segment_clear_of_disc(p: np.ndarray, q: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """(K,) bool: the segments p_k q_k stay >= radius from `centre`."""
    d = q - p
    t = np.clip(((centre - p) * d).sum(axis=1) / np.maximum((d * d).sum(axis=1), 1e-12), 0.0, 1.0)
    closest = p + t[:, None] * d
    return np.hypot(*(closest - centre).T) >= radius


class BaselinePlus:
    """The `baseline-plus` policy over a `ClimbParallelEnv` at the waypoint level (module docstring).

    After each `act`: `offsets` (N, 3) the reference set points relative to the
    climber, `plan` the slots, `shs` the SHS, `paths` the entry paths in use.
    """

    def __init__(self, env: ClimbParallelEnv, params: PlusParams | None = None) -> None:
        cfg = env.config
        if cfg.action_type != "waypoint":
            raise ValueError(f"baseline-plus drives the 'waypoint' level, not {cfg.action_type!r}")
        self.env, self.config = env, cfg
        self.params = params if params is not None else PlusParams()
        self.n = cfg.n_agents
        g = cfg.geometry
        self.margin = 0.5 * g.da if g.margin is None else g.margin
        self.buffer = self.params.buffer_m if self.params.buffer else 0.0
        if not g.shs_radius - self.buffer > g.dc + self.buffer:
            raise ValueError(f"PlusParams.buffer_m = {self.buffer}: leaves no room between dc + buffer "
                             f"and geometry.shs_radius - buffer")
        if self.params.layers and g.da + self.buffer > cfg.action.altitude_range:
            raise ValueError(f"layers need action.altitude_range >= da + buffer = {g.da + self.buffer}")
        gains = cfg.control
        self.k1 = np.array([gains.xy_k1, gains.xy_k1, gains.z_k1])
        self.k2 = np.array([gains.xy_k2, gains.xy_k2, gains.z_k2])
        self.quad = load_quadrotor_params(cfg.quadrotor)
        self.obs_slices = env.core.obs_slices
        self._free: FreeSpace | None = None
        self._free_wall = None
        self.reset()

    def reset(self) -> None:
        """Forget the reference, the plan and the paths (call after `env.reset`)."""
        fast = self.params.fast_limits if self.params.hurry else None
        self.reference = JerkLimitedReference(self.params.limits, self.config.control_dt, fast)
        self.offsets: np.ndarray | None = None
        self.plan = None
        self.shs: SHS | None = None
        self.paths: list[np.ndarray | None] = [None] * self.n
        self._path_age = np.zeros(self.n, dtype=np.int64)
        self._goals: np.ndarray | None = None  #: (N, 3) world goals of the last non-empty SHS
        self._layers: int | None = None  #: the layer count in use
        self.planning_sector: SHS | None = None  #: the sector the slots were planned in

    def free_space(self) -> FreeSpace:
        """The inflated free space of the current wall (rebuilt when the env draws a new wall)."""
        wall = self.env.known_map().wall
        if self._free is None or self._free_wall is not wall:
            self._free, self._free_wall = FreeSpace(wall, self.params.entry_params), wall
        return self._free

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Actions for every live agent from their observations."""
        return act_per_agent(self.env.possible_agents, self.act_array, observations)

    def act_array(self, obs: np.ndarray) -> np.ndarray:
        """(N, 4) normalised waypoint actions from (N, obs_dim) observations."""
        g, act = self.config.geometry, self.config.action
        km = self.env.known_map()
        c, vc, z_c = km.climber, km.climber_velocity, km.climber_height
        c_next, vc_next = self._climber_next(c, vc)
        c_next3 = np.r_[c_next, z_c]
        state = reconstruct_state(obs, np.r_[c, z_c], g.shs_radius, act.max_speed, self.quad.w_max,
                                  self.obs_slices, False)
        pos, vel = state[:, dynamics.POS], state[:, dynamics.VEL]
        if self.reference.position is None:
            self.reference.start(pos, vel)
        here = self.reference.position if self.params.smooth else pos
        goals, goal_vel, outside = self._goals_for(c, vc, z_c, here)
        if self.params.smooth:
            aim = self._fence(outside) if self.params.fence else None
            self.reference.step(goals, goal_vel, hurry=outside, aim=aim)
            ref = self.reference
            set_points = ref.position
            target = feedforward_target(ref.position, ref.velocity, ref.acceleration, np.r_[vc_next, 0.0],
                                        self.k1, self.k2)
        else:
            set_points = target = goals
        self.offsets = set_points - c_next3
        cmd = target - c_next3
        out = np.zeros((self.n, 4))
        out[:, :2] = within_range(pos[:, :2] - c_next3[:2], cmd[:, :2], act.waypoint_range) / act.waypoint_range
        out[:, 2] = np.clip(cmd[:, 2] / act.altitude_range, -1.0, 1.0)
        return out  # yaw action 0: each camera looks at the climber from where its UAV is

    # ------------------------------------------------------------ internals
    def _fence(self, outside: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        """The references' braking envelope now: from the rock where outside the planning sector or
        with the SHS gone (the sector's arcs are free air), from each other always."""
        rock_rows = outside | (self.shs.empty or not self.shs.alpha > 0)
        return envelope(self.reference, self.env.known_map().wall, outside, rock_rows, self.params.fence_params)

    def _climber_next(self, c: np.ndarray, vc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The climber's position and velocity one control period ahead, along the wall at its speed now.

        The waypoint level commands relative to the climber at the next step and feeds that step's
        velocity forward (sim/kernels `_pre_step`); the climber moves along the wall (SPEC §2,
        velocity = speed x unit tangent), so its velocity turns at each wall vertex. Predicting the
        turn keeps the feed-forward compensation (`feedforward_target`) exact through it; with
        v_c(t) instead, each vertex is a one-step jump of k2 dv_c in the commanded acceleration.
        """
        speed = float(np.hypot(*vc))
        if not speed > 0.0:
            return c, vc
        wall = self.env.known_map().wall
        s = wall.locate(c).s
        sign = 1.0 if float(np.dot(vc, wall.tangent_at(s))) >= 0.0 else -1.0
        s_next = s + sign * speed * self.config.control_dt
        return wall.point_at(s_next), sign * speed * wall.tangent_at(s_next)

    def _goals_for(self, c: np.ndarray, vc: np.ndarray, z_c: float, here: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3) world goals, (N, 3) their velocities and (N,) which references should hurry."""
        g = self.config.geometry
        shs = compute_shs(self.env.known_map().wall, c, g.shs_radius)
        self.shs = shs
        outside = np.zeros(self.n, dtype=bool)
        if shs.empty or not shs.alpha > 0:
            # Hold the last goals fixed in the world (the rock closing the sector moves with the climber).
            if self._goals is None:
                self._goals = here.copy()
            return self._goals, np.zeros((self.n, 3)), outside
        sector = self._planning_sector(shs, c, vc)
        plan = self._plan(sector)
        slots = np.c_[plan.positions, z_c + plan.altitudes]
        slots = slots[assign_slots(here, slots)]
        self._goals = slots
        vel = np.tile(np.r_[vc, 0.0], (self.n, 1))
        if not self.params.smooth:
            return slots, vel, outside
        goals = slots.copy()
        ang, rad = sector_polar(shs, here[:, :2])
        in_sector = (ang >= 0.0) & (ang <= shs.alpha) & (rad <= shs.radius) & (rad >= g.dc)
        # Hurried: outside the planning sector (outside the SHS, or in the part a corner is about to cut).
        plan_ang, _ = sector_polar(sector, here[:, :2])
        outside = ~in_sector | (plan_ang < 0.0) | (plan_ang > sector.alpha)
        if in_sector.any():
            idx = np.flatnonzero(in_sector)
            # Slots in the SHS's own frame: the planning sector is a part of it, so the arcs stay inside.
            slot_ang, slot_rad = sector_polar(shs, slots[idx, :2])
            goals[idx, :2] = arc_goal(shs, here[idx, :2], slot_ang, slot_rad, self.params.lookahead,
                                      g.dc + self.buffer)
        out = np.flatnonzero(~in_sector)
        if self.params.entry and out.size:
            goals[out, :2] = self._entry_goals(out, c, here[out, :2], slots[out, :2], sector)
            # A path is fixed in the world: the climber's velocity fed with its carrot would pull
            # the reference off the path's chords, towards the rock the path bends round.
            on_path = out[[self.paths[a] is not None for a in out]]
            vel[on_path] = 0.0
        pushed = goals + separation_push(here, g.da + self.buffer, self.params.lookahead)
        # A push must not lead towards the rock: inside the sector it is projected back into the
        # sector's core (the edge margin kept); outside, it is kept only if its segment is free.
        core = sector_core(shs, pushed[in_sector, :2], self.margin + self.buffer, g.dc + self.buffer,
                           shs.radius - self.buffer)
        pushed[in_sector, :2] = core
        if out.size:
            ok = self.free_space().segments_free(here[out, :2], pushed[out, :2])
            pushed[out[~ok], :2] = goals[out[~ok], :2]
        return pushed, vel, outside

    def _planning_sector(self, shs: SHS, c: np.ndarray, vc: np.ndarray) -> SHS:
        """The part of the SHS that the SHS `horizon` s ahead along the climber's path also covers.

        The climber climbs along the wall, so its point ahead is taken along the wall's arc length
        (its velocity's tangential part times the horizon), not along the straight line.
        """
        wall = self.env.known_map().wall
        s = wall.locate(c).s
        advance = float(np.dot(vc, wall.tangent_at(s))) * self.params.horizon
        if not abs(advance) > 1e-6:
            sector = shs
        else:
            ahead = compute_shs(wall, wall.point_at(s + advance), self.config.geometry.shs_radius)
            sector = sector_intersection(shs, ahead)
        self.planning_sector = sector
        return sector

    def _plan(self, sector: SHS) -> SlotPlan:
        """The slots in `sector`: the best-triangulating layer count (`spread`), else the fewest that fit."""
        g, p = self.config.geometry, self.params
        if p.layers and p.spread:
            plan = plan_views(sector, self.n, g.dc, g.da, self.margin, self.buffer, 3,
                              keep=self._layers, keep_within=LAYER_KEEP)
        else:
            plan = plan_layers(sector, self.n, g.dc, g.da, self.margin, self.buffer, 3 if p.layers else 1)
        self.plan, self._layers = plan, plan.layers
        return plan

    def _entry_goals(self, agents: np.ndarray, c: np.ndarray, here: np.ndarray, slots: np.ndarray,
                     sector: SHS) -> np.ndarray:
        """Goals for references outside the sector (module docstring, step 5)."""
        free = self.free_space()
        g = self.config.geometry
        radius = g.dc + self.buffer
        goals = slots.copy()
        near = np.zeros(len(agents), dtype=bool)
        if self.params.nearest_entry:
            # Angle and radius clipped into the core: the sector's nearest safe point, where the arc takes over.
            entry = sector_core(sector, here, self.margin + self.buffer, radius, sector.radius - self.buffer)
            near = free.segments_free(here, entry) & _segment_clear_of_disc(here, entry, c, radius)
            goals[near] = entry[near]
        straight = free.segments_free(here, slots) & _segment_clear_of_disc(here, slots, c, radius)
        for k, agent in enumerate(agents):
            if near[k] or straight[k]:
                self.paths[agent] = None
                continue
            path = self.paths[agent]
            stale = (path is None or self._path_age[agent] >= REPLAN_STEPS
                     or np.hypot(*(path[-1] - slots[k])) > REPLAN_SLOT_MOVE)
            if stale:
                path = free.shortest_path(here[k], slots[k], avoid=(c, radius))
                self.paths[agent], self._path_age[agent] = path, 0
            self._path_age[agent] += 1
            goals[k] = self._free_carrot(free, path, here[k])
        return goals

    def _free_carrot(self, free: FreeSpace, path: np.ndarray, here: np.ndarray) -> np.ndarray:
        """The carrot `lookahead` m along `path`, brought back along it (halving the lookahead, at
        most CARROT_HALVINGS times, then the end of the path's edge `here` is on, which the edge
        itself reaches: the reference never stalls) until the chord from `here` is free: a carrot past a bend of the path round the rock would have the reference cut the
        bend, inside the clearance the path keeps (rugged seed 8, filter off: a rock contact 1.5 s
        into the entry, the reference 0.7 m off its path)."""
        lookahead = self.params.lookahead
        for _ in range(CARROT_HALVINGS):
            goal, _ = carrot(path, here, lookahead)
            if free.segments_free(here[None], goal[None])[0]:
                return goal
            lookahead *= 0.5
        return next_vertex(path, here)

