"""The safety filter's UAV-UAV rows in 3-D (climb_env/sim/safety_kernels.py `_pair_bound`): two UAVs
stacked one above the other keep their horizontal commands, their vertical approach is held to the
braking curve of half their 3-D gap, and driven at each other through every axis they never touch."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from climb_env.config.schema import load_config
from climb_env.flight import dynamics
from climb_env.geometry.queries import signed_distance
from climb_env.sim import safety
from climb_env.sim.core import ClimbCore
from climb_env.sim.safety_kernels import S_BRAKE, S_LATENCY, S_PAIR, S_SPEED
from climb_env.sim.safety_polygon import OCTAGON_STRETCH

from safety_helpers import commands_at, filter_now, fresh_step

RUGGED = Path(__file__).resolve().parents[2] / "configs" / "rugged.yaml"
STEPS = 75  #: 3 s: long enough for a 4 m/s climb to cross a 6 m gap twice


@pytest.fixture(scope="module", params=["waypoint", "velocity"])
def core(request) -> ClimbCore:
    return ClimbCore(load_config(RUGGED, action_type=request.param, wall_pool_size=4), num_envs=1)


def expected_bound(S: np.ndarray, dist: float, dz: float) -> float:
    """The approach-speed bound, written out from safety.py's docstring (not the kernel's code)."""
    d3 = math.hypot(dist, dz)
    h = 0.5 * (d3 - S[S_PAIR])
    beta = math.sqrt(2.0 * S[S_BRAKE] * max(h, 0.0)) - S[S_BRAKE] * S[S_LATENCY]
    return beta * d3 / (dist + abs(dz))


def stack(core: ClimbCore, seed: int, offset: np.ndarray) -> bool:
    """Reset, then put UAV 1 at UAV 0 + offset (3-D), both at rest: False unless both are more than
    3 m from the rock (a start the filter could not hold at rest is not the pair rows' test)."""
    core.reset(np.array([0]), [seed])
    core.state[1, dynamics.POS] = core.state[0, dynamics.POS] + offset
    core.state[:2, dynamics.VEL] = 0.0
    clearance = signed_distance(core.bank, np.zeros(2, dtype=np.intp), core.state[:2, :2], 100.0)
    return bool((clearance > 3.0).all())


def vertical_u(core: ClimbCore, command: np.ndarray) -> np.ndarray:
    """(N,) the vertical u of the commands, as the filter reads them (integral state 0 after reset)."""
    if core.config.action_type == "velocity":
        return command[:, 2]
    g = core.config.control
    return command[:, 5] + g.z_k1 / g.z_k2 * (command[:, 2] - core.state[:, 2])


def horizontal_u(core: ClimbCore, command: np.ndarray) -> np.ndarray:
    if core.config.action_type == "velocity":
        return command[:, :2]
    g = core.config.control
    return command[:, 3:5] + g.xy_k1 / g.xy_k2 * (command[:, :2] - core.state[:, :2])


def climb_actions(core: ClimbCore, up: int, down: int) -> np.ndarray:
    """Actions (1, N, 4): UAV `up` climbs, `down` descends, each at full scale towards the other's
    horizontal position; the others hold where they are."""
    N = core.n_agents
    pos = core.state[:, dynamics.POS]
    c, _ = core.climber_now()
    actions = np.zeros((1, N, 4))
    if core.config.action_type == "waypoint":
        actions[0, :, :2] = (pos[:, :2] - c[0]) / core.config.action.waypoint_range
        actions[0, up, :2] = (pos[down, :2] - c[0]) / core.config.action.waypoint_range
        actions[0, down, :2] = (pos[up, :2] - c[0]) / core.config.action.waypoint_range
        actions[0, :, 2] = (pos[:, 2] - core.config.geometry.climber_height) / core.config.action.altitude_range
    else:
        heading = pos[down, :2] - pos[up, :2]
        heading = heading / max(np.abs(heading).max(), 1e-9)
        actions[0, up, :2], actions[0, down, :2] = heading, -heading
    actions[0, up, 2], actions[0, down, 2] = 1.0, -1.0
    return np.clip(actions, -1.0, 1.0)


def test_stacked_pair_keeps_its_horizontal_command_and_climbs_on_the_braking_curve(core: ClimbCore) -> None:
    """UAV 1 four metres straight above UAV 0: holding station is safe (unchanged, bit for bit), which
    rows on the horizontal gap alone would refuse; UAV 0's climb at it is cut to exactly the bound of
    the 4 m gap, UAV 1's descent to no faster than it, their horizontal commands untouched."""
    for seed in range(20):
        if stack(core, seed, np.array([0.0, 0.0, 4.0])):
            break
    N = core.n_agents
    hold = np.zeros((1, N, 4))
    c, _ = core.climber_now()
    pos = core.state[:, dynamics.POS]
    if core.config.action_type == "waypoint":
        hold[0, :, :2] = (pos[:, :2] - c[0]) / core.config.action.waypoint_range
        hold[0, :, 2] = (pos[:, 2] - core.config.geometry.climber_height) / core.config.action.altitude_range
    command = commands_at(core, np.clip(hold, -1.0, 1.0))
    before = command.copy()
    active, _ = filter_now(core, command)
    assert not active[0, :2].any()
    assert np.array_equal(command[:2].view(np.uint64), before[:2].view(np.uint64))

    command = commands_at(core, climb_actions(core, 0, 1))
    u_xy, u_z = horizontal_u(core, command), vertical_u(core, command)
    S = core.run.filter
    bound = expected_bound(S, 0.0, 4.0)
    assert 0.0 < bound < u_z[0] and -u_z[1] > bound  # the climb asks for more than the curve allows
    filter_now(core, command)
    after = vertical_u(core, command)
    assert after[0] == pytest.approx(bound, rel=1e-9)
    # UAV 1, moved beside UAV 0's neighbours, may also meet the vertical budget of a binding row (a_z / k).
    assert -bound - 1e-9 <= after[1] < 0.0
    np.testing.assert_allclose(horizontal_u(core, command)[:2], u_xy[:2], rtol=1e-9, atol=1e-12)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), gap=st.floats(1.0, 6.0), shift=st.floats(0.0, 1.5),
       heading=st.floats(0.0, 2.0 * np.pi))
