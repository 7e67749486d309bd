"""`climb-train`: PPO (or SAC) with one policy shared by every UAV, on the env's native VecEnv.

    climb-train --config configs/train/ppo.yaml --out runs/ppo [--overwrite] [--set key=value ...]
    climb-train --resume runs/ppo [--set total_timesteps=...]

The run folder (layout in `train.run_store`) gets config.yaml, env.yaml (the scenario
itself, so the folder resumes from anywhere), TensorBoard logs (tb/), curve.csv, eval.csv
and checkpoint/. A folder holding a run is refused unless --overwrite (or --resume); a
second process on it fails at once. Every file is written atomically; a resume verifies
the checkpoint against its manifest and drops log rows past it. A resume must set
total_timesteps above the checkpoint's agent-steps and cannot change what its model was built
for (the env interface, the network: `train.resume`); both are refused before any file changes.
Ctrl-C (or SIGTERM) saves a checkpoint after the current env step and exits 130 (143); a second
one stops at once. Every expected failure (bad config or --set key, a damaged checkpoint, a full
disk, device cuda without a GPU) is one `climb-train: error: ...` line and exit 2.
"""

from __future__ import annotations

import os

# numba (OpenMP layer) and torch share 2 cores: OpenMP's default busy-wait makes each
# spin while the other works, slowing env steps ~4x. Must be set before either loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, Sequence  # noqa: E402

from climb_env.config.limits import StartPlacementError  # noqa: E402
from climb_env.config.loading import ConfigError  # noqa: E402
from evaluation.run_folder import RunFolderError  # noqa: E402
from train.errors import CheckpointError, TrainInterrupted, interrupt_exit_code  # noqa: E402

#: Failures of the input or the machine, reported as one error line (exit 2); anything else is a bug.
EXPECTED_ERRORS = (ConfigError, RunFolderError, CheckpointError, StartPlacementError, OSError)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="climb-train", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", help="training YAML (configs/train/ppo.yaml)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key (dotted: eval.interval=0, env_overrides.reward.separation=4)")
    p.add_argument("--out", help="run folder (new run)")
    p.add_argument("--overwrite", action="store_true", help="replace the run already in --out")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint")
    return p


def _read_config(args: argparse.Namespace) -> tuple[Any, Path]:
    """The TrainConfig (validated, a resume's against its checkpoint, the device resolved) and the
    run folder the arguments name; nothing on disk is changed."""
    import torch

    from train.config import load_train_config, resolve_device

    if args.resume:
        if args.out or args.overwrite or args.config:
            raise ConfigError("--resume DIR takes the run's own config: drop --out, --overwrite and --config")
        from train.resume import check_resume
        from train.run_store import CONFIG_FILE, ENV_FILE, resume_config_file, verify_checkpoint

        run_dir = Path(args.resume)
        # The checkpoint's config is read only once it is known whole (verified again under the lock).
        manifest, _ = verify_checkpoint(run_dir, (CONFIG_FILE, ENV_FILE))
        config = load_train_config(resume_config_file(run_dir), args.sets)
        check_resume(load_train_config(resume_config_file(run_dir), check_slots=False), config, manifest.timesteps)
    elif not args.out:
        raise ConfigError("--out DIR is required for a new run (or --resume DIR)")
    else:
        config, run_dir = load_train_config(args.config, args.sets), Path(args.out)
    return resolve_device(config, torch.cuda.is_available()), run_dir


def _check_fits(config: Any) -> None:
    """Refuse, before the run folder is opened, what building the envs would: a wall CSV that does
    not load (parsed as the core parses it), and arrays beyond the memory budget for n_envs
    environments (the core's) and eval.episodes (the held-out evaluation's record)."""
    from climb_env.config.limits import check_episode_length
    from climb_env.geometry.wall import Wall
    from evaluation.runner import check_record_memory

    env = config.env()
    checks = [(f"n_envs={config.n_envs}: ", lambda: check_episode_length(env, config.n_envs))]
    if config.eval.interval > 0:
        checks.append((f"eval.episodes={config.eval.episodes}: ",
                       lambda: check_record_memory(config.eval_env(), config.eval.episodes)))
    if env.wall_file is not None:
        checks.append(("", lambda: Wall.from_csv(env.wall_file, max_spacing=env.wall.e, resample=True)))
    if config.algorithm == "sac":
        checks.append((f"sac.buffer_size={config.sac.buffer_size}: ", lambda: _check_replay_buffer(config)))
    for culprit, check in checks:
        try:
            check()
        except ValueError as exc:
            raise ConfigError(f"{culprit}{exc}") from None


def _check_replay_buffer(config: Any) -> None:
    """SB3's replay buffer allocates its observations at once: buffer_size rows of float32 (4-byte)
    observations (and as many next observations), the buffer's largest arrays."""
    from climb_env.memory import over_budget
    from climb_env.sim.task import observation_slices

    obs_dim = observation_slices(config.env())["shs"].stop
    need = over_budget(config.sac.buffer_size * obs_dim * 4)
    if need is not None:
        raise ValueError(f"the replay buffer's observations ({obs_dim} floats a transition) {need}")


def _run(args: argparse.Namespace) -> dict[str, float]:
    # The training stack (torch, SB3, numba) loads here, inside main's handlers: a Ctrl-C
    # while it loads is one line too.
    from train.session import run_training

    config, run_dir = _read_config(args)
    _check_fits(config)
    if config.backend == "rllib":  # Ray is imported only for this backend
        from train import rllib_backend

        return rllib_backend.train(config, run_dir, resume=bool(args.resume), overwrite=args.overwrite)
    return run_training(config, run_dir, resume=bool(args.resume), overwrite=args.overwrite)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        stats = _run(args)
    except TrainInterrupted as exc:
        print(f"climb-train: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt as exc:
        print("climb-train: interrupted before training started: nothing new saved", file=sys.stderr)
        return interrupt_exit_code(exc)
    except EXPECTED_ERRORS as exc:
        print(f"climb-train: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    print(f"trained to {int(stats['timesteps'])} agent-steps in {stats['seconds']:.1f} s: "
          f"{stats['agent_steps_per_s']:.0f} agent-steps/s (collection + updates)")
    return 0


def _one_line(exc: BaseException) -> str:
    text = str(exc) if not isinstance(exc, OSError) or exc.filename is None else f"{exc.filename}: {exc.strerror}"
    return " ".join(text.split()) or type(exc).__name__


if __name__ == "__main__":
    raise SystemExit(main())
