"""The safety filter (climb_env/sim/safety.py): no contact (rock, UAV, climber) whatever the policy
asks, on random rugged walls; the climber row follows a moving climber; a safe command passes bit
for bit; an unsafe one moves to the projection scipy finds; casting only the rays that can bind
changes nothing; no NaN; an unmeetable safety configuration fails at construction naming its keys."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import LinearConstraint, minimize, nnls

from climb_env.config.presets import load_quadrotor_params
from climb_env.config.schema import load_config
from climb_env.flight import dynamics
from climb_env.geometry.queries import signed_distance
from climb_env.sim import safety, safety_kernels
from climb_env.sim.core import ClimbCore

from safety_helpers import commands_at, filter_now, fresh_step

RUGGED = Path(__file__).resolve().parents[2] / "configs" / "rugged.yaml"
B = 4
STEPS = 60  #: 2.4 s: long enough to cross 10 m at full speed
CLIMBER_STEPS = 250  #: 10 s: a whole stop-and-go cycle of rugged.yaml's climber (6 s moving, 2 s stopped)


@pytest.fixture(scope="module", params=["waypoint", "velocity"])
def core(request) -> ClimbCore:
    return ClimbCore(load_config(RUGGED, action_type=request.param), num_envs=B)


def nearest_rock(points: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distances (K,), nearest points (K, 2)) from xy (K, 2) to the polyline, brute force over segments."""
    a, b = points[:-1], points[1:]
    ab = b - a
    t = np.einsum("ksd,sd->ks", xy[:, None, :] - a[None], ab) / np.einsum("sd,sd->s", ab, ab)
    q = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    d = np.linalg.norm(xy[:, None, :] - q, axis=2)
    j = d.argmin(axis=1)
    return d[np.arange(len(xy)), j], q[np.arange(len(xy)), j]


def reset(core: ClimbCore, envs: np.ndarray, seed: int) -> None:
    """Reset `envs` from seeds seed, seed + 1, ..., skipping a seed whose rugged wall the generator
    cannot build (its features do not fit the wall's length: ValueError)."""
    for b in envs:
        while True:
            try:
                core.reset(np.array([b]), [seed])
                break
            except ValueError:
                pass
            finally:
                seed += 1


def adversarial_actions(core: ClimbCore, mode: str, rng: np.random.Generator) -> np.ndarray:
    """Actions (B, N, 4): full speed at the nearest rock, UAVs 0 and 1 at each other, every UAV at the
    climber, or random."""
    cfg = core.config
    N = core.n_agents
    pos = core.state[:, dynamics.POS].reshape(B, N, 3)
    if mode == "random":
        return rng.uniform(-1.0, 1.0, (B, N, 4))
    target = pos[..., :2].copy()
    if mode == "rock":
        for b in range(B):
            _, q = nearest_rock(core.walls[b].points, pos[b, :, :2])
            # Aim 3 m past the surface, into the rock.
            away = q - pos[b, :, :2]
            target[b] = q + 3.0 * away / np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-9)
    elif mode == "climber":  # every UAV aims 3 m past the climber, through it
        c, _ = core.climber_now()
        towards = c[:, None, :] - pos[..., :2]
        target = c[:, None, :] + 3.0 * towards / np.maximum(np.linalg.norm(towards, axis=2, keepdims=True), 1e-9)
    else:  # "pair": UAVs 0 and 1 aim 3 m past each other
        gap = pos[:, 1, :2] - pos[:, 0, :2]
        unit = gap / np.linalg.norm(gap, axis=1, keepdims=True)
        target[:, 0] = pos[:, 1, :2] + 3.0 * unit
        target[:, 1] = pos[:, 0, :2] - 3.0 * unit
    actions = np.zeros((B, N, 4))
    if cfg.action_type == "velocity":
        heading = target - pos[..., :2]
        actions[..., :2] = heading / np.maximum(np.abs(heading).max(axis=2, keepdims=True), 1e-9)
    else:
        c, _ = core.climber_now()
        actions[..., :2] = np.clip((target - c[:, None, :]) / cfg.action.waypoint_range, -1.0, 1.0)
    return actions


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), mode=st.sampled_from(["rock", "pair", "random"]))
def test_no_contact_whatever_the_policy_asks(core: ClimbCore, seed: int, mode: str) -> None:
    """On random rugged walls from random starts, adversarial actions make no contact: the clearance
    (brute force over the wall's segments) stays above radius + margin, no UAV crosses the wall, no
    two centres come within two radii, none touches the climber, the state stays finite."""
    cfg = core.config
    N = core.n_agents
    touch = cfg.safety.uav_radius + cfg.safety.contact_margin
    reset(core, np.arange(B), seed)
    rng = np.random.default_rng(seed)
    for _ in range(STEPS):
        res = core.step(adversarial_actions(core, mode, rng))
        assert np.isfinite(core.state).all()
        pos = core.state[:, dynamics.POS].reshape(B, N, 3)
        for b in range(B):
            d, _ = nearest_rock(core.walls[b].points, pos[b, :, :2])
            assert (d >= touch).all(), f"rock contact, env {b}: clearance {d.min():.3f} m ({mode}, seed {seed})"
        assert not res.quantities.contact.any(), f"contact (or the wall crossed), {mode}, seed {seed}"
        assert not res.quantities.climber_contact.any(), f"climber contact, {mode}, seed {seed}"
        pair = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=3) + np.eye(N) * 1e9
        assert (pair >= 2 * cfg.safety.uav_radius).all(), f"UAV contact {pair.min():.3f} m ({mode}, seed {seed})"
        if core.needs_reset.any():  # lost or flipped (not a contact, asserted above): start again
            ended = np.flatnonzero(core.needs_reset)
            reset(core, ended, seed + 1000)


