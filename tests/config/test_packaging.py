"""The package data: scenarios, presets and shipped policies by name, and a wheel that works
outside the checkout (built, installed into a fresh venv without an editable install, run from
a temporary folder)."""

from __future__ import annotations

import json
import os
import re
import shutil
import site
import subprocess
import sys
import venv
from pathlib import Path

import pytest

import climb_env
from climb_env.config.loading import ConfigError
from climb_env.config.packaged import packaged_names
from climb_env.config.schema import load_config
from evaluation.shipped import shipped_policy, shipped_policy_names
from train.config import load_train_config

ROOT = Path(__file__).resolve().parents[2]
#: What the checkout holds, listed from its folders (the installed package must hold the same).
PRESETS = sorted(p.stem for p in (ROOT / "climb_env" / "config" / "quadrotors").glob("*.yaml"))
SCENARIOS = sorted(p.stem for p in (ROOT / "climb_env" / "config" / "scenarios").glob("*.yaml"))
POLICIES = sorted(p.parent.name for p in (ROOT / "evaluation" / "policies").glob("*/policy.pt"))


def test_the_checkout_ships_what_the_issue_names() -> None:
    assert {"hummingbird", "iris"} <= set(PRESETS)
    assert {"paper", "rugged"} <= set(SCENARIOS)
    assert "ppo_waypoint" in POLICIES


def test_packaged_listings_match_the_folders() -> None:
    assert packaged_names("quadrotors") == PRESETS
    assert packaged_names("scenarios") == SCENARIOS
    assert shipped_policy_names() == POLICIES


@pytest.mark.parametrize("name", ["paper", "rugged"])
def test_a_scenario_name_is_its_packaged_file_from_any_folder(name: str, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    packaged = ROOT / "climb_env" / "config" / "scenarios" / f"{name}.yaml"
    assert load_config(name) == load_config(packaged)
    assert load_config(name, n_agents=3).n_agents == 3


def test_the_paper_and_rugged_scenarios_differ() -> None:
    assert load_config("paper") != load_config("rugged")


def test_configs_links_and_names_agree() -> None:
    assert load_config(ROOT / "configs" / "paper.yaml") == load_config("paper")
    assert load_config(str(ROOT / "configs" / "rugged.yaml")) == load_config("rugged")


def test_an_existing_file_wins_over_a_scenario_name(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper").write_text("n_agents: 2\n")
    assert load_config("paper").n_agents == 2


@pytest.mark.parametrize("make", [load_config, climb_env.parallel_env, lambda c: climb_env.make_vec_env(2, c)])
def test_an_unknown_scenario_name_lists_the_known_ones(make) -> None:
    with pytest.raises(ConfigError, match=r"no scenario 'papr'.*known: paper, rugged"):
        make("papr")


@pytest.mark.parametrize("text", ["nowhere/paper", "paper.yaml"])
def test_a_path_like_string_stays_a_path(text: str, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_config(text)


def test_an_unknown_policy_name_lists_the_shipped_ones() -> None:
    with pytest.raises(ValueError, match=re.escape(f"no shipped policy 'ppo' (known: {', '.join(POLICIES)})")):
        shipped_policy("ppo")


@pytest.mark.parametrize("name, action_type", [("ppo_waypoint", "waypoint"), ("ppo_velocity_filter", "velocity")])
def test_the_shipped_policy_loads_for_the_paper_scenario(name: str, action_type: str) -> None:
    from train.checkpoint import load_policy

    policy = load_policy(shipped_policy(name), load_config("paper", action_type=action_type))
    assert policy.env_config.action_type == action_type


@pytest.mark.parametrize("train_yaml", sorted((ROOT / "configs" / "train").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_train_configs_train_on_the_paper_scenario_from_any_folder(train_yaml: Path, tmp_path: Path,
                                                                          monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    config = load_train_config(train_yaml)
    assert config.env_config == "paper"
    assert config.env() == load_config("paper", **{k.replace(".", "__"): v for k, v in config.env_overrides.items()})


# ------------------------------------------------------------------ the wheel, outside the checkout
#: Copied into the build folder: what a wheel is built from (the rest of a working copy is not).
BUILD_INPUTS = ["pyproject.toml", "README.md", "climb_env", "agents", "evaluation", "train"]


def _clean_env() -> dict[str, str]:
    """The environment without PYTHONPATH, so the checkout cannot be imported by accident."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """A fresh venv holding the wheel only; it sees the test environment's dependencies through a
    .pth of plain paths, which adds those folders without running their .pth files (so the
    editable install's finder, which would import the checkout, is never loaded)."""
    work = tmp_path_factory.mktemp("wheel")
    source = work / "source"
    for name in BUILD_INPUTS:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, source / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            source.mkdir(exist_ok=True)
            shutil.copy2(src, source / name)
    dist = work / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(dist), str(source)], check=True, env=_clean_env(), cwd=work)
    (wheel,) = dist.glob("climb_formation-*.whl")
    env_dir = work / "venv"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
                   check=True, env=_clean_env(), cwd=work)
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True, env=_clean_env()).stdout.strip()
    deps = [p for p in site.getsitepackages() if Path(p).is_dir()]
    (Path(purelib) / "test_env_dependencies.pth").write_text("\n".join(deps) + "\n")
    return env_dir


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    done = subprocess.run(args, cwd=cwd, env=_clean_env(), capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, f"{args} failed:\n{done.stdout}\n{done.stderr}"
    return done


INSTALLED_PROBE = """
import json, sys
import climb_env
from climb_env.config.packaged import packaged_names
from evaluation.shipped import shipped_policy, shipped_policy_names
env = climb_env.parallel_env("paper")
obs, infos = env.reset(seed=0)
print(json.dumps({
    "climb_env": climb_env.__file__,
    "editable_finder_loaded": any("__editable__" in m for m in sys.modules),
    "presets": packaged_names("quadrotors"), "scenarios": packaged_names("scenarios"),
    "policies": shipped_policy_names(), "ppo_waypoint": str(shipped_policy("ppo_waypoint")),
    "agents": sorted(obs),
}))
"""


@pytest.mark.slow
def test_the_wheel_holds_the_data_and_runs_the_paper_scenario_outside_the_checkout(installed: Path,
                                                                                   tmp_path: Path) -> None:
    got = json.loads(_run([str(installed / "bin" / "python"), "-c", INSTALLED_PROBE], tmp_path).stdout)
    assert Path(got["climb_env"]).resolve().is_relative_to(installed.resolve())
    assert not got["editable_finder_loaded"]
    assert got["presets"] == PRESETS and got["scenarios"] == SCENARIOS and got["policies"] == POLICIES
    assert Path(got["ppo_waypoint"]).resolve().is_relative_to(installed.resolve())
    assert Path(got["ppo_waypoint"]).read_bytes() == (ROOT / "evaluation/policies/ppo_waypoint/policy.pt").read_bytes()
    assert len(got["agents"]) == load_config("paper").n_agents


@pytest.mark.slow
def test_the_installed_climb_eval_runs_the_baseline_on_the_paper_scenario(installed: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    _run([str(installed / "bin" / "climb-eval"), "--policy", "baseline", "--config", "paper", "--episodes", "1",
          "--out", str(out), "--no-progress"], tmp_path)
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["episodes_done"] == 1 and doc["config"] == "paper"
