"""The training run's settings: one validated dataclass, read from YAML with `--set` overrides.

Every hyperparameter of a run lives here (and in `configs/train/*.yaml`);
the run's full, resolved config is saved as `config.yaml` beside its
checkpoints, so `--resume` and `load_policy` see exactly what was trained.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, Mapping

import yaml

from climb_env.config.schema import EnvConfig, load_config
from climb_env.config.loading import (
    ConfigError,
    load_dataclass,
    merge_overrides,
    parse_set_option,
    read_yaml,
    to_plain_dict,
)

#: Held-out walls: seeds far beyond any training pool.
HELD_OUT_WALL_OFFSET = 1_000_000


@dataclass(frozen=True)
class EvalSettings:
    """Periodic evaluation on held-out walls."""

    interval: int = 2_000_000  #: agent-steps between evaluations (0: never)
    episodes: int = 8  #: episodes per evaluation (run in parallel, one environment each)
    wall_pool_size: int = 64  #: held-out walls drawn from this many seeds
    wall_seed_offset: int = HELD_OUT_WALL_OFFSET  #: the held-out walls' seed offset
    seconds: float | None = None  #: episode length for evaluation; None = the env's

    def __post_init__(self) -> None:
        if self.interval < 0:
            raise ValueError(f"eval.interval must be >= 0, got {self.interval}")
        if self.episodes < 1:
            raise ValueError(f"eval.episodes must be >= 1, got {self.episodes}")
        if self.wall_pool_size < 0:
            raise ValueError(f"eval.wall_pool_size must be >= 0, got {self.wall_pool_size}")
        if self.seconds is not None and not (math.isfinite(self.seconds) and self.seconds > 0):
            raise ValueError(f"eval.seconds must be > 0, got {self.seconds}")


@dataclass(frozen=True)
class SacSettings:
    """Only read when algorithm is sac."""

    buffer_size: int = 1_000_000  #: transitions, shared by the n_envs * n_agents slots
    learning_starts: int = 10_000  #: agent-steps collected before the first update
    batch_size: int = 1024
    tau: float = 0.005  #: soft update rate of the target networks
    train_freq: int = 1  #: env steps between updates
    gradient_steps: int = 1  #: updates after each collection; -1: one per env step collected

    def __post_init__(self) -> None:
        for name, low in (("buffer_size", 1), ("learning_starts", 0), ("batch_size", 1), ("train_freq", 1)):
            if getattr(self, name) < low:
                raise ValueError(f"sac.{name} must be >= {low}, got {getattr(self, name)}")
        if not 0 < self.tau <= 1:
            raise ValueError(f"sac.tau must be in (0, 1], got {self.tau}")
        if self.gradient_steps < 1 and self.gradient_steps != -1:
            raise ValueError(f"sac.gradient_steps must be >= 1, or -1 (one per env step collected), "
                             f"got {self.gradient_steps}")


@dataclass(frozen=True)
class RllibSettings:
    """Only read when backend is rllib (`train.rllib_backend`)."""

    ray_address: str | None = None  #: None: start a local Ray; "host:port" or "ray://host:port": join it
    num_env_runners: int = 1  #: sampling actors (0: sample in the driver)
    envs_per_env_runner: int = 1
    train_batch_size: int = 4000  #: env steps per iteration (x n_agents agent-steps)
    minibatch_size: int = 1000  #: a slice of train_batch_size (same units), one SGD step each
    num_cpus: int | None = None  #: CPUs of a local Ray (None: all); ignored when joining a cluster

    def __post_init__(self) -> None:
        for name in ("num_env_runners", "envs_per_env_runner", "train_batch_size", "minibatch_size"):
            low = 0 if name == "num_env_runners" else 1
            if getattr(self, name) < low:
                raise ValueError(f"rllib.{name} must be >= {low}, got {getattr(self, name)}")
        if self.minibatch_size > self.train_batch_size:
            raise ValueError(f"rllib.minibatch_size ({self.minibatch_size}) must be <= rllib.train_batch_size "
                             f"({self.train_batch_size})")
        if self.ray_address is not None and not self.ray_address.strip():
            raise ValueError("rllib.ray_address must be a cluster address or null, got an empty string")


@dataclass(frozen=True)
class TrainConfig:
    """One training run (PPO by default, SAC as an option), one policy shared by all UAVs."""

    env_config: str = "paper"  #: a packaged scenario's name, or a scenario YAML (relative to the working directory)
    env_overrides: dict = field(default_factory=dict)  #: dotted or nested env keys, e.g. {"reward.separation": 4}
    backend: Literal["sb3", "rllib"] = "sb3"  #: rllib: `train.rllib_backend` (PPO only, `rllib:` settings)
    algorithm: Literal["ppo", "sac"] = "ppo"
    n_envs: int = 128  #: environments; the VecEnv has n_envs * n_agents slots
    total_timesteps: int = 20_000_000  #: agent-steps (SB3 counts one per slot per step)
    learning_rate: float = 3e-4
    lr_schedule: Literal["constant", "linear"] = "constant"
    n_steps: int = 64  #: rollout length per slot (PPO)
    batch_size: int = 8192  #: minibatch (PPO)
    n_epochs: int = 4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = -0.5
    net_arch: list[int] = field(default_factory=lambda: [64, 64])
    activation: Literal["tanh", "relu"] = "tanh"
    normalize_obs: bool = True  #: VecNormalize on observations (stats saved with checkpoints)
    normalize_reward: bool = True  #: VecNormalize on rewards (training only)
    seed: int = 0
    checkpoint_interval: int = 1_000_000  #: agent-steps between checkpoints
    device: Literal["cpu", "cuda", "auto"] = "cpu"  #: auto: cuda if torch sees one, else cpu (saved as what ran)
    torch_threads: int = 2
    progress_bar: bool = True
    eval: EvalSettings = field(default_factory=EvalSettings)
    sac: SacSettings = field(default_factory=SacSettings)
    rllib: RllibSettings = field(default_factory=RllibSettings)

    def __post_init__(self) -> None:
        for name in ("n_envs", "total_timesteps", "n_steps", "batch_size", "n_epochs", "torch_threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("learning_rate", "clip_range"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value}")
        for name in ("gamma", "gae_lambda"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)}")
        for name in ("ent_coef", "vf_coef", "max_grad_norm"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.net_arch or any(w < 1 for w in self.net_arch):
            raise ValueError(f"net_arch must be a non-empty list of positive widths, got {self.net_arch}")
        if self.backend == "rllib" and self.algorithm != "ppo":
            raise ValueError(f"backend rllib trains ppo only, got algorithm {self.algorithm!r}")
        if self.checkpoint_interval < 0:
            raise ValueError(f"checkpoint_interval must be >= 0, got {self.checkpoint_interval}")
        if self.algorithm == "ppo" and self.batch_size < 2:
            # SB3 asserts it (its issue 440): one sample has no spread to normalise the advantages by.
            raise ValueError(f"batch_size must be >= 2 for ppo, got {self.batch_size}: PPO normalises the "
                             f"advantages over each minibatch, which needs two samples")

    def env(self) -> EnvConfig:
        """The training scenario: `env_config` with `env_overrides` (errors name the env key)."""
        return load_config(self.env_config, **_flat(self.env_overrides))

    def eval_env(self) -> EnvConfig:
        """The evaluation scenario: the training one on held-out walls."""
        extra: dict[str, Any] = {
            "wall_pool_size": self.eval.wall_pool_size,
            "wall_seed_offset": self.eval.wall_seed_offset,
        }
        if self.eval.seconds is not None:
            extra["episode_seconds"] = self.eval.seconds
        return load_config(self.env(), **extra)


def _flat(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Env overrides as `load_config` keywords (dots become '__')."""
    return {str(k).replace(".", "__"): v for k, v in overrides.items()}


