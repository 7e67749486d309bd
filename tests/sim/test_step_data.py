"""The step's named groups (`sim.step_data`): a group of the wrong kind fails in Python naming its
field; the reset's measurement and the known map come from the core's one spelling of each."""

from __future__ import annotations

import numpy as np
import pytest

from climb_env.sim import kernels, reference, safety
from climb_env.sim.core import ClimbCore
from climb_env.sim.step_data import Moved


@pytest.fixture
def core(coarse_config) -> ClimbCore:  # noqa: ANN001
    c = ClimbCore(coarse_config(action_type="velocity"), num_envs=3)
    c.reset(np.arange(3), [1, 2, 3])
    return c


def _moved(core: ClimbCore) -> Moved:
    B, N = core.num_envs, core.n_agents
    return Moved(np.zeros((B, N, 4)), core.state.copy(), core.step_count + 1, np.zeros((B, N), bool))


@pytest.mark.parametrize(("group", "field", "bad", "message"), [
    ("run", "task", lambda a: a.astype(np.float32), "run.task must be a float64 array of rank 1"),
    ("run", "uav_rays", lambda a: a.ravel(), "run.uav_rays must be a float64 array of rank 2"),
    ("run", "max_steps", lambda a: float(a), "run.max_steps must be int"),
    ("step", "state", lambda a: a[:-1].copy(), "step.state has"),
    ("step", "step_count", lambda a: a.astype(np.int32), "step.step_count must be a int64 array"),
    ("step", "integral", lambda a: np.asfortranarray(np.repeat(a, 2, axis=1))[:, ::2], "step.integral must be"),
    ("episode", "climber_xy", lambda a: a[:2].copy(), "episode.climber_xy has 2 rows, not envs = 3"),
    ("bank", "slot_row", lambda a: a.astype(np.int32), "bank.slot_row must be a int64 array"),
    ("moved", "filtered", lambda a: a.astype(np.int8), "moved.filtered must be a bool array"),
])
def test_a_group_of_the_wrong_kind_is_refused_naming_its_field(
        core: ClimbCore, group: str, field: str, bad, message: str) -> None:  # noqa: ANN001
    groups = {"run": core.run, "bank": core.wall_record(), "episode": core.episode, "step": core.step_state,
              "moved": _moved(core)}
    groups[group] = groups[group]._replace(**{field: bad(getattr(groups[group], field))})
    before = core.state.copy()
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        kernels.post_step(groups["run"], groups["bank"], groups["episode"], groups["step"], groups["moved"])
    np.testing.assert_array_equal(core.state, before)  # refused before any kernel ran


def test_the_filter_and_the_decoder_check_their_groups(core: ClimbCore) -> None:
    command = kernels.pre_step(np.zeros((3, core.n_agents, 4)), core.run, core.episode, core.step_state)[3]
    short = core.step_state._replace(noted=core.step_state.noted[:, :3].copy())
    with pytest.raises(ValueError, match="step.noted"):
        safety.filter_commands(core.run, core.wall_record(), core.coarse_walls(), core.episode, short, command)
    coarse = core.coarse_walls()
    with pytest.raises(ValueError, match="coarse.counts"):
        safety.filter_commands(core.run, core.wall_record(), coarse._replace(counts=coarse.counts[:1].copy()),
                               core.episode, core.step_state, command)
    with pytest.raises(ValueError, match="run.command_scales"):
        kernels.pre_step(np.zeros((3, core.n_agents, 4)), core.run._replace(command_scales=np.zeros((2, 2))),
                         core.episode, core.step_state)


def test_the_reset_measurement_is_the_step_kernels(core: ClimbCore) -> None:
    """`ClimbCore.measure_now` (the reset's infos) equals the numpy reference of the measurement."""
    rng = np.random.default_rng(0)
    core.state[:, 0:2] += rng.normal(0.0, 3.0, (len(core.state), 2))  # some near or in the rock
    got, ref = core.measure_now(), reference.measure(core)
    for name in ("distance_to_climber", "nearest_uav", "wall_clearance", "spread_gap"):
        np.testing.assert_allclose(getattr(got, name), getattr(ref, name), rtol=1e-12, atol=1e-9, err_msg=name)
    for name in ("occluded", "in_fov", "contact", "lost", "uav_contact", "climber_contact"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
    one = core.measure_now(np.array([2]))
    np.testing.assert_array_equal(one.wall_clearance, got.wall_clearance[2:3])


def test_known_maps_are_each_environments_known_map(core: ClimbCore) -> None:
    for _ in range(3):
        core.step(np.zeros((3, core.n_agents, 4)))
    maps = core.known_maps()
    c, v = core.climber_now()
    for b in range(3):
        one = core.known_map(b)
        assert one.wall is core.walls[b] is maps.walls[b]
        np.testing.assert_array_equal(one.climber, c[b])
        np.testing.assert_array_equal(maps[b].climber_velocity, v[b])
        assert one.time == maps[b].time == pytest.approx(3 * core.config.control_dt)
    one.climber[:] = 0.0  # a copy: the core's trajectory is untouched
    assert np.array_equal(core.climber_now()[0], c)


def test_a_known_map_before_reset_is_refused(coarse_config) -> None:  # noqa: ANN001
    fresh = ClimbCore(coarse_config(), num_envs=2)
    with pytest.raises(RuntimeError, match="before reset"):
        fresh.known_map(0)
