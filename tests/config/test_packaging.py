"""The package data: scenarios, presets and shipped policies by name; every package the modules
import declared in `dependencies`; and a wheel that works on its own (built, installed with its
dependencies into a fresh venv without the dev extras, run from a folder outside the checkout)."""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

import climb_env
from climb_env.config.loading import ConfigError
from climb_env.config.packaged import packaged_names
from climb_env.config.schema import load_config
from climb_env.sim.task import observation_slices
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


# ------------------------------------------------------------------ what the installed packages import
#: Packages outside `dependencies` that a module may import, with the extra that declares them:
#: only the named adapters, which say what to install when it is missing (`climb_env.rllib.import_ray`).
EXTRA_ONLY = {"ray": ("rllib", {"climb_env/rllib.py", "train/rllib_backend.py"})}
PACKAGES = ("climb_env", "agents", "evaluation", "train")


def _third_party_imports() -> dict[str, set[str]]:
    """Top-level names of the non-project modules each source file imports, anywhere in it
    (an import inside a function runs too, e.g. tqdm's in climb-eval), -> the files."""
    found: dict[str, set[str]] = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    if top not in sys.stdlib_module_names and top not in PACKAGES:
                        found.setdefault(top, set()).add(path.relative_to(ROOT).as_posix())
    return found


def _declared(requirements: list[str]) -> set[str]:
    return {canonicalize_name(Requirement(r).name) for r in requirements}


def test_every_package_the_installed_modules_import_is_a_dependency() -> None:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    dependencies = _declared(project["dependencies"])
    extras = {name: _declared(reqs) for name, reqs in project["optional-dependencies"].items()}
    distributions = packages_distributions()
    undeclared = []
    for module, files in sorted(_third_party_imports().items()):
        dists = {canonicalize_name(d) for d in distributions.get(module, [module])}
        if dists & dependencies:
            continue
        extra, adapters = EXTRA_ONLY.get(module, (None, set()))
        if extra is not None and dists & extras[extra] and files <= adapters:
            continue
        undeclared.append(f"{module} (imported by {', '.join(sorted(files))})")
    assert not undeclared, f"imported but not in pyproject's dependencies: {'; '.join(undeclared)}"


# ------------------------------------------------------------------ the wheel, outside the checkout
#: Copied into the build folder: what a wheel is built from (the rest of a working copy is not).
BUILD_INPUTS = ["pyproject.toml", "README.md", "climb_env", "agents", "evaluation", "train"]
#: The CPU build the set-up installs first (Makefile): pip would resolve an unpinned torch to a CUDA build.
TORCH = "torch==2.13.0"


def _clean_env() -> dict[str, str]:
    """The environment without PYTHONPATH, so the checkout cannot be imported by accident."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}


def _run(args: list[object], cwd: Path, what: str) -> subprocess.CompletedProcess:
    """`args` run in `cwd` without PYTHONPATH; a failure shows `what` and the ends of its output."""
    done = subprocess.run([str(a) for a in args], cwd=cwd, env=_clean_env(), capture_output=True, text=True,
                          timeout=1800)
    assert done.returncode == 0, f"{what} failed (exit {done.returncode}):\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
    return done


def _build_wheel(work: Path) -> Path:
    """The wheel of the build inputs, built from a copy (no stray file of the working copy gets in)."""
    source = work / "source"
    for name in BUILD_INPUTS:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, source / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            source.mkdir(exist_ok=True)
            shutil.copy2(src, source / name)
    dist = work / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", dist, source], work,
         "building the wheel")
    (wheel,) = dist.glob("climb_formation-*.whl")
    return wheel


#: Run by the fresh venv's python from a folder outside the checkout: every module imported, the
#: paper scenario stepped through the ParallelEnv, the rugged one through the SB3 VecEnv.
INSTALLED_PROBE = """
import importlib, json, pkgutil, sys
import numpy as np
import climb_env
from climb_env.config.packaged import packaged_names
from evaluation.shipped import shipped_policy, shipped_policy_names

