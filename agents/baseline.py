"""The paper's scripted policy: SHS -> formation -> camera yaws -> cascade (§IV-V, eqs. 1-17, 25-34).

At every control step, for the climber c given by the env's known map:

1. the safe hovering space at c (eqs. 1-4, `climb_env.geometry.shs.compute_shs`);
2. the formation inside it (eqs. 5-16): the paper's heuristic by default, the
   NLP (eqs. 10-14) as an option;
3. the camera yaws psi*_i towards the climber (eq. 17);
4. the actions: at the `waypoint` level the offsets a_i - c over the action's
   waypoint range and the yaw offset wrap(psi*_i - bearing(p_i, c)) over the
   maximum yaw offset, tracked by the env's cascade; at the `rotor` level the
   policy runs the cascade itself (eqs. 25-34, `climb_env.flight.cascade`) on a state
   rebuilt from the observation (see `reconstruct_state`).

The policy reads only the public ParallelEnv API: the observations, the
config (the scenario's numbers), and `known_map()` — what the paper assumes
the crew knows (the wall's cartography and the climber's position). It is a
fair peer of a learned policy, which sees the same observations.

Choices the paper leaves open (measured in the report of issue 5):

- slot assignment: by index, matched once at the first step (minimum total
  squared distance, `scipy.optimize.linear_sum_assignment`), or re-matched at
  every step. "matched" (every step) is the default. Measured on paper.yaml,
  seeds 0-5, the smallest UAV-UAV distance of an episode: by index 0.10-0.58 m
  (the random start positions make the index order cross paths), matched once
  0.39-2.5 m (the slots jump when the sector rotates at a corner and agents
  cross), matched every step 1.37-2.5 m, at +0.1 ms per step.
- an infeasible formation (some d_i > l, "the SHS is smaller than the
  formation needs"): the distances are clipped to l. The SHS is the only region
  certified free of rock; outside it a UAV may meet the wall (terminal), while
  a clipped formation only gives up some of the da spacing in narrow places.
- an empty SHS (no free sector): the last set points are held fixed in the
  world (holding them relative to the moving climber drags them into the rock
  that closed the sector); before any formation exists, each UAV holds its
  position.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from agents.formation import formation_positions, plan_formation
from climb_env.config.presets import load_quadrotor_params
from climb_env.flight import cascade
from climb_env.flight import dynamics
from climb_env.env import ClimbParallelEnv
from climb_env.sim.task import ACTION_TYPES, ActionContext, ActionScales, bearing
from climb_env.geometry.shs import SHS, compute_shs

ASSIGNMENTS = ("index", "matched_once", "matched")
METHODS = ("heuristic", "nlp")
YAW_MODES = ("formation", "climber")


@dataclass(frozen=True)
class BaselineParams:
    """Options of the scripted policy (the defaults are the paper's method)."""

    method: str = "heuristic"  #: "heuristic" (§IV) or "nlp" (eqs. 10-14)
    assignment: str = "matched"  #: "index", "matched_once" or "matched" (see the module docstring)
    yaw: str = "formation"  #: "formation": psi*_i of eq. 17; "climber": look at the climber from where the UAV is
    #: m added to dc and da when planning. The paper's formation sits ON its constraints (eqs. 11-12 active),
    #: so any tracking error is a violation; a buffer trades compactness for margin.
    buffer: float = 0.0

    def __post_init__(self) -> None:
        for name, allowed in (("method", METHODS), ("assignment", ASSIGNMENTS), ("yaw", YAW_MODES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"BaselineParams.{name} must be one of {list(allowed)}, got {getattr(self, name)!r}")
        b = self.buffer
        if isinstance(b, bool) or not isinstance(b, (int, float)) or not (np.isfinite(b) and b >= 0):
            raise ValueError(f"BaselineParams.buffer must be a finite number >= 0, got {b!r}")


def reconstruct_state(
    obs: np.ndarray, climber_xyz: np.ndarray, shs_radius: float, max_speed: float,
    w_max: float, slices: dict[str, slice], rotor_level: bool,
) -> np.ndarray:
    """(N, 16) quadrotor states (`climb_env.flight.dynamics` layout) from (N, obs_dim) observations.

    Position, velocity, roll, pitch, yaw and body rates come from the
    observation (float32, so to ~1e-6 relative) and the climber's position from
    the known map. Rotor speeds are not observed: at the rotor level the last
    action's commanded speeds stand in for them (they differ by the motor lag);
    otherwise the hover value is irrelevant and set to 0. They enter the
    controller only through the small gyroscopic term (eq. 20). `slices` are
    the observation's rows, `climb_env.sim.task.observation_slices(config)`.
    """
    o = np.asarray(obs, dtype=np.float64)
    state = np.zeros((o.shape[0], dynamics.STATE_DIM))
    state[:, dynamics.POS] = climber_xyz + o[:, slices["relative_position"]] * shs_radius
    state[:, dynamics.VEL] = o[:, slices["velocity"]] * max_speed
    euler = state[:, dynamics.EULER]
    euler[:, :2] = o[:, slices["roll_pitch"]]
    sin_yaw, cos_yaw = o[:, slices["sin_cos_yaw"]].T
    euler[:, 2] = np.arctan2(sin_yaw, cos_yaw)
    state[:, dynamics.RATES] = o[:, slices["body_rates"]] * np.pi
    if rotor_level:
        state[:, dynamics.ROTORS] = 0.5 * (o[:, slices["last_action"]] + 1.0) * w_max
    return state


def act_per_agent(names: list[str], act_array, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:  # noqa: ANN001
    """The ParallelEnv's action dict from a planner's `act_array` ((N, obs_dim) -> (N, 4)) over every agent."""
    actions = act_array(np.stack([np.asarray(observations[a]) for a in names]))
    return {a: actions[i].astype(np.float32) for i, a in enumerate(names) if a in observations}


def assign_slots(positions: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """perm with agent k -> slot perm[k], minimising the total squared distance (linear assignment).

    Squared distances make crossing paths never optimal: swapping the ends of
    two crossing straight paths always lowers the sum of squares.
    """
    cost = ((positions[:, None, :] - slots[None, :, :]) ** 2).sum(axis=-1)
    rows, cols = linear_sum_assignment(cost)
    perm = np.empty(len(rows), dtype=np.intp)
    perm[rows] = cols
    return perm


class FormationBaseline:
    """The paper's scripted policy over a `ClimbParallelEnv` (module docstring).

    After each `act`, `offsets` (N, 3) holds the set points relative to the
    climber (the env adds them to the climber's position at the next step),
    `yaw_set_points` (N,) the psi*_i, and `formation` / `shs` the plan.
    """

    def __init__(self, env: ClimbParallelEnv, params: BaselineParams | None = None) -> None:
        self.env = env
        self.params = params if params is not None else BaselineParams()
        cfg = env.config
        if cfg.action_type not in ("waypoint", "rotor"):
            raise ValueError(f"FormationBaseline drives the 'waypoint' or 'rotor' level, not {cfg.action_type!r}")
        self.config = cfg
        self.n = cfg.n_agents
        self.rotor_level = cfg.action_type == "rotor"
        self.quad = load_quadrotor_params(cfg.quadrotor)
        self.scales = ActionScales.of(cfg, self.quad)
        self.obs_slices = env.core.obs_slices
        self.reset()

    def reset(self) -> None:
        """Forget the slot assignment and the last formation (call after `env.reset`)."""
        self.perm: np.ndarray | None = None
        self.offsets: np.ndarray | None = None
        self.yaw_set_points: np.ndarray | None = None
        self.shs: SHS | None = None
        self.formation = None
        self._integral = np.zeros((self.n, 3))
        self._held: np.ndarray | None = None  #: world set points held while the SHS is empty
        self._planned_at = np.zeros(2)  #: the climber position of the last formation

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Actions for every live agent from their observations (eqs. 1-17, then 25-34 at the rotor level)."""
        return act_per_agent(self.env.possible_agents, self.act_array, observations)

    def act_array(self, obs: np.ndarray) -> np.ndarray:
        """(N, 4) normalised actions from (N, obs_dim) observations."""
        cfg, g, act = self.config, self.config.geometry, self.config.action
        km = self.env.known_map()
        c = km.climber
        dt = cfg.control_dt
        # The env adds waypoint offsets to the climber at the NEXT step; predict it from the known velocity.
        c_next = c + km.climber_velocity * dt
        c3 = np.r_[c, km.climber_height]
        state = reconstruct_state(
            obs, c3, g.shs_radius, act.max_speed, self.quad.w_max, self.obs_slices, self.rotor_level
        )
        xy = state[:, 0:2]
        self._plan(c, xy - c)
        yaw_cmd = self.yaw_set_points if self.params.yaw == "formation" else bearing(xy, c_next)
        if self.rotor_level:
            return self._rotor_actions(state, c_next, km.climber_velocity, km.climber_height, yaw_cmd)
        ctx = ActionContext(xy, np.broadcast_to(c_next, xy.shape), np.broadcast_to(km.climber_velocity, xy.shape))
        target = np.c_[c_next + self.offsets[:, :2], km.climber_height + self.offsets[:, 2]]
        command = np.c_[target, np.zeros((self.n, 3)), yaw_cmd]
        return ACTION_TYPES["waypoint"].encode(command, ctx, self.scales)

    # ------------------------------------------------------------ internals
    def _plan(self, c: np.ndarray, rel_xy: np.ndarray) -> None:
        """Update offsets / yaw_set_points from the SHS at c; rel_xy (N, 2) the UAVs' positions minus c."""
        g = self.config.geometry
        shs = compute_shs(self.env.known_map().wall, c, g.shs_radius)
        self.shs = shs
        b = self.params.buffer
        form = plan_formation(shs, self.n, g.dc + b, g.da + b, self.params.method, g.margin)
        self.formation = form
        if shs.empty:
            # Hold the last set points fixed in the world (not relative to the moving climber, which
            # would drag them into the rock that closes the sector); before any plan, hold position.
            if self._held is None:
                self._held = c + rel_xy if self.offsets is None else self._planned_at + self.offsets[:, :2]
            self.offsets = np.c_[self._held - c, np.zeros(self.n)]
            self.yaw_set_points = bearing(self._held, c)
            return
        self._held = None
        self._planned_at = c
        slots, yaws = form.positions, form.yaws
        if not form.feasible:
            slots, yaws = formation_positions(shs, np.minimum(form.distances, shs.radius))
        slots_rel = slots - c
        if self.perm is None or self.params.assignment == "matched":
            self.perm = np.arange(self.n) if self.params.assignment == "index" else assign_slots(rel_xy, slots_rel)
        self.offsets = np.c_[slots_rel[self.perm], np.zeros(self.n)]
        self.yaw_set_points = yaws[self.perm]

    def _rotor_actions(
        self, state: np.ndarray, c_next: np.ndarray, v_climber: np.ndarray, z_c: float, yaw: np.ndarray
    ) -> np.ndarray:
        """Run the cascade (eqs. 25-34) once per control step and return normalised rotor speeds."""
        cfg = self.config
        target = np.c_[c_next + self.offsets[:, :2], z_c + self.offsets[:, 2]]
        command = np.c_[target, np.tile(np.r_[v_climber, 0.0], (self.n, 1)), yaw]
        w = cascade.rotor_commands(
            state, self._integral, command, cascade.LEVEL_POSITION, self.quad, cfg.control, cfg.control_dt
        )
        ctx = ActionContext(state[:, 0:2], np.broadcast_to(c_next, (self.n, 2)), np.broadcast_to(v_climber, (self.n, 2)))
        return ACTION_TYPES["rotor"].encode(w, ctx, self.scales)

