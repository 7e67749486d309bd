"""climb-train end to end (tiny run, checkpoint, resume), load_policy and its errors, --set validation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from climb_env.config.schema import load_config
from climb_env.config.loading import ConfigError
from climb_env.env import ClimbParallelEnv
from train.checkpoint import CHECKPOINT_DIR, MODEL_FILE, POLICY_FILE, VECNORM_FILE, load_policy
from train.cli import main
from train.config import TrainConfig, load_train_config, train_config_yaml
from train.run_store import read_manifest
from climb_env.vec_env import ClimbVecEnv

TINY = [
    "n_envs=2", "n_steps=32", "batch_size=64", "n_epochs=1", "net_arch=[8]",
    "total_timesteps=640", "checkpoint_interval=320", "eval.interval=320", "eval.episodes=2",
    "eval.seconds=1.0", "eval.wall_pool_size=2", "progress_bar=false",
    "env_overrides.episode_seconds=2.0", "env_overrides.wall_pool_size=2",
    "env_overrides.wall.length=60.0",
]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One tiny run (640 agent-steps = 2 rollouts of 2 envs x 5 UAVs x 32 steps), then resumed to 1280."""
    out = tmp_path_factory.mktemp("run")
    assert main(["--config", "configs/train/ppo.yaml", "--out", str(out), *sum((["--set", s] for s in TINY), [])]) == 0
    first = read_manifest(out).timesteps
    (out / "first_timesteps").write_text(str(first))
    assert main(["--resume", str(out), "--set", "total_timesteps=1280", "--set", "learning_rate=0.0001",
                 "--set", "n_epochs=2"]) == 0
    return out


def test_run_writes_checkpoint_config_logs(run_dir: Path) -> None:
    ckpt = run_dir / CHECKPOINT_DIR
    for name in (MODEL_FILE, VECNORM_FILE, POLICY_FILE):
        assert (ckpt / name).stat().st_size > 0
    assert list((run_dir / "tb").rglob("events.out.tfevents.*"))
    saved = load_train_config(run_dir / "config.yaml")
    assert saved.n_envs == 2 and saved.net_arch == [8] and saved.total_timesteps == 1280
    assert saved.env_overrides["wall_pool_size"] == 2
    eval_rows = (run_dir / "eval.csv").read_text().splitlines()
    assert eval_rows[0].startswith("timesteps,") and len(eval_rows) >= 3
    # The policy file is small: the actor and the observation statistics only.
    assert (ckpt / POLICY_FILE).stat().st_size < 100_000


def test_resume_continues_timesteps(run_dir: Path) -> None:
    first = int(float((run_dir / "first_timesteps").read_text()))
    assert first == 640
    assert read_manifest(run_dir).timesteps == 1280
    model = PPO.load(str(run_dir / CHECKPOINT_DIR / MODEL_FILE), device="cpu")
    assert model.num_timesteps == 1280
    # --set on resume reaches the model (not the hyperparameters frozen in model.zip).
    assert model.learning_rate == pytest.approx(1e-4) and model.n_epochs == 2
    steps = [int(line.split(",")[0]) for line in (run_dir / "curve.csv").read_text().splitlines()[1:]]
    assert steps == sorted(steps) and steps[-1] == 1280


def test_loaded_policy_matches_sb3_predict(run_dir: Path) -> None:
    """The standalone actor gives SB3's deterministic action on VecNormalize-d observations."""
    config = load_train_config(run_dir / "config.yaml")
    venv = ClimbVecEnv(config.env(), 2)
    venv.seed(3)
    obs = venv.reset()
    vecnorm = VecNormalize.load(str(run_dir / CHECKPOINT_DIR / VECNORM_FILE), venv)
    model = PPO.load(str(run_dir / CHECKPOINT_DIR / MODEL_FILE), device="cpu")
    expected, _ = model.predict(vecnorm.normalize_obs(obs), deterministic=True)
    policy = load_policy(run_dir, config.env())
    np.testing.assert_allclose(policy.act(obs), np.clip(expected, -1, 1), atol=1e-5)


