"""One climb-train run: the env, the model, checkpoints, and Ctrl-C handling (the CLI is `train.cli`).

`run_training` opens the run folder (refusing one that holds a run unless overwrite or
resume, locked against a second process), verifies a checkpoint before resuming, trains,
and writes every checkpoint as one transaction (`train.run_store`).
"""

from __future__ import annotations

import io
import pickle
import shutil
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
import yaml
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from climb_env.config.loading import to_plain_dict
from climb_env.config.schema import load_config
from climb_env.vec_env import ClimbVecEnv
from evaluation.interrupts import interrupts_at_safe_points, signals_held
from evaluation.policy_file import policy_bytes
from evaluation.run_folder import RunFolder
from train.callbacks import (EvalCallback, PeriodicCallback, RewardTermsCallback, SafePointCallback,
                             vecnormalize_of)
from train.checkpoint import policy_from_payload, policy_payload
from train.config import TrainConfig, train_config_yaml
from train.errors import CheckpointError, TrainInterrupted, interrupt_exit_code
from train.run_store import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    ENV_FILE,
    EVAL_FILE,
    MANIFEST_FILE,
    MODEL_FILE,
    POLICY_FILE,
    RUN_MARKERS,
    RUN_PRODUCTS,
    VECNORM_FILE,
    WALL_FILE,
    CurveLog,
    Manifest,
    restore_logs,
    verify_checkpoint,
    write_checkpoint,
)

_ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}


def _make_env(config: TrainConfig, vecnorm_bytes: bytes | None) -> VecEnv:
    venv: VecEnv = ClimbVecEnv(config.env(), config.n_envs)
    venv.seed(config.seed)
    # A first reset places the UAVs: a scenario with no room for them fails here, named.
    # Seeded again after it, so training starts from the same episodes as without it.
    venv.reset()
    venv.seed(config.seed)
    if vecnorm_bytes is not None:
        try:
            vecnorm = pickle.loads(vecnorm_bytes)
            vecnorm.set_venv(venv)
        except Exception as exc:  # unpickling and SB3's shape checks raise many types
            raise CheckpointError(f"cannot use {CHECKPOINT_DIR}/{VECNORM_FILE}: {type(exc).__name__}: {exc}") from None
        return vecnorm
    if config.normalize_obs or config.normalize_reward:
        return VecNormalize(venv, norm_obs=config.normalize_obs, norm_reward=config.normalize_reward,
                            gamma=config.gamma)
    return venv


def _new_model(config: TrainConfig, env: VecEnv, tb_dir: Path) -> Any:
    lr = _learning_rate(config)
    kwargs = dict(activation_fn=_ACTIVATIONS[config.activation])
    if config.algorithm == "ppo":
        kwargs.update(net_arch=dict(pi=list(config.net_arch), vf=list(config.net_arch)),
                      log_std_init=config.log_std_init)
        return PPO(
            "MlpPolicy", env, learning_rate=lr, n_steps=config.n_steps, batch_size=config.batch_size,
            n_epochs=config.n_epochs, gamma=config.gamma, gae_lambda=config.gae_lambda,
            clip_range=config.clip_range, ent_coef=config.ent_coef, vf_coef=config.vf_coef,
            max_grad_norm=config.max_grad_norm, policy_kwargs=kwargs, tensorboard_log=str(tb_dir),
            seed=config.seed, device=config.device, verbose=0,
        )
    s = config.sac
    kwargs.update(net_arch=list(config.net_arch))
    return SAC(
        "MlpPolicy", env, learning_rate=lr, buffer_size=s.buffer_size, learning_starts=s.learning_starts,
        batch_size=s.batch_size, tau=s.tau, gamma=config.gamma, train_freq=s.train_freq,
        gradient_steps=s.gradient_steps, policy_kwargs=kwargs, tensorboard_log=str(tb_dir),
        seed=config.seed, device=config.device, verbose=0,
    )


def _learning_rate(config: TrainConfig) -> Any:
    if config.lr_schedule == "linear":
        return lambda progress, base=config.learning_rate: base * progress  # noqa: E731
    return config.learning_rate


