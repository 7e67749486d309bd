"""Where the UAVs start an episode (the "Starting state" of `env.py`): hover points in the air
around the climber, pairwise at least `da + START_SLACK` apart and `safety.start_clearance` from
the rock; and the check, at construction, that a scenario's UAVs fit at all.

The sampler draws candidates at radii `dc + START_SLACK` .. the SHS radius around the climber
and keeps the first that are clear and spaced (`reset_kernels.spaced_clear_points`); few
candidates first, more and farther out on later attempts, for climbers deep in a chimney.
"""

from __future__ import annotations

import numpy as np

from climb_env.config.limits import START_SLACK
from climb_env.config.loading import ConfigError
from climb_env.config.schema import EnvConfig
from climb_env.geometry.wall import Wall
from climb_env.geometry.wall_bank import WallBank
from climb_env.sim import reset_kernels
from climb_env.sim.safety import start_clearance

#: Rounds of candidates drawn before the sampler gives up on a climber start.
ATTEMPTS = 8


def start_positions(config: EnvConfig, bank: WallBank, b: int, climber_xy: np.ndarray,
                    rng: np.random.Generator) -> np.ndarray | None:
    """(n_agents, 2) hover points around the climber at `climber_xy` on the wall in slot b of
    `bank`, or None when no placement was found."""
    g = config.geometry
    n = config.n_agents
    clearance = start_clearance(config)
    for attempt in range(ATTEMPTS):
        k = 8 * n * 2**attempt
        reach = 0.6 + 0.4 * attempt / (ATTEMPTS - 1)
        r = rng.uniform(g.dc + START_SLACK, max(g.dc + 2 * START_SLACK, reach * g.shs_radius), k)
        ang = rng.uniform(0.0, 2.0 * np.pi, k)
        cand = np.empty((k, 2))
        cand[:, 0] = climber_xy[0] + r * np.cos(ang)
        cand[:, 1] = climber_xy[1] + r * np.sin(ang)
        chosen = reset_kernels.spaced_clear_points(bank.arrays(), b, cand, n, g.da + START_SLACK, clearance,
                                                  config.sensors.ray_range)
        if len(chosen) == n:
            return chosen
    return None


def check_start_room(config: EnvConfig) -> None:
    """Refuse a scenario whose UAVs the sampler cannot place even around a climber on a straight
    wall (the open half-plane), naming the keys that decide it: such a scenario would otherwise
    fail at its first reset (`n_agents: 50` on the paper's numbers)."""
    half = config.geometry.shs_radius + 10.0
    straight = WallBank(1, 3)
    straight.set_wall(0, Wall(np.array([[-half, 0.0], [0.0, 0.0], [half, 0.0]])))
    if start_positions(config, straight, 0, np.zeros(2), np.random.default_rng(0)) is None:
        g = config.geometry
        raise ConfigError(
            f"n_agents={config.n_agents} UAVs do not fit at the start even around a climber on a straight "
            f"wall: geometry.da={g.da} (+{START_SLACK} m start spacing), geometry.dc={g.dc} and "
            f"geometry.shs_radius={g.shs_radius} leave too little room; lower n_agents or da, or raise shs_radius"
        )
