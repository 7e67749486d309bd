"""`climb-train` on RLlib: PPO with one policy shared by the UAVs, on a local Ray or an existing cluster.

    climb-train --config configs/train/rllib_ppo.yaml --out runs/rllib [--set rllib.ray_address=HEAD:6379]

`rllib.ray_address` unset starts a local Ray on this machine (loopback only);
set, it joins that cluster, whose env runners may sit on other machines (each
needs climb-formation installed). Each env runner steps one batched core of
`rllib.envs_per_env_runner` environments (`climb_env.slot_vector_env`, one slot
per UAV, one module shared by the UAVs). The run directory gets config.yaml,
curve.csv (one row per iteration) and checkpoint/policy.pt in the
standalone format `climb-eval --policy` reads (`train.checkpoint`).
"""

from __future__ import annotations

import csv
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import torch

from climb_env.config.loading import ConfigError, to_plain_dict
from climb_env.config.schema import EnvConfig
from climb_env.sim.core import ACTION_DIM
from climb_env.threads import IDLE_THREADS_SLEEP
from evaluation.policy_file import CHECKPOINT_DIR, POLICY_FILE, build_payload, save_policy
from evaluation.run_folder import RunFolder
from train.config import RllibSettings, TrainConfig, train_config_yaml

#: Seconds to wait for a TCP answer from a cluster address before calling it unreachable.
CONNECT_TIMEOUT_S = 5.0
#: Ray's switch for clusters spanning machines; "0" keeps a local Ray on the loopback interface.
SINGLE_MACHINE_VARIABLE = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
#: Each env runner reserves one CPU (RLlib's num_cpus_per_env_runner): its numba kernels get one thread, not
#: one per core of its machine, so that runners sharing a machine do not oversubscribe it.
RUNNER_THREADS = {"NUMBA_NUM_THREADS": "1"}
CURVE_COLUMNS = ("iteration", "agent_steps", "env_steps", "episode_return_mean", "seconds")


class RayUnavailable(ConfigError):
    """Ray cannot serve this run: an unsupported version, or a cluster that cannot be reached."""


def check_reachable(address: str) -> None:
    """Raise RayUnavailable naming `address` if nothing answers at its host:port ("auto" is left to Ray)."""
    if address == "auto":
        return
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or port is None:
        raise ConfigError(f"rllib.ray_address {address!r}: expected host:port, ray://host:port or auto")
    try:
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise RayUnavailable(f"rllib.ray_address: Ray cluster at {address} cannot be reached ({exc})") from None


def _single_machine_ray() -> None:
    """Make a local Ray listen on the loopback interface only.

    On Linux Ray binds its gRPC servers to every interface and swaps a loopback
    `_node_ip_address` for the reachable IP; its single-machine mode (the macOS
    default, switched by this variable) keeps them on 127.0.0.1. The variable
    reaches Ray's processes; the constant is read at Ray's import, hence both.
    """
    os.environ[SINGLE_MACHINE_VARIABLE] = "0"
    constants = sys.modules.get("ray._private.ray_constants")
    if constants is not None:
        constants.ENABLE_RAY_CLUSTER = False


def connect(settings: RllibSettings) -> bool:
    """Start a local Ray or join `settings.ray_address`; True if this call started Ray (then shut it down)."""
    if settings.ray_address is None:
        _single_machine_ray()
    try:
        from climb_env.rllib import import_ray

        ray = import_ray()  # refuses an unsupported Ray version, naming the supported range
    except (ImportError, RuntimeError) as exc:
        raise RayUnavailable(str(exc)) from None
    if ray.is_initialized():
        return False
    # Workers get the thread settings explicitly: on a cluster they do not inherit this process's environment.
    runtime_env = {"env_vars": {**IDLE_THREADS_SLEEP, **RUNNER_THREADS}}
    if settings.ray_address is None:
        ray.init(address="local", num_cpus=settings.num_cpus, include_dashboard=False, runtime_env=runtime_env,
                 log_to_driver=False)
        return True
    check_reachable(settings.ray_address)
    try:
        ray.init(address=settings.ray_address, runtime_env=runtime_env, log_to_driver=False)
    except ConnectionError as exc:
        raise RayUnavailable(f"rllib.ray_address: Ray cluster at {settings.ray_address} cannot be joined ({exc})") from None
    return True


