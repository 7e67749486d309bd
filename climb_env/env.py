"""The PettingZoo parallel environment: N camera quadrotors filming a climber.

### Description
A climber moves along the horizontal cross-section of a rugged rock face (a
wall polyline generated from the episode's seed, or loaded from a CSV file) at
height z_c. Each UAV flies the full quadrotor dynamics (RK4 at the physics
rate) under the paper's cascade controller at the level `action_type` chooses.
It must keep the climber in sight, keep `da` from the other UAVs and `dc` from
the climber, never touch the rock, and stay close and spread around the
climber. This class is the B = 1 view of the batched `ClimbCore`.

### Action space
`Box(-1, 1, (4,), float32)` per UAV; out-of-range values are clipped, NaN or
inf is an error naming the agent. Yaw is always an offset from the bearing to
the climber, `psi* = bearing + a[3] * max_yaw_offset` (a[3] = 0 looks at it).

| action_type | a[0]                | a[1]               | a[2]                   | a[3]       |
|-------------|---------------------|--------------------|------------------------|------------|
| waypoint    | x - x_c / range     | y - y_c / range    | z - z_c / alt. range   | yaw offset |
| velocity    | v_x / max_speed     | v_y / max_speed    | v_z / max_speed        | yaw offset |
| attitude    | thrust: m g (1 + thrust_range a) | roll / max_tilt | pitch / max_tilt | yaw offset |
| rotor       | rotor 1 speed: (a + 1) / 2 w_max | rotor 2     | rotor 3                | rotor 4    |

The waypoint is tracked with the climber's velocity as feed-forward.

### Observation space
A flat float32 `Box` per UAV, world frame, relative to the climber c; the
rows are `climb_env.sim.task.observation_slices(config)` (also `core.obs_slices`),
in order:

| slice                 | size     | what                                                     |
|-----------------------|----------|----------------------------------------------------------|
| relative position     | 3        | (p - c) / l, with c at height z_c                        |
| velocity              | 3        | v / max_speed                                            |
| roll, pitch           | 2        | rad                                                      |
| sin, cos yaw          | 2        |                                                          |
| body rates            | 3        | (p, q, r) / pi                                           |
| sin, cos look error   | 2        | bearing to the climber minus yaw (0 = camera on target)  |
| climber velocity      | 2        | / max_speed                                              |
| other UAVs            | 3 (N-1)  | their positions minus this one's, / l, in cyclic order   |
| UAV range readings    | uav_rays | distance to the rock along evenly spaced rays / range    |
| climber range readings| climber_rays | the same from the climber: the free space around it  |
| last action           | 4        |                                                          |
| SHS (option)          | 5        | alpha / 2 pi, (a0 - c) / l, (a_end - c) / l              |

`state()` gives the centralised critic's view: the climber's velocity, every
UAV's relative position, velocity, attitude, and the climber's range readings.

### Rewards
Per UAV, the weighted sum of named terms (weights under `reward:` in the
config; each unweighted term is in `infos[agent]["term_<name>"]`):
`line_of_sight` (1 when the segment camera-climber meets no wall),
`field_of_view` (1 when the climber is within the camera's horizontal FOV),
`separation` (minus the relative depth below da), `target_distance` (minus
the relative depth below dc), `wall_contact` (-1 on a contact),
`compactness` (minus (d - dc) / (l - dc), clipped to [0, 1]), `spread`
(the angular gap to the nearest neighbour around the climber over
pi / (n + 1), capped at 1), `smoothness` (minus squared roll/pitch rates and
squared action change), `filter_activity` (-1 when the safety filter changed
the UAV's command; weight 0 unless set).

### Starting state
`reset(seed=s)` draws everything from one generator seeded with s (no seed:
the environment's own stream continues, so one seed fixes a whole run), in
this order (`ClimbCore._reset_one`):
1. the wall: `wall_file` if set, else the wall generated from the seed
   `wall_seed_offset + k`, k uniform in `[0, wall_pool_size)` (the whole
   31-bit range when the pool size is 0);
2. the climber: with `random_start` (the default) its start arc length is
   uniform between m = min(`wall.end_margin`, a quarter of the wall's length)
   and the length minus m minus the episode's travel; otherwise
   `climber.start_s`. Its whole trajectory is computed then (the `random`
   speed profile from a seed the same generator draws), and with the safety
   filter on the climber's reserve r_c is read from it;
3. the UAVs (`sim.starts.start_positions`): candidates at a distance uniform
   in `[dc + 0.5, max(dc + 1, 0.6 l)]` from the climber, at a uniform angle,
   kept in draw order when they are at least `da + 0.5` from every UAV kept
   before and more than `2 (uav_radius + contact_margin) + 0.5` (1.5 m by
   default) from the rock; up to 8 attempts, each with twice the candidates
   and a reach growing to `l`. When no attempt places all N UAVs the climber's
   start is drawn again (up to 20 times), then the reset fails with
   `StartPlacementError` naming the wall seed and `da`.

Each UAV then hovers at rest at the climber's height z_c at its start point:
zero velocity, roll, pitch and body rates, yaw on the bearing to the climber's
point on the wall (a few mrad from its body centre, 0.05 m into the air), the
rotors at hover speed; the controller's position integrators, the last
action (observed) and the step count are zero. The reset infos carry the
measurements of that state and every `term_<name>` as 0 (no step yet).

### Episode end
A UAV is terminated when it touches the rock (closer than its radius plus the
contact margin, or crossing the wall between two steps), is lost (farther than
`lost_distance` from the climber or `altitude_band` off its height) or flips
(roll or pitch beyond 75 degrees, or a state that diverged within the step:
it keeps its last finite state); it is terminated as well when it touches
another UAV (centres closer than two airframe radii, `safety.uav_radius`)
or the climber (closer than `safety.uav_radius + safety.climber_radius`).
The episode ends for every UAV when one is terminated (the others are
truncated) or at the time limit (all truncated). `infos[agent]["end_cause"]`
says why, as an index into `climb_env.sim.task.END_CAUSES` (0 "none" while
flying, "rock_contact", "uav_contact", "climber_contact", "flipped", "lost",
"time_limit", "mate_ended"): a number, as TorchRL needs (`END_CAUSES[i]` is
the name). `step` after the end raises.

### Infos
Flat and numeric, with the same keys from `reset` and `step` (so TorchRL's
`PettingZooWrapper` builds its spec at reset and finds them in rollouts):
`term_<name>` for each reward term (0 at reset: no step yet), the
measurements `occluded`, `in_fov` (bool), `distance_to_climber`,
`nearest_uav`, `wall_clearance` (m), and `end_cause` (an int, above).

### Arguments
`climb_env.parallel_env(config=None, render_mode=None, **overrides)`:
`config` a YAML path, a mapping or an `EnvConfig`; overrides as in
`climb_env.config.schema.load_config`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from climb_env.flight import dynamics
from climb_env.config.limits import check_seed
from climb_env.config.schema import EnvConfig, load_config
from climb_env.sim.core import ACTION_DIM, ClimbCore
from climb_env.sim.known_map import KnownMap
from climb_env.geometry.queries import segment_blocked
from climb_env.sim.task import E_NONE, REWARD_TERMS
from climb_env.geometry.wall import Wall

#: Half-width of the strip of wall drawn around the climber, m.
RENDER_HALF_SPAN = 40.0
#: The StepQuantities fields reported in every agent's infos, besides the reward terms.
MEASUREMENT_KEYS = ("occluded", "in_fov", "distance_to_climber", "nearest_uav", "wall_clearance")


def validate_actions(actions: np.ndarray, names: list[str]) -> None:
    """Raise ValueError naming the first agent whose action is not finite."""
    if np.isfinite(actions).all():
        return
    finite = np.isfinite(actions).all(axis=-1)
    if not finite.all():
        bad = int(np.argmax(~finite))
        raise ValueError(f"action of {names[bad]} is not finite: {actions[bad].tolist()}")


class ClimbParallelEnv(ParallelEnv):
    """PettingZoo ParallelEnv over a one-environment `ClimbCore` (see the module docstring)."""

    metadata = {
        "name": "climb_formation_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 25,
        "is_parallelizable": True,
    }

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None) -> None:
        self.config = config if config is not None else EnvConfig()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.core = ClimbCore(self.config, num_envs=1)
        self.possible_agents = [f"uav_{i}" for i in range(self.config.n_agents)]
        self.agents: list[str] = []
        # One space object per agent: seeding one agent's sampler must not reseed another's.
        self.observation_spaces = {
            a: spaces.Box(-np.inf, np.inf, (self.core.obs_dim,), np.float32) for a in self.possible_agents
        }
        self.action_spaces = {a: spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32) for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, (self.core.state_dim,), np.float32)
        self._renderer = None

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[self._known(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self.observation_spaces:
            raise KeyError(f"unknown agent {agent!r} (agents: {', '.join(self.possible_agents)})")
        return agent

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode: `seed` an integer >= 0 (`limits.check_seed`; None continues the env's own stream)."""
        if seed is not None:
            seed = check_seed(seed, "reset(seed=...)")
        self.core.reset(np.array([0]), [seed])
        self.agents = list(self.possible_agents)
        obs = self.core.observe()[0]
        n = len(self.agents)
        no_step = {name: np.zeros((1, n)) for name in REWARD_TERMS}
        measured = self.core.measure_now(np.zeros(1, np.intp))
        return self._per_agent(obs), self._infos(no_step, {k: getattr(measured, k) for k in MEASUREMENT_KEYS},
                                                 np.full((1, n), E_NONE))

    def step(self, actions: dict[str, np.ndarray]):
        if not isinstance(actions, Mapping):
            raise TypeError(f"step() takes a dict {{agent: action}}, got {type(actions).__name__}")
        if self.core.walls[0] is None:
            raise RuntimeError("step() before reset(): call reset() first")
        if not self.agents:
            raise RuntimeError("step() called after the episode ended: call reset() first")
        unknown = [name for name in actions if name not in self.observation_spaces]
        if unknown:
            raise ValueError(f"action for unknown agent {unknown[0]!r} (agents: {', '.join(self.possible_agents)})")
        try:
            rows = [actions[name] for name in self.possible_agents]
        except KeyError:
            missing = [a for a in self.agents if a not in actions]
            raise ValueError(f"no action for {missing[0]}") from None
        try:
            stacked = np.array(rows, dtype=np.float64)
            well_shaped = stacked.shape == (len(rows), ACTION_DIM)
        except (ValueError, TypeError):  # ragged rows: the loop below names the bad one
            well_shaped = False
        if not well_shaped:
            for name, act in zip(self.possible_agents, rows):
                if np.shape(act) != (ACTION_DIM,):
                    raise ValueError(f"action of {name} must have shape ({ACTION_DIM},), got {np.shape(act)}")
            stacked = np.array(rows, dtype=np.float64)  # well-shaped but not numeric: numpy's ValueError
        validate_actions(stacked, self.possible_agents)
        result = self.core.advance(stacked[None])  # checked above, naming the agent
        names = self.agents
        obs = dict(zip(names, result.observations[0]))
        # Plain Python values, converted once per array (tolist) rather than per element.
        rewards = dict(zip(names, result.rewards[0].tolist()))
        terminations = dict(zip(names, result.terminated[0].tolist()))
        truncations = dict(zip(names, result.truncated[0].tolist()))
        measured = {key: getattr(result.quantities, key) for key in MEASUREMENT_KEYS}
        infos = self._infos(result.terms, measured, result.end_cause)
        if self.core.needs_reset[0]:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _infos(self, terms: dict[str, np.ndarray], measured: dict[str, np.ndarray], end_cause: np.ndarray
               ) -> dict[str, dict[str, Any]]:
        """The flat per-agent infos (see "Infos" above) of env 0's terms, measurements and end causes."""
        columns = {f"term_{k}": terms[k][0].tolist() for k in REWARD_TERMS}
        for key in MEASUREMENT_KEYS:
            columns[key] = measured[key][0].tolist()
        columns["end_cause"] = end_cause[0].tolist()
        return {a: {key: values[i] for key, values in columns.items()} for i, a in enumerate(self.possible_agents)}

    def state(self) -> np.ndarray:
        if self.core.walls[0] is None:
            raise RuntimeError("state() before reset(): there is no episode yet")
        return self.core.global_state()[0]

    def known_map(self) -> KnownMap:
        """The wall and the climber's state now: the known map a scripted planner may use."""
        return self.core.known_map(0)

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """A top view: rock, wall, climber, SHS, UAVs with their camera wedges and sight lines.

        `mode` (as RLlib's wrapper passes it) defaults to the env's `render_mode`;
        None renders nothing.
        """
        mode = self.render_mode if mode is None else mode
        if mode is None:
            return None
        if mode not in self.metadata["render_modes"]:
            raise ValueError(f"render mode must be one of {self.metadata['render_modes']}, got {mode!r}")
        from climb_env.render import HumanViewer, TopViewRenderer

        wanted = HumanViewer if mode == "human" else TopViewRenderer
        if not isinstance(self._renderer, wanted):
            self.close()
            self._renderer = wanted()
        frame = self.top_view_frame()
        if mode == "human":
            self._renderer.show(frame)
            return None
        return self._renderer.render(frame)

    def top_view_frame(self, set_points: np.ndarray | None = None):
        """The current scene as a `climb_env.render.TopViewFrame` (also for videos and figures)."""
        from climb_env.render import TopViewFrame

        core = self.core
        if core.walls[0] is None:
            raise RuntimeError("render() before reset(): there is nothing to draw")
        wall = core.walls[0]
        c, _ = core.climber_now()
        c = c[0]
        s_c = wall.locate(c).s
        keep = np.abs(wall.cumulative_length - s_c) <= RENDER_HALF_SPAN * 2
        strip = wall.points[keep]
        try:
            rock = Wall(strip, check_simple=False).rock_polygon(depth=RENDER_HALF_SPAN)
        except ValueError:
            rock = None
        shs = core.shs(0)
        xy = core.state[:, dynamics.POS][:, :2]
        eye = np.repeat(core.climber_eye(), self.config.n_agents, axis=0)
        occluded = segment_blocked(core.bank, np.zeros(len(xy), dtype=np.intp), eye, xy)
        t = core.step_count[0] * self.config.control_dt
        return TopViewFrame(
            wall=strip,
            climber=c,
            uav_positions=xy,
            uav_yaws=core.state[:, dynamics.EULER][:, 2],
            occluded=occluded,
            camera_half_fov=np.deg2rad(self.config.camera.fov_deg) / 2,
            sector_radius=0.0 if shs.empty else shs.radius,
            sector_a0=shs.a0 - shs.climber,
            sector_alpha=shs.alpha,
            rock=rock,
            set_points=set_points,
            title=f"t = {t:5.1f} s   SHS alpha = {np.degrees(shs.alpha):5.1f} deg",
        )

    def close(self) -> None:
        # Only the human viewer owns a window; the rgb_array renderer's figure is garbage-collected.
        if self._renderer is not None and hasattr(self._renderer, "close"):
            self._renderer.close()
        self._renderer = None

    def _per_agent(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        return {a: rows[i] for i, a in enumerate(self.possible_agents) if a in self.agents}


def parallel_env(config: Any = None, render_mode: str | None = None, **overrides: Any) -> ClimbParallelEnv:
    """The climb-formation ParallelEnv from a YAML path, a mapping or an `EnvConfig`, with overrides."""
    return ClimbParallelEnv(load_config(config, **overrides), render_mode=render_mode)
