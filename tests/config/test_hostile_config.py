"""Issue 25's hostile configs: each is refused with one line naming the culprit, before a run
folder is touched (episodes shorter than a control step, arrays beyond the memory budget,
duplicated YAML keys, a wall CSV that is not UTF-8, a relative wall_file), and the memory
budget's arithmetic holds against the arrays it predicts."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import climb_env.memory as memory
from climb_env.config.limits import check_episode_length
from climb_env.config.loading import ConfigError, parse_yaml
from climb_env.config.schema import load_config
from climb_env.geometry.generator import WallParams, generate_wall
from climb_env.geometry.wall import BYTES_PER_VERTEX, Wall, _resampled_pieces, resample_polyline
from evaluation import cli as eval_cli
from evaluation.runner import check_record_memory
from train import cli as train_cli

#: Beyond any machine's memory, whatever its size.
HUGE = ["episode_seconds=1e9", "wall.length=1e9"]


@pytest.fixture
def small_machine(monkeypatch: pytest.MonkeyPatch) -> int:
    """A machine of 1 GiB: the per-array budget is 64 MiB; returns it."""
    monkeypatch.setattr(memory, "physical_memory_bytes", lambda: 2**30)
    return memory.array_budget_bytes()


def one_error_line(err: str, prog: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), err
    return lines[0]


# ------------------------------------------------------------ episode length
@pytest.mark.parametrize("seconds", [0.01, 0.039, 1e-9])
def test_an_episode_shorter_than_one_control_step_is_refused(seconds: float) -> None:
    with pytest.raises(ConfigError, match=r"episode_seconds \(.*\) must be at least one control step, "
                                          r"1 / control_rate = 0\.04 s"):
        load_config("paper", episode_seconds=seconds)


def test_one_control_step_is_the_shortest_episode() -> None:
    assert load_config("paper", episode_seconds=0.04).max_steps == 1
    assert load_config("paper", episode_seconds=0.5, control_rate=2.0, physics_rate=500.0).max_steps == 1


# ------------------------------------------------------------ memory budget
def test_the_budget_is_a_share_of_the_physical_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(memory.os, "sysconf", lambda name: {"SC_PHYS_PAGES": 1000, "SC_PAGE_SIZE": 4096}[name])
    assert memory.physical_memory_bytes() == 4096000
    assert memory.array_budget_bytes() == 256000

    def unknown(name: str) -> int:
        raise ValueError(name)

    monkeypatch.setattr(memory.os, "sysconf", unknown)
    assert memory.physical_memory_bytes() == memory.FALLBACK_MEMORY_BYTES


@pytest.mark.parametrize(("n", "text"), [(512, "512 B"), (1536, "1.5 KiB"), (373 * 2**30, "373 GiB"),
                                         (2**50, "1 PiB"), (2**60, "1.02e+03 PiB")])
def test_bytes_are_written_in_binary_units(n: int, text: str) -> None:
    assert memory.format_bytes(n) == text


def test_the_trajectory_bound_is_exact_at_the_budget(small_machine: int) -> None:
    # The core's (B, T + 1, 2) float64 arrays: T + 1 = budget / 16 fits, one step more does not.
    steps = small_machine // 16 - 1
    rate = 25.0
    fits = load_config("paper", episode_seconds=steps / rate)
    assert fits.max_steps == steps
    check_episode_length(fits, 1)
    with pytest.raises(ValueError, match=r"2 environments' climber trajectory .* would need 128 MiB"):
        check_episode_length(fits, 2)
    with pytest.raises(ConfigError, match=r"episode_seconds=.* would need 64 MiB, more than the per-array "
                                          r"memory budget of 64 MiB \(1/16 of this machine's 1 GiB"):
        load_config("paper", episode_seconds=(steps + 1) / rate)


def test_the_core_refuses_more_environments_than_the_budget_holds(small_machine: int) -> None:
    from climb_env.sim.core import ClimbCore

    config = load_config("paper", episode_seconds=(small_machine // 32 - 1) / 25.0)
    with pytest.raises(ConfigError, match=r"3 environments' climber trajectory"):
        ClimbCore(config, 3)


def test_the_record_bound_counts_every_uav(small_machine: int) -> None:
    config = load_config("paper", n_agents=4, episode_seconds=100.0)  # 2500 steps
    per_env = config.max_steps * 4 * 3 * 8
    check_record_memory(config, small_machine // per_env)
    with pytest.raises(ValueError, match=r"n_agents=4: recording .* episode\(s\) at once"):
        check_record_memory(config, small_machine // per_env + 1)


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(20.0, 60.0), st.sampled_from([0.05, 0.1]))
def test_a_generated_wall_has_at_least_the_vertices_the_budget_counts(seed: int, length: float, e: float) -> None:
    wall = generate_wall(seed, WallParams(length=length, e=e, n_ridges=1, n_dihedrals=1, n_chimneys=0,
                                          n_offwidths=0, n_overhangs=1, end_margin=2.0))
    assert len(wall) >= length / e + 1
    assert wall._sweep_buf.nbytes <= BYTES_PER_VERTEX * (len(wall) + 2)  # the largest array, as counted


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=1, max_size=8), st.floats(0.05, 2.0))
def test_the_counted_vertices_are_the_resampled_ones(points: list, e: float) -> None:
    pts = np.array(points)
    counted = _resampled_pieces(np.hypot(*np.diff(pts, axis=0).T), e).sum() + 1
    assert counted == len(resample_polyline(pts, e))


def test_resampling_is_refused_exactly_beyond_the_budget(small_machine: int) -> None:
    most = small_machine // BYTES_PER_VERTEX
    # One segment of k - 0.5 m cut at e = 1 m: k pieces, k + 1 vertices.
    assert len(resample_polyline(np.array([[0.0, 0.0], [most - 1.5, 0.0]]), 1.0)) == most
    with pytest.raises(ValueError, match=re.escape(f"points resampled to e=1.0: a wall of {most + 1:.3g} vertices")):
        resample_polyline(np.array([[0.0, 0.0], [most - 0.5, 0.0]]), 1.0)


def test_a_wall_length_beyond_the_budget_is_refused_naming_the_key() -> None:
    with pytest.raises(ConfigError, match=r"'wall': length=1000000000\.0 m at e=0\.1 m: a wall of 1e\+10 "
                                          r"vertices would need 894 GiB"):
        load_config("paper", wall__length=1e9)


def test_a_wall_csv_beyond_the_budget_names_the_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "far.csv"
    path.write_text("x,y\n0,0\n0.05,0\n# a typo in the exponent:\n1e12,0\n")
    with pytest.raises(ValueError, match=r"far\.csv:5: resampled to max_spacing=0\.1 m \(the segment from line 3 "
                                         r"is 1e\+12 m long\): a wall of 1e\+13 vertices would need 873 TiB"):
        Wall.from_csv(path, resample=True)


def test_a_wall_csv_within_the_budget_loads(tmp_path: Path, small_machine: int) -> None:
    vertices = small_machine // BYTES_PER_VERTEX  # the most a wall may have on this machine
    path = tmp_path / "long.csv"
    path.write_text(f"x,y\n0,0\n{(vertices - 3) * 0.1},0\n")  # vertices - 2 pieces of < 0.1 m (and a margin)
    assert len(Wall.from_csv(path, resample=True)) <= vertices
    path.write_text(f"x,y\n0,0\n{vertices * 0.1},0\n")
    with pytest.raises(ValueError, match=r"long\.csv:3: resampled"):
        Wall.from_csv(path, resample=True)


# ------------------------------------------------------------ CLIs: nothing touched
@pytest.mark.parametrize("setting", HUGE)
def test_climb_eval_refuses_a_huge_setting_before_its_folder(setting: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / "X"
    assert eval_cli.main(["--policy", "baseline", "--set", setting, "--out", str(out), "--no-progress"]) == 2
    line = one_error_line(capsys.readouterr().err, "climb-eval")
    assert setting.split("=")[0].split(".")[-1] in line and "GiB, more than the per-array memory budget" in line
    assert not out.exists()


def test_climb_eval_refuses_a_huge_wall_csv_before_its_folder(tmp_path: Path, capsys) -> None:
    (tmp_path / "far.csv").write_text("x,y\n0,0\n0.05,0\n1e12,0\n")
    (tmp_path / "s.yaml").write_text("wall_file: far.csv\n")
    out = tmp_path / "X"
    assert eval_cli.main(["--policy", "baseline", "--config", str(tmp_path / "s.yaml"), "--out", str(out)]) == 2
    line = one_error_line(capsys.readouterr().err, "climb-eval")
    assert f"{tmp_path / 'far.csv'}:4: resampled" in line and "873 TiB" in line
    assert not out.exists()


def test_climb_eval_refuses_a_record_beyond_the_budget(tmp_path: Path, capsys, small_machine: int) -> None:
    out = tmp_path / "X"
    # 8 episodes of 5 UAVs at once: 8 * T * 5 * 24 bytes, above 64 MiB for T = 75,000 steps.
    assert eval_cli.main(["--policy", "baseline", "--episodes", "8", "--set", "episode_seconds=3000",
                          "--out", str(out)]) == 2
    line = one_error_line(capsys.readouterr().err, "climb-eval")
    assert "n_agents=5: recording 8 episode(s) at once" in line and "68.7 MiB" in line
    assert not out.exists()


@pytest.mark.parametrize(
    ("sets", "culprit"),
    [(["env_overrides.episode_seconds=1e9"], "episode_seconds=1000000000.0"),
     (["env_overrides.wall.length=1e9"], "length=1000000000.0"),
     (["env_overrides.episode_seconds=0.01"], "episode_seconds (0.01)"),
     (["n_envs=100000000"], "n_envs=100000000: "),
     (["eval.episodes=100000000"], "eval.episodes=100000000: ")],
)
def test_climb_train_refuses_before_its_folder(sets: list, culprit: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / "T"
    argv = [arg for s in sets for arg in ("--set", s)]
    assert train_cli.main([*argv, "--out", str(out)]) == 2
    line = one_error_line(capsys.readouterr().err, "climb-train")
    assert culprit in line
    assert not out.exists()


def test_climb_train_refuses_a_huge_wall_csv_before_its_folder(tmp_path: Path, capsys) -> None:
    (tmp_path / "far.csv").write_text("x,y\n0,0\n0.05,0\n1e12,0\n")
    (tmp_path / "s.yaml").write_text("wall_file: far.csv\n")
    out = tmp_path / "T"
    assert train_cli.main(["--set", f"env_config={tmp_path / 's.yaml'}", "--out", str(out)]) == 2
    assert f"{tmp_path / 'far.csv'}:4: resampled" in one_error_line(capsys.readouterr().err, "climb-train")
    assert not out.exists()


# ------------------------------------------------------------ duplicated keys
@pytest.mark.parametrize(
    ("text", "message"),
    [("n_agents: 5\ncontrol_rate: 25\nn_agents: 3\n",
      r"s\.yaml:3: .*duplicate key 'n_agents': on line 1 and again on line 3"),
     ("geometry:\n  dc: 4\n  da: 2\n  dc: 6\n", r"s\.yaml:4: .*duplicate key 'dc': on line 2 and again on line 4"),
     ("geometry: {dc: 4, dc: 6}\n", r"duplicate key 'dc': on line 1 column 12 and again on line 1 column 19"),
     ("reward:\n  separation: 1\nreward:\n  separation: 2\n",
      r"duplicate key 'reward': on line 1 and again on line 3")],
)
def test_a_duplicated_key_is_refused_naming_both_lines(text: str, message: str, tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_config(path)


def test_a_merge_may_be_overridden_and_distinct_keys_pass() -> None:
    assert parse_yaml("base: &b {dc: 4, da: 2}\ngeometry:\n  <<: *b\n  dc: 6\n")["geometry"] == {"dc": 6, "da": 2}
    assert parse_yaml("a: 1\nb: {a: 2}\n") == {"a": 1, "b": {"a": 2}}
    assert parse_yaml("1: x\n'1': y\n") == {1: "x", "1": "y"}  # an int and a string are two keys


def test_every_yaml_the_project_reads_refuses_a_duplicated_key(tmp_path: Path, capsys) -> None:
    from climb_env.config.presets import load_quadrotor_params
    from train.config import load_train_config

    preset = tmp_path / "quad.yaml"
    preset.write_text("mass: 1.0\nIxx: 0.01\nmass: 2.0\n")
    with pytest.raises(ConfigError, match=r"quad\.yaml:3: .*duplicate key 'mass': on line 1 and again on line 3"):
        load_quadrotor_params(preset)
    out = tmp_path / "X"
    assert eval_cli.main(["--policy", "baseline", "--set", f"quadrotor={preset}", "--out", str(out)]) == 2
    assert "duplicate key 'mass'" in one_error_line(capsys.readouterr().err, "climb-eval")
    assert not out.exists()
    train = tmp_path / "ppo.yaml"
    train.write_text("n_envs: 4\nn_steps: 8\nn_envs: 8\n")
    with pytest.raises(ConfigError, match=r"ppo\.yaml:3: .*duplicate key 'n_envs'"):
        load_train_config(train)


# ------------------------------------------------------------ wall files
def test_a_non_utf8_wall_csv_names_the_csv_and_its_line(tmp_path: Path) -> None:
    from climb_env.sim.core import ClimbCore

    (tmp_path / "face.csv").write_bytes(b"x,y\n0,0\n0.05,\xff0\n")
    (tmp_path / "s.yaml").write_text("wall_file: face.csv\n")
    with pytest.raises(ValueError, match=r"face\.csv:3: not UTF-8 text \(byte 13\)"):
        Wall.from_csv(tmp_path / "face.csv")
    with pytest.raises(ValueError, match=r"face\.csv:3: not UTF-8"):
        ClimbCore(load_config(tmp_path / "s.yaml"))


def test_a_missing_relative_wall_file_is_named_beside_its_yaml(tmp_path: Path, monkeypatch) -> None:
    from climb_env.sim.core import ClimbCore

    scenario = tmp_path.resolve() / "scenarios"
    scenario.mkdir()
    (scenario / "s.yaml").write_text("wall_file: walls/face.csv\n")
    elsewhere = tmp_path / "cwd"
    (elsewhere / "walls").mkdir(parents=True)
    (elsewhere / "walls" / "face.csv").write_text("x,y\n0,0\n0.05,0\n")  # a same-named file under the cwd
    monkeypatch.chdir(elsewhere)
    config = load_config(scenario / "s.yaml")
    assert config.wall_file == str(scenario / "walls" / "face.csv")
    with pytest.raises(ValueError, match=re.escape(f"cannot read wall file {config.wall_file}: No such file")):
        ClimbCore(config)


def test_a_relative_wall_file_override_is_from_the_working_directory(tmp_path: Path, monkeypatch) -> None:
    tmp_path = tmp_path.resolve()
    (tmp_path / "s.yaml").write_text("wall_file: beside.csv\n")
    monkeypatch.chdir(tmp_path / "..")
    config = load_config(tmp_path / "s.yaml", wall_file="given.csv")
    assert config.wall_file == str(Path.cwd() / "given.csv")
    assert load_config(tmp_path / "s.yaml").wall_file == str(tmp_path / "beside.csv")
