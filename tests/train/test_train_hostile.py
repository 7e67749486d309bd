"""Hostile climb-train settings (issue 25, cases 12, 14-16 and the resume after a changed UAV count).

Each is one command, as a user would type it: one `climb-train: error: ...` line naming the
culprit, exit 2, and nothing saved changed (a byte snapshot of the run folder, config.yaml and
the checkpoint included); or, where the setting is legitimate, the run records what ran.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import replace
from pathlib import Path

import pytest
import yaml
from stable_baselines3 import PPO

from climb_env.config.loading import ConfigError
from evaluation.policy_file import interface
from tests.train.test_train_faults import ROOT, new_run, one_error_line, snapshot
from train.checkpoint import CHECKPOINT_DIR, MODEL_FILE
from train.cli import main
from train.config import TrainConfig, check_sizes_against_slots, resolve_device
from train.resume import INTERFACE_KEYS, check_resume, env_interface_changes
from train.run_store import read_manifest

#: The tiny run's VecEnv: 2 envs x 5 UAVs, 32 steps a rollout.
SLOTS, ROLLOUT = 10, 320


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny run of 640 agent-steps, checkpointed at 320 and 640, no evaluation."""
    out = tmp_path_factory.mktemp("hostile") / "run"
    assert main(new_run(out, "eval.interval=0")) == 0
    return out