def load_train_config(path: str | Path | None, sets: list[str] | tuple[str, ...] = (), *,
                      check_slots: bool = True) -> TrainConfig:
    """A validated `TrainConfig` from YAML plus `--set key=value` options.

    Keys under `env_overrides.` are checked against the scenario (`EnvConfig`),
    so an unknown or bad key, train or env, raises `ConfigError` naming it
    before anything is built. A relative `env_config` that names a file beside
    the YAML (a run folder's `env.yaml`) is read from there, from any working
    directory; otherwise it is a scenario name or a path from the working directory.
    `check_slots=False` skips `check_sizes_against_slots` (a checkpoint's config as it was trained).
    """
    data = read_yaml(path) if path is not None else {}
    source = str(path) if path is not None else "<defaults>"
    env_config = data.get("env_config")
    if path is not None and isinstance(env_config, str) and not Path(env_config).is_absolute():
        beside = Path(path).resolve().parent / env_config
        if beside.is_file():
            data["env_config"] = str(beside)
    overrides: dict[str, Any] = {}
    env_sets: dict[str, Any] = {}
    for text in sets:
        key, value = parse_set_option(text)
        if key.startswith("env_overrides."):
            env_sets[key[len("env_overrides."):]] = value
        else:
            overrides[key] = value
    if overrides:
        data = merge_overrides(data, overrides)
        source += " (with --set)"
    if env_sets:
        # Env keys stay flat dotted strings inside env_overrides (the env config validates them).
        base = dict(data.get("env_overrides") or {})
        base.update(env_sets)
        data["env_overrides"] = base
    config = load_dataclass(TrainConfig, data, source)
    try:
        config.eval_env()
    except ConfigError as exc:
        raise ConfigError(f"{source}: env_overrides: {exc}") from exc
    try:
        if check_slots:
            check_sizes_against_slots(config, config.env().n_agents)
    except ValueError as exc:
        raise ConfigError(f"{source}: {exc}") from exc
    return config


