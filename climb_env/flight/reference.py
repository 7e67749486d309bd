"""Test oracle: the numpy spelling of the flight kernel (`cascade.simulate`), tests/flight/test_control.py
compares the two and benchmarks/dynamics.py times them. Nothing outside the tests calls it."""

from __future__ import annotations

import numpy as np

from climb_env.flight.cascade import CascadeGains, rotor_commands
from climb_env.flight.dynamics import QuadrotorParams, rk4_step


def simulate(
    state: np.ndarray, integral: np.ndarray, command: np.ndarray, level: int,
    params: QuadrotorParams, gains: CascadeGains, dt: float, n_substeps: int,
) -> None:
    """`cascade.simulate` in numpy (`rotor_commands` + `rk4_step` per substep), in place."""
    for _ in range(n_substeps):
        cmd = rotor_commands(state, integral, command, level, params, gains, dt)
        state[:] = rk4_step(state, cmd, params, dt)