def climber_gap(core: ClimbCore) -> np.ndarray:
    """(B, N) 3-D distances from the UAVs to the climber's body centre (at z_c), by numpy."""
    eye = np.column_stack([core.climber_eye(), np.full(B, core.config.geometry.climber_height)])
    pos = core.state[:, dynamics.POS].reshape(B, core.n_agents, 3)
    return np.linalg.norm(pos - eye[:, None, :], axis=2)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1))
def test_no_contact_when_every_uav_is_driven_at_the_climber(core: ClimbCore, seed: int) -> None:
    """On random rugged walls, the stop-and-go climber, every UAV commanded at full speed through the
    climber for a whole stop-and-go cycle: no UAV comes within uav_radius + climber_radius of its body
    centre (numpy distances), and no rock or UAV contact either."""
    cfg = core.config
    touch = cfg.safety.uav_radius + cfg.safety.climber_radius
    reset(core, np.arange(B), seed)
    rng = np.random.default_rng(seed)
    for _ in range(CLIMBER_STEPS):
        res = core.step(adversarial_actions(core, "climber", rng))
        assert np.isfinite(core.state).all()
        gap = climber_gap(core)
        assert (gap >= touch).all(), f"climber contact: {gap.min():.3f} m (seed {seed})"
        q = res.quantities
        assert not (q.climber_contact | q.contact | q.uav_contact).any(), f"contact, seed {seed}"
        if core.needs_reset.any():  # lost or flipped (not a contact, asserted above): start again
            reset(core, np.flatnonzero(core.needs_reset), seed + 1000)


def open_air_origin(core: ClimbCore, b: int, extent: float) -> np.ndarray:
    """A point whose square of half-side `extent` around it is all air, > 20 m from the rock of env b."""
    pts = core.walls[b].points
    for y in (pts[:, 1].max() + extent + 25.0, pts[:, 1].min() - extent - 25.0):
        origin = np.array([pts[:, 0].mean(), y])
        grid = origin + np.stack(np.meshgrid(*[np.linspace(-extent, extent, 9)] * 2), axis=-1).reshape(-1, 2)
        if (signed_distance(core.bank, np.full(len(grid), b), grid, 100.0) > 20.0).all():
            return origin
    raise AssertionError("no open air beside the wall")


