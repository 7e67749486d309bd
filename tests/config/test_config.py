"""Scenario loading: defaults, overrides, and errors that name the key and the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from climb_env.config.schema import EnvConfig, load_config
from climb_env.config.loading import ConfigError, merge_overrides, parse_set_option

def test_shipped_scenarios_load(scenario: str) -> None:
    cfg = load_config(scenario)
    assert isinstance(cfg, EnvConfig)
    assert cfg.substeps * cfg.physics_dt == pytest.approx(cfg.control_dt)


def test_paper_scenario_is_the_papers() -> None:
    cfg = load_config("paper")
    assert cfg.n_agents == 5
    assert cfg.geometry.climber_height == 20.0
    assert cfg.climber.profile == "constant"


def test_overrides_reach_nested_sections() -> None:
    cfg = load_config("paper", n_agents=3, geometry__dc=4.0, camera={"fov_deg": 60})
    assert (cfg.n_agents, cfg.geometry.dc, cfg.camera.fov_deg) == (3, 4.0, 60.0)
    # the other keys of a section keep their file values
    assert cfg.geometry.da == load_config("paper").geometry.da


def test_unknown_key_names_key_and_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("n_agents: 3\ngeometry:\n  dcc: 4\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml.*geometry\.dcc"):
        load_config(path)


@pytest.mark.parametrize(
    "text, key",
    [
        ("n_agents: 0\n", "n_agents"),
        ("geometry:\n  dc: -1\n", "geometry.dc"),
        ("geometry:\n  da: 0\n", "geometry.da"),
        ("control_rate: 30\nphysics_rate: 500\n", "physics_rate"),
        ("action_type: teleport\n", "action_type"),
        ("n_agents: three\n", "n_agents"),
        ("camera:\n  fov_deg: 400\n", "camera.fov_deg"),
    ],
)
def test_bad_values_name_the_key(tmp_path: Path, text: str, key: str) -> None:
    path = tmp_path / "scenario.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=key.replace(".", r"\.")) as info:
        load_config(path)
    assert "scenario.yaml" in str(info.value)


def test_yaml_syntax_error_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("n_agents: 3\ngeometry: [1, 2\n")
    with pytest.raises(ConfigError, match=r"broken\.yaml:\d+"):
        load_config(path)


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="nope.yaml"):
        load_config(tmp_path / "nope.yaml")


def test_set_option_parses_yaml_values() -> None:
    assert parse_set_option("geometry.dc=4.5") == ("geometry.dc", 4.5)
    assert parse_set_option("observation.include_shs=true") == ("observation.include_shs", True)
    with pytest.raises(ConfigError, match="key=value"):
        parse_set_option("geometry.dc")


def test_merge_overrides_does_not_mutate_its_input() -> None:
    base = {"geometry": {"dc": 5.0}}
    merged = merge_overrides(base, {"geometry.da": 2.0})
    assert base == {"geometry": {"dc": 5.0}}
    assert merged == {"geometry": {"dc": 5.0, "da": 2.0}}


def test_a_value_where_a_section_is_expected_is_an_error() -> None:
    with pytest.raises(ConfigError, match="geometry"):
        load_config({"geometry": 5})