def _resumable(config: TrainConfig) -> dict[str, Any]:
    """Hyperparameters a resumed model takes from the (possibly --set) config, not from model.zip
    (SB3 rebuilds its rollout or replay buffer from them; what it cannot change: `train.resume`)."""
    common = {"learning_rate": _learning_rate(config), "gamma": config.gamma}
    if config.algorithm == "sac":
        s = config.sac
        return {**common, "buffer_size": s.buffer_size, "learning_starts": s.learning_starts,
                "batch_size": s.batch_size, "tau": s.tau, "train_freq": s.train_freq,
                "gradient_steps": s.gradient_steps}
    return {**common, "n_steps": config.n_steps, "n_epochs": config.n_epochs, "batch_size": config.batch_size,
            "gae_lambda": config.gae_lambda, "clip_range": config.clip_range, "ent_coef": config.ent_coef,
            "vf_coef": config.vf_coef, "max_grad_norm": config.max_grad_norm}


class Checkpointer:
    """Writes the run's config, model.zip, vecnormalize.pkl, policy.pt and the manifest as one transaction."""

    def __init__(self, run: RunFolder, checkpoint: RunFolder, config: TrainConfig, model: Any) -> None:
        self.run = run
        self.checkpoint = checkpoint
        self.config = config
        self.env_config = config.env()
        self.model = model
        self.config_files = config_files(config)
        self.saved_at: int | None = None  #: agent-steps of the last checkpoint written

    def __call__(self, timesteps: int) -> None:
        # An interrupt inside torch's zip writer surfaces as a RuntimeError about the file, not as
        # KeyboardInterrupt: serialise with signals held, so Ctrl-C arrives after, as itself.
        with signals_held():
            files = {**self.config_files, **self._serialised()}
        write_checkpoint(self.run, self.checkpoint, files, timesteps)
        self.saved_at = int(timesteps)

    def _serialised(self) -> dict[str, bytes]:
        buffer = io.BytesIO()
        self.model.save(buffer, exclude=["tensorboard_log"])
        files = {MODEL_FILE: buffer.getvalue()}
        vecnorm = vecnormalize_of(self.model.get_env())
        if vecnorm is not None:
            files[VECNORM_FILE] = pickle.dumps(vecnorm)
        files[POLICY_FILE] = policy_bytes(policy_payload(self.model, vecnorm, self.env_config,
                                                         self.config.activation))
        return files


def _current_policy(checkpointer: Checkpointer):
    """A deterministic act() of the model as it is now (via the standalone policy format)."""
    def make() -> Any:
        model = checkpointer.model
        vecnorm = vecnormalize_of(model.get_env())
        payload = policy_payload(model, vecnorm, checkpointer.env_config, checkpointer.config.activation)
        return policy_from_payload(payload, checkpointer.env_config).act
    return make


def config_files(config: TrainConfig) -> dict[str, bytes]:
    """config.yaml, env.yaml (the scenario before env_overrides) and a copy of its wall_file:
    what a run folder needs to resume from any directory."""
    env_config = load_config(config.env_config)
    env = to_plain_dict(env_config)
    files = {}
    if env_config.wall_file is not None:
        files[WALL_FILE] = Path(env_config.wall_file).read_bytes()
        env["wall_file"] = WALL_FILE
    files[ENV_FILE] = yaml.safe_dump(env, sort_keys=False).encode()
    files[CONFIG_FILE] = train_config_yaml(replace(config, env_config=ENV_FILE)).encode()
    return files


def _load_model(config: TrainConfig, env: VecEnv, model_bytes: bytes, manifest: Manifest) -> Any:
    algo = PPO if config.algorithm == "ppo" else SAC
    try:
        model = algo.load(io.BytesIO(model_bytes), env=env, device=config.device, custom_objects=_resumable(config))
    except Exception as exc:  # SB3 and torch raise many types for a file they cannot use
        raise CheckpointError(f"cannot use {CHECKPOINT_DIR}/{MODEL_FILE}: {type(exc).__name__}: {exc}") from None
    if int(model.num_timesteps) != manifest.timesteps:
        raise CheckpointError(
            f"{CHECKPOINT_DIR}/{MODEL_FILE} holds {model.num_timesteps} agent-steps, its manifest "
            f"{manifest.timesteps}: they are not one checkpoint"
        )
    return model


def _required_files(config: TrainConfig) -> tuple[str, ...]:
    needs_stats = config.normalize_obs or config.normalize_reward
    return (CONFIG_FILE, ENV_FILE, MODEL_FILE, POLICY_FILE, *((VECNORM_FILE,) if needs_stats else ()))