def test_the_climber_row_follows_a_moving_climber(core: ClimbCore) -> None:
    """A climber walking at 3 m/s in open air straight at a UAV whose command holds it in place: the
    UAV backs away and is never touched. A row without v_c, w . u <= beta(d - h), cannot ask for a
    retreat faster than a_b L (beta >= -a_b L), slower than the climber: so the test fails without it."""
    cfg = core.config
    N = core.n_agents
    speed = 3.0
    assert speed > cfg.safety.brake_accel * safety.latency(cfg, core.params) + 1.0
    reset(core, np.arange(B), 11)
    seconds = 5.0
    steps = int(seconds / cfg.control_dt)
    start = 6.0  #: m ahead of the climber
    for b in range(B):
        origin = open_air_origin(core, b, speed * seconds + 30.0)
        walk = origin + np.outer(core.times, [speed, 0.0])
        core.climber_xy[b] = walk
        core.climber_velocity[b] = [speed, 0.0]
        core.climber_reserve[b] = safety.climber_reserve(walk, cfg, core.params)
        xy = origin + np.array([[start, 0.0]] + [[-20.0, 8.0 * k] for k in range(N - 1)])
        rows = slice(b * N, (b + 1) * N)
        z = np.full((N, 1), cfg.geometry.climber_height)
        core.state[rows] = dynamics.hover_state(np.hstack([xy, z]), np.full(N, np.pi), core.params)
        core.integral[rows] = 0.0
    assert (core.climber_reserve < 1e-9).all()  # a constant velocity: no reserve, the row alone keeps it off
    held = core.state[:, :2].reshape(B, N, 2).copy()
    touch = cfg.safety.uav_radius + cfg.safety.climber_radius
    for _ in range(steps):
        actions = np.zeros((B, N, 4))
        if cfg.action_type == "waypoint":  # the waypoint stays at the start (with the climber's feed-forward)
            c, _ = core.climber_now()
            actions[..., :2] = (held - c[:, None, :]) / cfg.action.waypoint_range
        res = core.step(actions)
        assert not res.quantities.climber_contact.any()
        assert (climber_gap(core) >= touch).all(), f"climber contact: {climber_gap(core).min():.3f} m"
    retreat = core.state[::N, 0] - held[:, 0, 0]
    assert (retreat > speed * seconds - start).all()  # it moved off faster than a_b L on average


def test_lazy_rays_equal_casting_every_ray(core: ClimbCore) -> None:
    """Casting only the rays that can matter, as far as a hit can matter, and the velocity ray and
    the look-ahead search only where their rows can matter, gives the commands of running all of
    them to the full range (within the projection's rounding), the same changed and braking flags."""
    for seed in (5, 6):
        near_rock_state(core, seed)
        N = core.n_agents
        rng = np.random.default_rng(seed)
        for _ in range(20):
            command = commands_at(core, rng.uniform(-1.0, 1.0, (B, N, 4)))
            every = core.run.filter.copy()
            every[safety.S_ALL_RAYS] = 1.0
            lazy, eager = command.copy(), command.copy()
            active, braking = filter_now(core, lazy)
            active_all, braking_all = filter_now(core, eager, constants=every)
            np.testing.assert_array_equal(active, active_all)
            np.testing.assert_array_equal(braking, braking_all)
            np.testing.assert_allclose(lazy, eager, rtol=0, atol=1e-9)


def test_far_from_rock_bound_is_a_lower_bound(core: ClimbCore) -> None:
    """The grid bound that skips the nearest-rock query (`_rock_beyond`) never says "beyond" for a
    point within the engagement range of the rock (brute force over the segments), and does say it
    for some points (near and far from the wall's box)."""
    reset(core, np.arange(B), 21)
    reach = core.run.filter[safety.S_RANGE]
    _, _, origin, cells, shape, _, _, skip, _, _, _, nk_, slot_row = core.bank.arrays()
    rng = np.random.default_rng(0)
    said = 0
    for b in range(B):
        wall = core.walls[b].points
        lo, hi = wall.min(axis=0) - 40.0, wall.max(axis=0) + 40.0
        xy = rng.uniform(lo, hi, (2000, 2))
        d, _ = nearest_rock(wall, xy)
        s = slot_row[b]
        beyond = np.array([safety_kernels._rock_beyond(origin, s, cells[s], shape[s, 0], shape[s, 1], skip, s * nk_,
                                                       x, y, reach) for x, y in xy])
        assert (d[beyond] >= reach).all()
        said += beyond.sum()
    assert said > 0