def test_a_pair_driven_at_each_other_through_every_axis_never_touches(core: ClimbCore, seed: int, gap: float,
                                                                     shift: float, heading: float) -> None:
    """UAV 1 `gap` m above UAV 0 and `shift` m aside; UAV 0 climbs at full scale and flies at UAV 1's
    position, UAV 1 dives at UAV 0's: the centres stay more than two airframe radii apart in 3-D."""
    offset = np.array([shift * math.cos(heading), shift * math.sin(heading), gap])
    assume(stack(core, seed, offset))
    radius = core.config.safety.uav_radius
    for _ in range(STEPS):
        core.step(climb_actions(core, 0, 1))
        assert np.isfinite(core.state).all()
        pos = core.state[:, dynamics.POS]
        d3 = float(np.linalg.norm(pos[0] - pos[1]))
        assert d3 >= 2.0 * radius, f"UAV contact: {d3:.3f} m (gap {gap:.2f}, shift {shift:.2f}, seed {seed})"
        if core.needs_reset[0]:
            break


def test_the_pair_rows_reduce_to_the_horizontal_rows_at_one_altitude(core: ClimbCore) -> None:
    """Two UAVs at one altitude, 2.5 m apart: the filter's row towards the other is beta(half the
    horizontal gap beyond the contact distance) exactly, the row the filter had before it went 3-D."""
    for seed in range(20):
        if stack(core, seed, np.array([2.5, 0.0, 0.0])):
            break
    S = core.run.filter
    command = commands_at(core, np.zeros((1, core.n_agents, 4)))
    G, H, _, _ = safety.constraint_rows(core.run, core.wall_record(), core.coarse_walls(), core.episode,
                                        fresh_step(core), command, 0, 0)
    towards = np.flatnonzero(np.isclose(G @ np.array([1.0, 0.0]), 1.0, rtol=0.0, atol=1e-12))
    beta = math.sqrt(2.0 * S[S_BRAKE] * 0.5 * (2.5 - S[S_PAIR])) - S[S_BRAKE] * S[S_LATENCY]
    assert beta < S[S_SPEED] * OCTAGON_STRETCH
    assert np.isclose(H[towards], beta, rtol=1e-12).sum() == 1