def test_policy_acts_on_parallel_env(run_dir: Path) -> None:
    policy = load_policy(run_dir / CHECKPOINT_DIR / POLICY_FILE)
    env = ClimbParallelEnv(policy.env_config)
    obs, _ = env.reset(seed=1)
    for _ in range(5):
        names = list(obs)
        actions = policy.act(np.stack([obs[a] for a in names]))
        assert actions.shape == (len(names), 4)
        assert np.all(np.abs(actions) <= 1.0)
        again = policy.act(np.stack([obs[a] for a in names]))
        np.testing.assert_array_equal(actions, again)  # deterministic
        obs, _, term, trunc, _ = env.step(dict(zip(names, actions)))
        if any(term.values()) or any(trunc.values()):
            break


def test_the_policy_file_records_the_training_env_interface(run_dir: Path) -> None:
    from evaluation.policy_file import read_interface
    from evaluation.policy_interface import interface_record

    config = load_train_config(run_dir / "config.yaml")
    assert read_interface(run_dir) == interface_record(config.env())


def test_policy_rejects_other_observation_size(run_dir: Path) -> None:
    trained = load_policy(run_dir).env_config
    other = load_config(trained, sensors__uav_rays=8)
    with pytest.raises(ValueError, match=r"uav_rays \(policy 16, scenario 8\)"):
        load_policy(run_dir, other)


def test_policy_rejects_other_action_type(run_dir: Path) -> None:
    other = load_config(load_policy(run_dir).env_config, action_type="velocity")
    with pytest.raises(ValueError, match="action_type 'waypoint'.*'velocity'"):
        load_policy(run_dir, other)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty"])
def test_policy_rejects_corrupt_file(run_dir: Path, tmp_path: Path, damage: str) -> None:
    good = (run_dir / CHECKPOINT_DIR / POLICY_FILE).read_bytes()
    data = {"garbage": b"not a policy" * 50, "truncated": good[: len(good) // 2], "empty": b""}[damage]
    bad = tmp_path / "policy.pt"
    bad.write_bytes(data)
    with pytest.raises(ValueError, match="not a readable policy file"):
        load_policy(bad)


def test_policy_rejects_other_torch_file(tmp_path: Path) -> None:
    path = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(ValueError, match="is not a climb-formation-policy/2"):
        load_policy(path)
    with pytest.raises(ValueError, match="does not exist"):
        load_policy(tmp_path / "missing.pt")


@pytest.mark.parametrize(
    ("option", "named"),
    [
        ("n_epochz=3", "n_epochz"),
        ("eval.intervall=5", "eval.intervall"),
        ("batch_size=-1", "batch_size"),
        ("gamma=abc", "gamma"),
        ("algorithm=a2c", "algorithm"),
        ("env_overrides.geometry.dcc=3", "geometry.dcc"),
        ("env_overrides.geometry.dc=-1", "geometry.dc"),
    ],
)
def test_bad_set_fails_before_training(tmp_path: Path, capsys: pytest.CaptureFixture, option: str, named: str) -> None:
    out = tmp_path / "never"
    assert main(["--config", "configs/train/ppo.yaml", "--out", str(out), "--set", option]) == 2
    assert named in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
        load_train_config("configs/train/ppo.yaml", [option])


def test_shipped_config_round_trips(tmp_path: Path) -> None:
    config = load_train_config("configs/train/ppo.yaml")
    assert config.env().action_type == "waypoint"
    assert config.eval_env().wall_seed_offset != config.env().wall_seed_offset
    (tmp_path / "config.yaml").write_text(train_config_yaml(config))
    assert load_train_config(tmp_path / "config.yaml") == config
    assert yaml.safe_load((tmp_path / "config.yaml").read_text())["algorithm"] == "ppo"
    assert TrainConfig().algorithm == "ppo"