@pytest.mark.parametrize("steps, turn, expected", [
    ("stop", None, 1.0),  # walking at 1 m/s, then stopped: a change of 1 m/s
    ("walk", None, 0.0),  # a constant velocity: no change to absorb
    ("walk", np.pi / 2, np.sqrt(2.0)),  # a right-angle turn at 1 m/s: |(1, 0) - (0, 1)|
])
def test_climber_reserve_known_answers(steps: str, turn: float | None, expected: float) -> None:
    cfg = load_config(RUGGED)
    params = load_quadrotor_params(cfg.quadrotor)
    dt = cfg.control_dt
    velocity = np.tile([1.0, 0.0], (400, 1))
    if steps == "stop":
        velocity[200:] = 0.0
    if turn is not None:
        velocity[200:] = [np.cos(turn), np.sin(turn)]
    positions = np.vstack([[0.0, 0.0], np.cumsum(velocity * dt, axis=0)])
    assert safety.climber_reserve(positions, cfg, params) == pytest.approx(expected, abs=1e-9)


def test_climber_start_condition_names_the_keys() -> None:
    """A climber too fast for the start distance dc + 0.5 fails at construction naming climber.speed."""
    with pytest.raises(ValueError, match=r"climber\.speed"):
        ClimbCore(load_config(RUGGED, climber={"speed": 2.0}), num_envs=1)
    with pytest.raises(ValueError, match=r"geometry\.dc"):
        ClimbCore(load_config(RUGGED, geometry={"dc": 2.5}), num_envs=1)
    ClimbCore(load_config(RUGGED, climber={"speed": 2.0}, safety={"filter": False}), num_envs=1)


def desired_velocity(core: ClimbCore, command: np.ndarray) -> np.ndarray:
    """(B*N, 2) the horizontal u of the commands (A = k (u - v)), as the filter reads them."""
    if core.config.action_type == "velocity":
        return command[:, :2]
    g = core.config.control
    return command[:, 3:5] + g.xy_k1 / g.xy_k2 * (command[:, :2] - core.state[:, :2])


def test_zero_command_at_the_start_passes_bit_for_bit(core: ClimbCore) -> None:
    """At the starts (at rest, clear of the rock), hovering in place is safe: unchanged, not flagged."""
    reset(core, np.arange(B), 7)
    N = core.n_agents
    actions = np.zeros((B, N, 4))
    if core.config.action_type == "waypoint":
        c, _ = core.climber_now()
        pos = core.state[:, :2].reshape(B, N, 2)
        actions[..., :2] = (pos - c[:, None, :]) / core.config.action.waypoint_range
        actions[..., 2] = 0.0
    command = commands_at(core, actions)
    before = command.copy()
    active, braking = filter_now(core, command)
    assert not active.any() and not braking.any()
    assert np.array_equal(command.view(np.uint64), before.view(np.uint64))