def train(config: TrainConfig, run: RunFolder, checkpoint: RunFolder,
          resume: tuple[Manifest, dict[str, bytes]] | None = None) -> dict[str, float]:
    """Run (or continue, from a verified checkpoint) training; returns {'timesteps', 'seconds',
    'agent_steps_per_s'}. Raises TrainInterrupted after saving a checkpoint on Ctrl-C / SIGTERM."""
    torch.set_num_threads(config.torch_threads)
    tb_dir = run.path / "tb"
    if resume is not None:
        manifest, contents = resume
        env = _make_env(config, contents.get(VECNORM_FILE))
        model = _load_model(config, env, contents[MODEL_FILE], manifest)
        model.tensorboard_log = str(tb_dir)
        dropped = restore_logs(run, manifest)
        print(f"resuming from {manifest.timesteps} agent-steps"
              + (f" ({dropped} log row(s) written after that checkpoint dropped)" if dropped else ""))
    else:
        model = _new_model(config, _make_env(config, None), tb_dir)
    for name, data in config_files(config).items():
        run.write_bytes(name, data)
    start = int(model.num_timesteps)
    checkpointer = Checkpointer(run, checkpoint, config, model)
    checkpointer.saved_at = start if resume is not None else None
    callbacks = [RewardTermsCallback(CurveLog(run))]
    # Evaluation before the checkpoint: an eval row at a checkpoint's timestep belongs to it.
    if config.eval.interval > 0:
        callbacks.append(EvalCallback(config.eval.interval, config.eval_env(), config.eval.episodes,
                                      _current_policy(checkpointer), run.path / EVAL_FILE, start))
    if config.checkpoint_interval > 0:
        callbacks.append(PeriodicCallback(config.checkpoint_interval, checkpointer, start))
    remaining = config.total_timesteps - start
    t0 = time.perf_counter()
    try:
        # Ctrl-C lands between env steps: inside numba's compiler or torch's writer it would come
        # out as a RuntimeError. The save on interrupt runs outside, under the usual handlers.
        with interrupts_at_safe_points() as check:
            if remaining > 0:
                model.learn(remaining, callback=CallbackList([SafePointCallback(check), *callbacks]),
                            reset_num_timesteps=resume is None, tb_log_name="run",
                            progress_bar=config.progress_bar)
            seconds = time.perf_counter() - t0
            checkpointer(int(model.num_timesteps))
    except KeyboardInterrupt as exc:
        raise _save_on_interrupt(checkpointer, run.path, exc) from None
    done = int(model.num_timesteps) - start
    return {"timesteps": float(model.num_timesteps), "seconds": seconds,
            "agent_steps_per_s": done / seconds if seconds > 0 else float("nan")}


def _save_on_interrupt(checkpointer: Checkpointer, run_dir: Path, exc: KeyboardInterrupt) -> TrainInterrupted:
    code = interrupt_exit_code(exc)
    timesteps = int(checkpointer.model.num_timesteps)
    try:
        checkpointer(timesteps)
    except KeyboardInterrupt:
        kept = (f"the checkpoint of {checkpointer.saved_at} agent-steps is kept" if checkpointer.saved_at is not None
                else "no checkpoint was saved")
        return TrainInterrupted(f"interrupted again while saving at {timesteps} agent-steps: {kept}", code)
    return TrainInterrupted(
        f"interrupted: checkpoint of {timesteps} agent-steps saved in {run_dir / CHECKPOINT_DIR}; "
        f"continue with --resume {run_dir}", code)


def run_training(config: TrainConfig, run_dir: Path, *, resume: bool = False, overwrite: bool = False) -> dict[str, float]:
    """Open `run_dir` as a run folder and train in it (see `train`)."""
    with RunFolder(run_dir, RUN_MARKERS, overwrite=overwrite, resume=resume, products=RUN_PRODUCTS) as run:
        if overwrite:
            shutil.rmtree(run_dir / "tb", ignore_errors=True)
        verified = verify_checkpoint(run_dir, _required_files(config)) if resume else None
        with RunFolder(run_dir / CHECKPOINT_DIR, (MANIFEST_FILE,), resume=resume) as checkpoint:
            return train(config, run, checkpoint, verified)
