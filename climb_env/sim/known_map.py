"""What the paper assumes a UAV crew knows (the cartography and the climber's position), for the
scripted planners: `ClimbCore.known_map(b)` for one environment, `ClimbCore.known_maps()` for all."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from climb_env.geometry.wall import Wall


@dataclass(frozen=True)
class KnownMap:
    """What the paper assumes a UAV crew knows: the cartography and the climber's position.

    A read-only snapshot (the `Wall` is immutable; the arrays are copies).
    """

    wall: Wall  #: the current episode's wall
    climber: np.ndarray  #: (2,) the climber's position c on the wall
    climber_velocity: np.ndarray  #: (2,) its velocity, m/s
    climber_height: float  #: z_c, m
    time: float  #: seconds since the episode started


@dataclass(frozen=True)
class KnownMaps:
    """`KnownMap` of B environments at once, for batched planners (copies, as `KnownMap`)."""

    walls: tuple[Wall, ...]  #: each environment's wall
    climber: np.ndarray  #: (B, 2) the climbers' positions
    climber_velocity: np.ndarray  #: (B, 2) m/s
    climber_height: float  #: z_c, m
    time: np.ndarray  #: (B,) seconds since each episode started

    def __getitem__(self, b: int) -> KnownMap:
        """Environment b's `KnownMap`."""
        return KnownMap(self.walls[b], self.climber[b].copy(), self.climber_velocity[b].copy(), self.climber_height,
                        float(self.time[b]))