def near_rock_state(core: ClimbCore, seed: int) -> None:
    """Drive the UAVs at the rock for a while: states where the filter binds."""
    reset(core, np.arange(B), seed)
    rng = np.random.default_rng(seed)
    for _ in range(25):
        core.step(adversarial_actions(core, "rock", rng))
        if core.needs_reset.any():
            ended = np.flatnonzero(core.needs_reset)
            reset(core, ended, seed + 500)


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1))
def test_commands_pass_unchanged_or_move_to_the_projection(core: ClimbCore, seed: int) -> None:
    """For random commands near the rock: a command meeting every row of the filter passes bit for
    bit; one that does not moves to the nearest point of {G u <= h}, which scipy's SLSQP finds too."""
    near_rock_state(core, seed)
    N = core.n_agents
    rng = np.random.default_rng(seed + 1)
    command = commands_at(core, rng.uniform(-1.0, 1.0, (B, N, 4)))
    before = command.copy()
    u0_all = desired_velocity(core, before)
    active, braking = filter_now(core, command)
    u_all = desired_velocity(core, command)
    moved = 0
    for b in range(B):
        for i in range(N):
            k = b * N + i
            G, h, u0, inside = safety.constraint_rows(core.run, core.wall_record(), core.coarse_walls(),
                                                      core.episode, fresh_step(core), before, b, i)
            np.testing.assert_allclose(u0, u0_all[k], rtol=0, atol=1e-12)
            meets = bool((G @ u0 <= h).all())
            if not active[b, i]:
                assert meets and not inside
                assert np.array_equal(command[k].view(np.uint64), before[k].view(np.uint64))
                continue
            if braking[b, i]:
                continue
            if meets:  # only the vertical acceleration budget applied
                np.testing.assert_allclose(u_all[k], u0, atol=1e-9)
                continue
            moved += 1
            u = u_all[k]
            assert (G @ u <= h + 1e-7).all()
            # Optimality (KKT): u0 - u is a non-negative combination of the rows active at u.
            act = np.abs(G @ u - h) <= 1e-7 * (1.0 + np.abs(h))
            _, residual = nnls(G[act].T, u0 - u)
            assert residual <= 1e-6 * (1.0 + np.linalg.norm(u0 - u))
            # And scipy's trust-constr, on the same rows, finds the same point.
            res = minimize(lambda x, u0=u0: 0.5 * np.sum((x - u0) ** 2), u0, jac=lambda x, u0=u0: x - u0,
                           hess=lambda x: np.eye(2), method="trust-constr",
                           constraints=[LinearConstraint(G, -np.inf, h)], options={"gtol": 1e-10, "xtol": 1e-12})
            assert (G @ res.x <= h + 1e-6).all()
            # (an interior-point method: a few 1e-4 of its own tolerance away from the vertex)
            np.testing.assert_allclose(u, res.x, atol=2e-3 * (1.0 + np.linalg.norm(u0 - u)))
            assert np.sum((u - u0) ** 2) <= np.sum((res.x - u0) ** 2) + 1e-9
    assert moved > 0  # the state is near the rock: some random commands must have been unsafe


def test_degenerate_states_give_finite_commands(core: ClimbCore) -> None:
    """A UAV on the rock's surface, one inside it, two UAVs at the same point, extreme speeds:
    finite commands, and the ones with no safe command brake."""
    reset(core, np.arange(B), 3)
    N = core.n_agents
    state = core.state.copy()
    wall = core.walls[0]
    state[0, :2] = wall.points[len(wall.points) // 2]  # on a vertex
    normal = np.array([[0.0, 1.0], [-1.0, 0.0]]) @ (wall.points[len(wall.points) // 2 + 1] - state[0, :2])
    state[1, :2] = state[0, :2] + 0.5 * normal / np.linalg.norm(normal)  # 0.5 m into the rock (right of the wall)
    state[3, :3] = state[2, :3]  # two UAVs at one point
    state[4, 3:5] = [300.0, -300.0]
    command = commands_at(core, np.random.default_rng(0).uniform(-1.0, 1.0, (B, N, 4)))
    active, braking = filter_now(core, command, state)
    assert np.isfinite(command).all()
    assert braking[0, 1] and active[0, 1]  # inside the rock: no safe command


@pytest.mark.parametrize("override, culprit", [
    ({"brake_accel": 6.0}, "safety.brake_accel"),
    ({"max_speed": 12.0}, "sensors.ray_range"),
    ({"filter_margin": 1.5}, "safety.filter_margin"),
    ({"pair_margin": 3.0}, "safety.pair_margin"),
    ({"vertical_accel": 8.5}, "safety.vertical_accel"),
])
def test_unmeetable_safety_configuration_fails_at_construction(override: dict, culprit: str) -> None:
    cfg = load_config(RUGGED, safety=override)
    with pytest.raises(ValueError, match=culprit.replace(".", r"\.")):
        ClimbCore(cfg, num_envs=1)
    ClimbCore(load_config(RUGGED, safety={**override, "filter": False}), num_envs=1)  # unfiltered: no check


def test_bad_safety_values_name_the_key() -> None:
    with pytest.raises(Exception, match="safety.filter_rays"):
        load_config(RUGGED, safety={"filter_rays": -1})
    with pytest.raises(Exception, match="safety.filter_tolerance"):
        load_config(RUGGED, safety={"filter_tolerance": -0.01})
    with pytest.raises(Exception, match="safety.brake_accel"):
        load_config(RUGGED, safety={"brake_accel": 0.0})
