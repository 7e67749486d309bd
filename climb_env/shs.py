"""The safe hovering space (SHS) around the climber, eqs. 1-4 (SPEC §3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SHS:
    """The sector of free air around the climber, and its radius (eq. 1).

    Angles inside the sector are measured clockwise from `a0 - climber`
    towards `a_end - climber`, through the air (SPEC §1).
    """

    climber: np.ndarray  #: (2,) the climber's position c
    radius: float  #: l, the SHS's outer radius
    alpha: float  #: alpha_{n+1}, the sector's angle in [0, 2 pi); 0 when empty
    a0: np.ndarray  #: (2,) the sector's edge on the V^r side, |a0 - c| = radius (eq. 2)
    a_end: np.ndarray  #: (2,) a_{n+1}, the edge on the V^l side, |a_end - c| = radius
    v_r: np.ndarray  #: (2,) the visible V^r point of largest sight angle (eq. 3)
    v_l: np.ndarray  #: (2,) the visible V^l point of largest sight angle
    empty: bool  #: True when there is no free sector (alpha <= 0)