unimportable = {}
for top in ("climb_env", "agents", "evaluation", "train"):
    for info in pkgutil.walk_packages(importlib.import_module(top).__path__, prefix=top + "."):
        try:
            importlib.import_module(info.name)
        except ImportError as exc:
            unimportable[info.name] = str(exc)
env = climb_env.parallel_env("paper")
obs, infos = env.reset(seed=0)
obs, rewards, terminations, truncations, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
vec = climb_env.make_vec_env(2, "rugged")
vec.reset()
vec_obs, vec_rewards, dones, vec_infos = vec.step(np.stack([vec.action_space.sample() for _ in range(vec.num_envs)]))
print(json.dumps({
    "climb_env": climb_env.__file__,
    "editable_finder_loaded": any("__editable__" in m for m in sys.modules),
    "unimportable": unimportable,
    "presets": packaged_names("quadrotors"), "scenarios": packaged_names("scenarios"),
    "policies": shipped_policy_names(), "ppo_waypoint": str(shipped_policy("ppo_waypoint")),
    "agents": sorted(obs), "rewards_finite": bool(np.isfinite(list(rewards.values())).all()),
    "vec_obs_shape": list(vec_obs.shape), "vec_finite": bool(np.isfinite(vec_obs).all() and np.isfinite(vec_rewards).all()),
}))
"""


@pytest.mark.slow
@pytest.mark.early  # about two minutes, mostly numba compiling every kernel afresh: beside the rest, not after it
def test_the_wheel_installs_on_its_own_and_runs_outside_the_checkout(tmp_path: Path) -> None:
    """What a new user does: a fresh venv (no dev extras, no site packages), the CPU torch, the
    wheel with the dependencies it declares, then the env and climb-eval from another folder.
    One test, so that one xdist worker builds the one venv."""
    wheel = _build_wheel(tmp_path)
    venv_dir = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", venv_dir], tmp_path, "python -m venv")
    python = venv_dir / "bin" / "python"
    pip = [python, "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    _run([*pip, TORCH], tmp_path, f"pip install {TORCH}")
    _run([*pip, wheel], tmp_path, f"pip install {wheel.name}")
    _run([python, "-m", "pip", "check", "--disable-pip-version-check"], tmp_path, "pip check")
    outside = tmp_path / "elsewhere"
    outside.mkdir()

    got = json.loads(_run([python, "-c", INSTALLED_PROBE], outside, "the installed env").stdout)
    assert Path(got["climb_env"]).resolve().is_relative_to(venv_dir.resolve())
    assert not got["editable_finder_loaded"]
    # Only the extras' adapters may miss a package, and they say which extra to install.
    assert set(got["unimportable"]) <= {"climb_env.rllib"}, got["unimportable"]
    assert all("pip install" in message for message in got["unimportable"].values())
    assert got["presets"] == PRESETS and got["scenarios"] == SCENARIOS and got["policies"] == POLICIES
    assert Path(got["ppo_waypoint"]).resolve().is_relative_to(venv_dir.resolve())
    assert Path(got["ppo_waypoint"]).read_bytes() == (ROOT / "evaluation/policies/ppo_waypoint/policy.pt").read_bytes()
    assert len(got["agents"]) == load_config("paper").n_agents and got["rewards_finite"]
    rugged = load_config("rugged")
    assert got["vec_obs_shape"] == [2 * rugged.n_agents, observation_slices(rugged)["shs"].stop] and got["vec_finite"]

    out = outside / "out"
    done = _run([venv_dir / "bin" / "climb-eval", "--policy", "baseline", "--config", "paper", "--episodes", "1",
                 "--out", out, "--no-progress"], outside, "the installed climb-eval")
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["episodes_done"] == 1 and doc["config"] == "paper" and doc["policy"] == "baseline"
    assert f"results in {out}" in done.stdout
