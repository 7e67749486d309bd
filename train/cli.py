"""`climb-train`: PPO (or SAC) with one policy shared by every UAV, on the env's native VecEnv.

    climb-train --config configs/train/ppo.yaml --out runs/ppo [--set key=value ...]
    climb-train --resume runs/ppo [--set total_timesteps=...]

The run directory gets config.yaml (the full resolved config), TensorBoard
logs (tb/), curve.csv (episode returns), eval.csv (held-out metrics) and
checkpoint/ (see `train.checkpoint`). A bad config or `--set` key fails
before anything is built, naming the key.
"""

from __future__ import annotations

import os

# numba (OpenMP layer) and torch share 2 cores: OpenMP's default busy-wait makes each
# spin while the other works, slowing env steps ~4x. Must be set before either loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import io  # noqa: E402
import pickle  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, Sequence  # noqa: E402

import torch  # noqa: E402
from stable_baselines3 import PPO, SAC  # noqa: E402
from stable_baselines3.common.callbacks import CallbackList  # noqa: E402
from stable_baselines3.common.vec_env import VecEnv, VecNormalize  # noqa: E402

from climb_env.config.loading import ConfigError  # noqa: E402
from train.callbacks import EvalCallback, PeriodicCallback, RewardTermsCallback, vecnormalize_of  # noqa: E402
from train.checkpoint import (  # noqa: E402
    CHECKPOINT_DIR,
    MODEL_FILE,
    POLICY_FILE,
    VECNORM_FILE,
    atomic_write_bytes,
    policy_from_payload,
    policy_payload,
    save_policy,
    write_state,
)
from train.config import TrainConfig, load_train_config, save_train_config  # noqa: E402
from climb_env.vec_env import ClimbVecEnv  # noqa: E402

_ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="climb-train", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", help="training YAML (configs/train/ppo.yaml)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key (dotted: eval.interval=0, env_overrides.reward.separation=4)")
    p.add_argument("--out", help="run directory (new run)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint")
    return p


def _make_env(config: TrainConfig, vecnorm_file: Path | None) -> VecEnv:
    venv: VecEnv = ClimbVecEnv(config.env(), config.n_envs)
    venv.seed(config.seed)
    if vecnorm_file is not None and vecnorm_file.exists():
        return VecNormalize.load(str(vecnorm_file), venv)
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
    """Hyperparameters a resumed model takes from the (possibly --set) config, not from model.zip."""
    common = {"learning_rate": _learning_rate(config), "gamma": config.gamma}
    if config.algorithm == "sac":
        return common
    return {**common, "n_epochs": config.n_epochs, "batch_size": config.batch_size,
            "gae_lambda": config.gae_lambda, "clip_range": config.clip_range, "ent_coef": config.ent_coef,
            "vf_coef": config.vf_coef, "max_grad_norm": config.max_grad_norm}


class Checkpointer:
    """Writes model.zip, vecnormalize.pkl, policy.pt and state.json, each atomically."""

    def __init__(self, run_dir: Path, config: TrainConfig) -> None:
        self.run_dir = run_dir
        self.dir = run_dir / CHECKPOINT_DIR
        self.dir.mkdir(parents=True, exist_ok=True)
        self.config = config
        self.env_config = config.env()
        self.model: Any = None

    def __call__(self, timesteps: int) -> None:
        buffer = io.BytesIO()
        self.model.save(buffer, exclude=["tensorboard_log"])
        atomic_write_bytes(self.dir / MODEL_FILE, buffer.getvalue())
        vecnorm = vecnormalize_of(self.model.get_env())
        if vecnorm is not None:
            atomic_write_bytes(self.dir / VECNORM_FILE, pickle.dumps(vecnorm))
        save_policy(self.dir / POLICY_FILE,
                    policy_payload(self.model, vecnorm, self.env_config, self.config.activation))
        write_state(self.run_dir, timesteps)


def _current_policy(checkpointer: Checkpointer):
    """A deterministic act() of the model as it is now (via the standalone policy format)."""
    def make() -> Any:
        model = checkpointer.model
        vecnorm = vecnormalize_of(model.get_env())
        payload = policy_payload(model, vecnorm, checkpointer.env_config, checkpointer.config.activation)
        return policy_from_payload(payload, checkpointer.env_config).act
    return make


def train(config: TrainConfig, run_dir: Path, resume: bool = False) -> dict[str, float]:
    """Run (or continue) training; returns {'timesteps', 'seconds', 'agent_steps_per_s'}."""
    torch.set_num_threads(config.torch_threads)
    run_dir.mkdir(parents=True, exist_ok=True)
    save_train_config(config, run_dir / "config.yaml")
    ckpt_dir = run_dir / CHECKPOINT_DIR
    env = _make_env(config, ckpt_dir / VECNORM_FILE if resume else None)
    tb_dir = run_dir / "tb"
    model_file = ckpt_dir / MODEL_FILE
    if resume:
        algo = PPO if config.algorithm == "ppo" else SAC
        model = algo.load(str(model_file), env=env, device=config.device, custom_objects=_resumable(config))
        model.tensorboard_log = str(tb_dir)
    else:
        model = _new_model(config, env, tb_dir)
    start = int(model.num_timesteps)
    checkpointer = Checkpointer(run_dir, config)
    checkpointer.model = model
    callbacks = [RewardTermsCallback(run_dir / "curve.csv")]
    if config.checkpoint_interval > 0:
        callbacks.append(PeriodicCallback(config.checkpoint_interval, checkpointer, start))
    if config.eval.interval > 0:
        callbacks.append(EvalCallback(config.eval.interval, config.eval_env(), config.eval.episodes,
                                      _current_policy(checkpointer), run_dir / "eval.csv", start))
    remaining = config.total_timesteps - start
    t0 = time.perf_counter()
    if remaining > 0:
        model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=not resume,
                    tb_log_name="run", progress_bar=config.progress_bar)
    seconds = time.perf_counter() - t0
    checkpointer(int(model.num_timesteps))
    done = int(model.num_timesteps) - start
    return {"timesteps": float(model.num_timesteps), "seconds": seconds,
            "agent_steps_per_s": done / seconds if seconds > 0 else float("nan")}


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.resume:
            run_dir = Path(args.resume)
            saved = run_dir / "config.yaml"
            if not saved.is_file() or not (run_dir / CHECKPOINT_DIR / MODEL_FILE).is_file():
                raise ConfigError(f"--resume {run_dir}: no config.yaml or {CHECKPOINT_DIR}/{MODEL_FILE} there")
            config = load_train_config(saved, args.sets)
        else:
            if not args.out:
                raise ConfigError("--out DIR is required for a new run (or --resume DIR)")
            run_dir = Path(args.out)
            config = load_train_config(args.config, args.sets)
    except ConfigError as exc:
        print(f"climb-train: error: {exc}", file=sys.stderr)
        return 2
    if config.backend == "rllib":  # Ray is imported only for this backend
        from train import rllib_backend

        return rllib_backend.main(config, run_dir, resume=bool(args.resume))
    stats = train(config, run_dir, resume=bool(args.resume))
    print(f"trained to {int(stats['timesteps'])} agent-steps in {stats['seconds']:.1f} s: "
          f"{stats['agent_steps_per_s']:.0f} agent-steps/s (collection + updates)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