@pytest.fixture
def run_copy(finished_run: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(finished_run, copy)
    return copy


def refused(capsys: pytest.CaptureFixture, argv: list[str], pattern: str) -> str:
    """Run climb-train, expect exit 2 and one error line matching `pattern`."""
    assert main(argv) == 2
    line = one_error_line(capsys)
    assert line.startswith("climb-train: error: ") and re.search(pattern, line), line
    return line


# ------------------------------------------------------------------ 12, 14: sizes SB3 asserts on or bends
@pytest.mark.parametrize(
    ("options", "pattern"),
    [(["batch_size=1"], r"batch_size must be >= 2 for ppo, got 1: PPO normalises the advantages over each "
                        r"minibatch, which needs two samples"),
     (["batch_size=48"], r"batch_size \(48\) must divide the PPO rollout of n_steps \* n_envs \* n_agents = "
                         r"32 \* 2 \* 5 = 320 agent-steps \(SB3 would train each epoch's last minibatch on the 32 "
                         r"left over\)"),
     (["batch_size=640"], r"batch_size \(640\) must divide .* = 320 agent-steps \(SB3 would train on minibatches of 320\)"),
     (["n_envs=3"], r"batch_size \(64\) must divide .* 32 \* 3 \* 5 = 480 agent-steps .* on the 32 left over"),
     (["algorithm=sac", "sac.batch_size=0"], r"sac\.batch_size must be >= 1, got 0"),
     (["algorithm=sac", "sac.buffer_size=-5"], r"sac\.buffer_size must be >= 1, got -5"),
     (["algorithm=sac", "sac.learning_starts=-1"], r"sac\.learning_starts must be >= 0, got -1"),
     (["algorithm=sac", "sac.train_freq=0"], r"sac\.train_freq must be >= 1, got 0"),
     (["algorithm=sac", "sac.tau=0"], r"sac\.tau must be in \(0, 1\], got 0\.0"),
     (["algorithm=sac", "sac.tau=1.5"], r"sac\.tau must be in \(0, 1\], got 1\.5"),
     (["algorithm=sac", "sac.gradient_steps=0"], r"sac\.gradient_steps must be >= 1, or -1 .*, got 0"),
     (["algorithm=sac", "sac.buffer_size=9"], r"sac\.buffer_size \(9\) must hold one step of each of the "
                                              r"n_envs \* n_agents = 10 slots"),
     (["algorithm=sac", "sac.learning_starts=640"], r"sac\.learning_starts \(640\) must be below total_timesteps "
                                                    r"\(640\): SAC would never update the policy")],
)
def test_bad_sizes_are_refused_before_the_folder(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                  options: list[str], pattern: str) -> None:
    out = tmp_path / "never"
    refused(capsys, new_run(out, *options), pattern)
    assert not out.exists()


def test_a_replay_buffer_beyond_the_memory_budget_is_refused_before_the_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    """SB3 allocates buffer_size float32 observations at once: on a 1 GiB budget, one transition
    more than budget / (4 obs_dim) is refused naming the key, before any folder exists."""
    import climb_env.memory as memory
    from climb_env.sim.task import observation_slices
    from train.config import load_train_config

    monkeypatch.setattr(memory, "array_budget_bytes", lambda: 2**30)
    obs_dim = observation_slices(load_train_config(ROOT / "configs/train/ppo.yaml").env())["shs"].stop
    too_many = 2**30 // (4 * obs_dim) + 1
    out = tmp_path / "never"
    refused(capsys, new_run(out, "algorithm=sac", "sac.learning_starts=100", f"sac.buffer_size={too_many}"),
            rf"sac\.buffer_size={too_many}: the replay buffer's observations \({obs_dim} floats a "
            r"transition\) would need 1 GiB, more than the per-array memory budget of 1 GiB")
    assert not out.exists()


def test_sizes_that_fit_the_slots_pass_and_the_ppo_bound_is_divisibility() -> None:
    """Independent of the messages: every batch_size in 2..rollout passes iff it divides the rollout."""
    for batch in range(2, 2 * ROLLOUT):
        config = TrainConfig(n_envs=2, n_steps=32, batch_size=batch)
        if ROLLOUT % batch == 0:
            check_sizes_against_slots(config, 5)
        else:
            with pytest.raises(ValueError, match="must divide the PPO rollout"):
                check_sizes_against_slots(config, 5)
    sac = TrainConfig(n_envs=2, algorithm="sac", total_timesteps=641, batch_size=1)
    check_sizes_against_slots(replace(sac, sac=replace(sac.sac, buffer_size=SLOTS, learning_starts=640)), 5)
    # The rllib backend has its own sizes (rllib.*): PPO's are not read.
    check_sizes_against_slots(TrainConfig(backend="rllib", n_envs=3), 5)


def test_a_valid_sac_run_trains_and_records_its_settings(tmp_path: Path) -> None:
    out = tmp_path / "sac"
    assert main(new_run(out, "algorithm=sac", "sac.buffer_size=1000", "sac.learning_starts=100",
                        "sac.batch_size=32", "total_timesteps=320", "eval.interval=0")) == 0
    saved = yaml.safe_load((out / "config.yaml").read_text())["sac"]
    assert saved["buffer_size"] == 1000 and saved["batch_size"] == 32 and saved["learning_starts"] == 100
    assert read_manifest(out).timesteps >= 320


# ------------------------------------------------------------------ 15: the device
def test_cuda_without_a_gpu_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("torch.cuda.is_available", lambda: False)
    out = tmp_path / "never"
    refused(capsys, new_run(out, "device=cuda"),
            r"error: device: cuda, but torch finds no CUDA device on this machine \(torch\.cuda\.is_available\(\) "
            r"is False\): set device to cpu or auto$")
    assert not out.exists()


def test_auto_records_the_device_that_ran(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("torch.cuda.is_available", lambda: False)
    out = tmp_path / "auto"
    assert main(new_run(out, "device=auto", "total_timesteps=320", "eval.interval=0")) == 0
    for config in (out / "config.yaml", out / CHECKPOINT_DIR / "config.yaml"):
        assert yaml.safe_load(config.read_text())["device"] == "cpu"
    assert PPO.load(out / CHECKPOINT_DIR / MODEL_FILE).device.type == "cpu"


@pytest.mark.parametrize(("asked", "cuda", "runs"),
                         [("auto", True, "cuda"), ("auto", False, "cpu"), ("cuda", True, "cuda"),
                          ("cpu", True, "cpu"), ("cpu", False, "cpu")])
def test_resolve_device(asked: str, cuda: bool, runs: str) -> None:
    assert resolve_device(TrainConfig(device=asked), cuda).device == runs


# ------------------------------------------------------------------ 16: a resume with nothing to train
@pytest.mark.parametrize(("options", "total"), [(["--set", "total_timesteps=100"], 100), ([], 640),
                                                (["--set", "total_timesteps=640"], 640)])
def test_resume_not_past_the_checkpoint_is_refused_and_changes_nothing(
        run_copy: Path, capsys: pytest.CaptureFixture, options: list[str], total: int) -> None:
    before = snapshot(run_copy)
    refused(capsys, ["--resume", str(run_copy), *options],
            rf"error: --resume: total_timesteps \({total}\) is not above the 640 agent-steps the checkpoint holds: "
            rf"nothing to train \(set total_timesteps above 640\)$")
    assert snapshot(run_copy) == before  # config.yaml and the checkpoint, byte for byte


# ------------------------------------------------------------------ a resume that changes what the model was built for
@pytest.mark.parametrize(
    ("option", "named"),
    [("env_overrides.n_agents=3", "env_overrides.n_agents (5 in the checkpoint, 3 now)"),
     ("env_overrides.sensors.uav_rays=8", "env_overrides.sensors.uav_rays (16 in the checkpoint, 8 now)"),
     ("env_overrides.action_type=velocity", "env_overrides.action_type ('waypoint' in the checkpoint, 'velocity' now)"),
     ("net_arch=[16]", "net_arch ([8] in the checkpoint, [16] now)"),
     ("normalize_obs=false", "normalize_obs (True in the checkpoint, False now)"),
     ("algorithm=sac", "algorithm ('ppo' in the checkpoint, 'sac' now)")],
)
def test_resume_changing_the_models_interface_is_refused_naming_the_setting(
        run_copy: Path, capsys: pytest.CaptureFixture, option: str, named: str) -> None:
    before = snapshot(run_copy)
    # sac.learning_starts=0: the SAC settings themselves pass, so the change of algorithm is the culprit.
    line = refused(capsys, ["--resume", str(run_copy), "--set", "total_timesteps=960", "--set", "sac.learning_starts=0",
                            "--set", option],
                   "--resume cannot change what the checkpoint's model was built for: ")
    assert line.endswith(f"built for: {named} (drop the --set, or start a new run)")
    assert snapshot(run_copy) == before


def test_resume_applies_a_new_rollout_length_and_records_it(run_copy: Path) -> None:
    assert main(["--resume", str(run_copy), "--set", "total_timesteps=960", "--set", "n_steps=16",
                 "--set", "n_envs=4"]) == 0
    model = PPO.load(run_copy / CHECKPOINT_DIR / MODEL_FILE)
    assert (model.n_steps, model.n_envs) == (16, 4 * 5)  # what config.yaml says ran
    saved = yaml.safe_load((run_copy / "config.yaml").read_text())
    assert (saved["n_steps"], saved["n_envs"]) == (16, 4)
    assert read_manifest(run_copy).timesteps == 960


def test_a_changed_reward_weight_is_not_an_interface_change() -> None:
    base = TrainConfig(env_overrides={"n_agents": 5})
    assert env_interface_changes(base, replace(base, env_overrides={"n_agents": 5, "reward.separation": 9.0})) == []
    with pytest.raises(ConfigError, match=r"env_overrides\.n_agents \(5 in the checkpoint, 4 now\)"):
        check_resume(base, replace(base, env_overrides={"n_agents": 4}, total_timesteps=10**9), 0)


@pytest.mark.parametrize(("setting", "value"), [("n_agents", 3), ("sensors.uav_rays", 8), ("sensors.climber_rays", 4),
                                              ("observation.include_shs", True), ("action_type", "velocity")])
def test_each_interface_setting_is_named_by_its_env_key(setting: str, value: object) -> None:
    base = TrainConfig()
    changes = env_interface_changes(base, replace(base, env_overrides={setting: value}))
    assert len(changes) == 1 and changes[0].startswith(f"env_overrides.{setting} (") and changes[0].endswith(
        f" in the checkpoint, {value!r} now)"), changes
    # And every entry of the policy's interface is covered (obs_dim follows from them).
    assert set(interface(base.env())) - {"obs_dim"} == set(INTERFACE_KEYS)
