"""Errors at construction: YAML numbers, non-finite values, scenario limits, wrong-typed arguments."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from climb_env.config.limits import MAX_AGENTS, MAX_RAYS, max_points_in_half_annulus
from climb_env.config.loading import ConfigError, parse_set_option, parse_yaml
from climb_env.config.schema import load_config
from climb_env.vec_env import ClimbVecEnv, make_vec_env
from train.config import load_train_config


# ------------------------------------------------------------------ YAML numbers
@pytest.mark.parametrize(
    ("text", "value"),
    [("1.0e9", 1.0e9), ("1e12", 1e12), ("1.0e+9", 1e9), ("-2.5e-3", -2.5e-3), (".5", 0.5), ("inf", math.inf),
     (".inf", math.inf), ("-inf", -math.inf), ("+.inf", math.inf), ("3", 3), ("1_000", 1000)],
)
def test_yaml_numbers_are_numbers(text: str, value: float) -> None:
    parsed = parse_yaml(text)
    assert parsed == value and type(parsed) is type(value)


@pytest.mark.parametrize("text", ["nan", ".nan", "NaN"])
def test_yaml_nan_is_a_float(text: str) -> None:
    assert math.isnan(parse_yaml(text))


@pytest.mark.parametrize(("text", "value"), [("'1e9'", "1e9"), ("e5", "e5"), ("1e", "1e"), ("infinity", "infinity"),
                                             ("true", True), ("null", None), (".", ".")])
def test_non_numbers_keep_their_meaning(text: str, value: object) -> None:
    assert parse_yaml(text) == value


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_any_float_written_in_exponent_form_reads_back(x: float) -> None:
    for text in (repr(x), f"{x:e}", f"{x:.3E}"):
        assert parse_yaml(text) == float(text)


def test_exponent_numbers_in_a_file_and_in_set(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text("geometry:\n  shs_radius: 2.5e1\n  dc: 5e0\n")
    cfg = load_config(path)
    assert (cfg.geometry.shs_radius, cfg.geometry.dc) == (25.0, 5.0)
    assert parse_set_option("learning_rate=1e-3") == ("learning_rate", 1e-3)
    assert load_train_config(None, ["learning_rate=1e-3", "env_overrides.geometry.shs_radius=2.5e1"]).learning_rate == 1e-3


@pytest.mark.parametrize(
    ("text", "key"),
    [("geometry:\n  dc: nan\n", "geometry.dc"), ("camera:\n  fov_deg: .inf\n", "camera.fov_deg"),
     ("reward:\n  separation: -inf\n", "reward.separation"), ("climber:\n  speed: nan\n", "climber.speed"),
     ("wall:\n  dihedral_height: [2.0, inf]\n", r"wall.dihedral_height\[1\]")],
)
def test_non_finite_value_is_refused_naming_the_key(tmp_path: Path, text: str, key: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=rf"bad\.yaml: '{key}' must be a finite number"):
        load_config(path)


@pytest.mark.parametrize("option", ["learning_rate=nan", "gamma=inf", "eval.seconds=.nan"])
def test_non_finite_set_is_refused_naming_the_key(option: str) -> None:
    with pytest.raises(ConfigError, match=rf"'{option.split('=')[0]}' must be a finite number"):
        load_train_config(None, [option])


# ------------------------------------------------------------------ scenario limits
@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"n_agents": 10_000_000_000}, rf"n_agents must be <= {MAX_AGENTS}, got 10000000000"),
        ({"n_agents": MAX_AGENTS + 1}, rf"n_agents must be <= {MAX_AGENTS}"),
        ({"sensors__uav_rays": MAX_RAYS + 1}, rf"sensors.uav_rays must be <= {MAX_RAYS}"),
        ({"sensors__climber_rays": 10**9}, rf"sensors.climber_rays must be <= {MAX_RAYS}"),
        ({"n_agents": 80}, r"n_agents \(80\) cannot fit: at most 74 UAV start positions"),
        ({"geometry__da": 25.0}, r"n_agents \(5\) cannot fit: at most 3 UAV start positions .*geometry.da=25.0"),
        ({"geometry__dc": 19.5, "n_agents": 25}, r"cannot fit: at most 19 UAV start positions pairwise >= 3.5 m apart fit 20..20.5"),
        ({"geometry__shs_radius": 1e9}, r"geometry.shs_radius \(1000000000.0\) .* within safety.lost_distance \(60.0\)"),
        ({"geometry__shs_radius": 60.0}, r"geometry.shs_radius \(60.0\) .* within safety.lost_distance \(60.0\)"),
        ({"geometry__shs_radius": 20.0, "safety__lost_distance": 10.0}, r"within safety.lost_distance \(10.0\)"),
    ],
)
def test_scenario_beyond_a_limit_is_refused_at_load(overrides: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config("paper", **overrides)


def test_scenarios_within_the_limits_load() -> None:
    assert load_config("paper", n_agents=40).n_agents == 40
    assert load_config("paper", geometry__shs_radius=59.0).geometry.shs_radius == 59.0
    assert load_config("paper", sensors__uav_rays=MAX_RAYS).sensors.uav_rays == MAX_RAYS
    assert load_config("paper", geometry__shs_radius=100.0, safety__lost_distance=101.0).geometry.shs_radius == 100.0


@pytest.mark.parametrize(("overrides", "message"), [({"n_agents": 2.5}, "'n_agents' must be an integer, got 2.5"),
                                                    ({"n_agents": True}, "'n_agents' must be an integer, got True"),
                                                    ({"sensors__uav_rays": "16"}, "'sensors.uav_rays' must be an integer")])
def test_wrong_typed_values_name_the_key(overrides: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config("paper", **overrides)


def _hex_points(r_in: float, r_out: float, gap: float, offset: tuple[float, float]) -> np.ndarray:
    """An independent placement: a hexagonal lattice of spacing `gap`, kept inside the half-annulus."""
    k = int(2 * r_out / gap) + 3
    i, j = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1))
    x = gap * (i + 0.5 * j) + offset[0] * gap
    y = gap * (np.sqrt(3) / 2) * j + offset[1] * gap
    r = np.hypot(x, y)
    keep = (y >= 0) & (r >= r_in) & (r <= r_out)
    return np.column_stack([x[keep], y[keep]])


def _arc_points(r_out: float, gap: float) -> int:
    """Another placement: points on the outer half-circle, consecutive chords exactly `gap`."""
    if gap > 2 * r_out:
        return 1
    step = 2 * math.asin(gap / (2 * r_out))
    return math.floor(math.pi / step + 1e-12) + 1


@settings(max_examples=150, deadline=None)
@given(r_in=st.floats(0.5, 40.0), width=st.floats(0.05, 40.0), gap=st.floats(0.5, 60.0),
       offset=st.tuples(st.floats(0, 1), st.floats(0, 1)))
def test_fit_bound_is_never_below_a_placement_that_exists(r_in: float, width: float, gap: float,
                                                          offset: tuple[float, float]) -> None:
    """Soundness: the bound admits every placement constructed independently (lattice, arc)."""
    r_out = r_in + width
    bound = max_points_in_half_annulus(r_in, r_out, gap)
    lattice = _hex_points(r_in, r_out, gap, offset)
    # The placement is valid: no two points closer than gap (a k-d tree: the lattice can hold 10^4 points).
    assert not cKDTree(lattice).query_pairs(gap * (1 - 1e-9)) if len(lattice) else True
    assert bound >= len(lattice)
    assert bound >= _arc_points(r_out, gap)


@pytest.mark.parametrize(("r_in", "r_out", "gap", "most"), [(5.5, 20.0, 41.0, 1), (19.5, 20.0, 3.5, 18),
                                                            (5.5, 20.0, 30.0, 2)])
def test_fit_bound_known_answers(r_in: float, r_out: float, gap: float, most: int) -> None:
    """Wider than the half-disc's diameter: one point; a thin annulus: about pi R / gap; 30 m apart in a
    20 m half-disc: two (three would need bearings 97 degrees apart, 194 > 180)."""
    assert max_points_in_half_annulus(r_in, r_out, gap) == most


# ------------------------------------------------------------------ wrong-typed arguments
@pytest.mark.parametrize(
    ("args", "error", "message"),
    [((2.5,), TypeError, r"num_envs must be an integer >= 1, got 2.5 \(float\)"),
     ((True,), TypeError, r"num_envs must be an integer >= 1, got True \(bool\)"),
     (("4",), TypeError, r"num_envs must be an integer >= 1, got '4' \(str\)"),
     ((0,), ValueError, r"num_envs must be an integer >= 1, got 0"),
     ((2, 3.5), ConfigError, r"config must be a path, a mapping or an EnvConfig, got float")],
)
def test_make_vec_env_names_the_wrong_argument(args: tuple, error: type, message: str) -> None:
    with pytest.raises(error, match=message):
        make_vec_env(*args)


def test_climb_vec_env_wants_an_env_config() -> None:
    with pytest.raises(TypeError, match="config must be an EnvConfig .* got str"):
        ClimbVecEnv("paper", 2)


# ------------------------------------------------------------------ start room, at construction
@pytest.mark.parametrize(("overrides", "fits"), [({"n_agents": 50}, False), ({"n_agents": 20}, True),
                                                 ({"geometry__da": 12.0}, False), ({}, True)])
def test_a_crowded_start_is_refused_when_the_env_is_built(overrides: dict, fits: bool) -> None:
    """Past the load-time bound, the start sampler itself is tried on a straight wall when the env
    is built: 50 UAVs of the paper's numbers (the bound admits 74) fail there, naming the keys."""
    import climb_env

    if fits:
        climb_env.parallel_env("paper", **overrides).reset(seed=0)
        return
    with pytest.raises(ConfigError, match=r"n_agents=\d+ UAVs do not fit .*geometry\.da=.*geometry\.shs_radius"):
        climb_env.parallel_env("paper", **overrides)


def test_fit_bound_counts_a_placement_whose_chords_are_exactly_the_gap():
    # four points on the unit half-circle at 0, 60, 120, 180 degrees: chords exactly 1; pi / (pi / 3)
    # rounds to just below 3 in floating point, which once gave a bound of 3 (found by hypothesis)
    assert max_points_in_half_annulus(0.5, 1.0, 1.0) >= 4