def build_algorithm(config: TrainConfig) -> Any:
    """The RLlib PPO algorithm (new API stack) of a TrainConfig.

    Each env runner steps one batched core of `rllib.envs_per_env_runner` environments through
    `climb_env.rllib.make_slot_env` (one slot per UAV: RLlib's single-agent runner, one module
    shared by the UAVs); RLlib counts its batch sizes in slots, hence the factor n_agents.
    """
    import climb_env.rllib as adapter
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    adapter.register_slots()
    r, env_config = config.rllib, config.env()
    n_agents = env_config.n_agents
    model = DefaultModelConfig(fcnet_hiddens=list(config.net_arch), fcnet_activation=config.activation,
                               vf_share_layers=False)
    ppo = (
        PPOConfig()
        .environment(adapter.SLOTS_ENV_NAME, env_config={"config": to_plain_dict(env_config)})
        .rl_module(rl_module_spec=RLModuleSpec(model_config=model))
        .env_runners(num_env_runners=r.num_env_runners, rollout_fragment_length="auto",
                     **adapter.slot_runner_settings(r.envs_per_env_runner, n_agents))
        .training(lr=config.learning_rate, gamma=config.gamma, lambda_=config.gae_lambda,
                  clip_param=config.clip_range, entropy_coeff=config.ent_coef, vf_loss_coeff=config.vf_coef,
                  grad_clip=config.max_grad_norm, train_batch_size_per_learner=r.train_batch_size * n_agents,
                  minibatch_size=r.minibatch_size * n_agents, num_epochs=config.n_epochs)
        .debugging(seed=config.seed)
    )
    return ppo.build_algo()


def _linear_layers(module: torch.nn.Module) -> list[torch.nn.Linear]:
    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


def policy_payload_from_module(module: Any, env_config: EnvConfig, activation: str) -> dict[str, Any]:
    """The standalone policy file's content (`evaluation.policy_file`) from RLlib's default PPO RLModule.

    The actor is the (actor) encoder's MLP then the pi head; the head's first
    ACTION_DIM outputs are the Gaussian's mean (the rest its log-std), the
    deterministic action, clipped to [-1, 1] as the core clips what the runners send. No
    observation filter: identity statistics.
    """
    # A separate actor encoder (vf_share_layers false, as build_algorithm sets) or one shared with the critic.
    encoder = module.encoder
    hidden = _linear_layers(getattr(encoder, "actor_encoder", None) or encoder.encoder)
    head = _linear_layers(module.pi)
    if len(head) != 1 or head[0].out_features != 2 * ACTION_DIM:
        raise ValueError(f"unexpected RLlib pi head {module.pi}: expected one Linear to {2 * ACTION_DIM} outputs")
    layers = [(m.weight, m.bias) for m in hidden] + [(head[0].weight[:ACTION_DIM], head[0].bias[:ACTION_DIM])]
    obs_dim = layers[0][0].shape[1]
    return build_payload(layers, activation, squash=False, obs_mean=np.zeros(obs_dim), obs_var=np.ones(obs_dim),
                         clip_obs=float("inf"), epsilon=0.0, env_config=env_config)


def sampled_steps(result: dict[str, Any], n_agents: int) -> tuple[int, int]:
    """(env steps, agent steps) sampled so far, from an RLlib result dict of the slot runners
    (RLlib's env steps are slot steps: one agent-step each)."""
    runners = result.get("env_runners", {})
    slot_steps = int(result.get("num_env_steps_sampled_lifetime", runners.get("num_env_steps_sampled_lifetime", 0)))
    return slot_steps // n_agents, slot_steps


def train(config: TrainConfig, run_dir: Path, resume: bool = False, overwrite: bool = False) -> dict[str, float]:
    """Train until `total_timesteps` agent-steps; returns {'timesteps', 'seconds', 'agent_steps_per_s'}.

    The cluster is reached before the run folder is touched; the folder is then held (refused if
    it holds a run, unless `overwrite`; locked) by `evaluation.run_folder.RunFolder`."""
    if resume:
        raise ConfigError("--resume: the rllib backend starts runs afresh (resume is SB3-only)")
    env_config = config.env()
    started = connect(config.rllib)
    folder = RunFolder(run_dir, ("config.yaml",), overwrite=overwrite, resumable=False,
                       products=("curve.csv", CHECKPOINT_DIR)).open()
    folder.write_text("config.yaml", train_config_yaml(config))
    (run_dir / CHECKPOINT_DIR).mkdir(exist_ok=True)
    algo = build_algorithm(config)
    try:
        agent_steps, t0 = 0, time.perf_counter()
        with open(run_dir / "curve.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(CURVE_COLUMNS)
            iteration = 0
            while agent_steps < config.total_timesteps:
                result = algo.train()
                iteration += 1
                env_steps, agent_steps = sampled_steps(result, env_config.n_agents)
                # RLlib's mean is over slot episodes (one UAV each): x n_agents, an episode's UAVs together.
                ret = result.get("env_runners", {}).get("episode_return_mean", np.nan) * env_config.n_agents
                writer.writerow((iteration, agent_steps, env_steps, ret, time.perf_counter() - t0))
                f.flush()
        seconds = time.perf_counter() - t0
        payload = policy_payload_from_module(algo.get_module(), env_config, config.activation)
        save_policy(run_dir / CHECKPOINT_DIR / POLICY_FILE, payload)
    finally:
        algo.stop()
        folder.close()
        if started:
            import ray

            ray.shutdown()
    return {"timesteps": float(agent_steps), "seconds": seconds,
            "agent_steps_per_s": agent_steps / seconds if seconds > 0 else float("nan")}