def check_sizes_against_slots(config: TrainConfig, n_agents: int) -> None:
    """Refuse the sizes SB3 would bend without a word, given the VecEnv's n_envs * n_agents slots.

    PPO cuts a rollout of n_steps * slots agent-steps into minibatches of batch_size; one that does
    not divide it gives each epoch a short last minibatch (SB3 only warns). SAC keeps
    buffer_size // slots steps per slot, at least one, and does not update before learning_starts.
    Raises ValueError naming the key.
    """
    if config.backend != "sb3":
        return
    slots = config.n_envs * n_agents
    if config.algorithm == "ppo":
        rollout = config.n_steps * slots
        if rollout % config.batch_size:
            bent = (f"train on minibatches of {rollout}" if config.batch_size > rollout else
                    f"train each epoch's last minibatch on the {rollout % config.batch_size} left over")
            raise ValueError(
                f"batch_size ({config.batch_size}) must divide the PPO rollout of n_steps * n_envs * n_agents = "
                f"{config.n_steps} * {config.n_envs} * {n_agents} = {rollout} agent-steps (SB3 would {bent})")
        return
    sac = config.sac
    if sac.buffer_size < slots:
        raise ValueError(f"sac.buffer_size ({sac.buffer_size}) must hold one step of each of the n_envs * n_agents "
                         f"= {slots} slots (SB3 would keep {slots})")
    if sac.learning_starts >= config.total_timesteps:
        raise ValueError(f"sac.learning_starts ({sac.learning_starts}) must be below total_timesteps "
                         f"({config.total_timesteps}): SAC would never update the policy")



def resolve_device(config: TrainConfig, cuda_available: bool) -> TrainConfig:
    """The config with the device that will run: `auto` becomes cuda or cpu as SB3 picks it
    (cuda if torch sees one), so config.yaml records what ran; `cuda` without one is refused."""
    if config.device == "cuda" and not cuda_available:
        raise ConfigError("device: cuda, but torch finds no CUDA device on this machine "
                          "(torch.cuda.is_available() is False): set device to cpu or auto")
    if config.device == "auto":
        return replace(config, device="cuda" if cuda_available else "cpu")
    return config


def train_config_yaml(config: TrainConfig) -> str:
    """The run's full config (every key, resolved) as YAML text."""
    return yaml.safe_dump(to_plain_dict(config), sort_keys=False)
