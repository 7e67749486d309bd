"""RLlib: the adapter ends episodes as the env does; climb-train's rllib backend trains on a local,
loopback-only Ray, exports policy.pt, and climb-eval runs it; bad Ray input is refused up front."""

from __future__ import annotations

import ipaddress
import json
import os
import socket
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("ray.rllib")
psutil = pytest.importorskip("psutil")

import climb_env.rllib as adapter  # noqa: E402
from evaluation import cli as eval_cli  # noqa: E402
from climb_env.sim.core import ClimbCore  # noqa: E402
from train import rllib_backend  # noqa: E402
from evaluation.policy_file import CHECKPOINT_DIR, POLICY_FILE, load_policy, policy_from_payload  # noqa: E402
from train.config import load_train_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FAST_ENV = {"config": str(ROOT / "configs" / "paper.yaml"), "episode_seconds": 20.0, "wall_pool_size": 2,
            "action_type": "velocity"}


def test_crash_ends_the_episode_for_rllib() -> None:
    env = adapter.make_env({**FAST_ENV, "safety__filter": False})  # with the filter the UAV stops short
    env.reset(seed=1)
    core = env.par_env.core
    toward = core.climber_xy[0, 0] - core.state[2, :2]
    toward /= np.linalg.norm(toward)
    for _ in range(400):
        actions = {a: np.zeros(4, np.float32) for a in env.agents}
        actions["uav_2"] = np.r_[toward, 0.0, 0.0].astype(np.float32)
        _, _, term, trunc, _ = env.step(actions)
        if term["__all__"] or trunc["__all__"]:
            break
    # One UAV terminated, its mates truncated: RLlib's own wrapper would set neither __all__.
    assert term["uav_2"] and not trunc["uav_2"]
    assert all(trunc[a] for a in ("uav_0", "uav_1", "uav_3", "uav_4"))
    assert term["__all__"] and not trunc["__all__"]
    assert env.agents == []


def test_time_limit_ends_the_episode_as_truncated() -> None:
    env = adapter.make_env({**FAST_ENV, "episode_seconds": 0.4})
    env.reset(seed=0)
    steps = 0
    while True:
        _, _, term, trunc, _ = env.step({a: np.zeros(4, np.float32) for a in env.agents})
        steps += 1
        if term["__all__"] or trunc["__all__"]:
            break
    assert steps == env.par_env.config.max_steps
    assert trunc["__all__"] and not term["__all__"]


@pytest.mark.parametrize("version", ["2.39.0", "3.0.0", "1.13.0", "nightly"])
def test_unsupported_ray_version_is_refused_with_the_range(version: str) -> None:
    with pytest.raises(RuntimeError, match=r">=2\.40, <3\.0"):
        adapter.check_ray_version(version)


def test_supported_ray_version_passes() -> None:
    adapter.check_ray_version("2.61.0")


def test_unreachable_cluster_fails_naming_the_address() -> None:
    # A port nothing listens on: bind one, note it, close it.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"127.0.0.1:{port}"
    config = load_train_config(None, ["backend=rllib", f"rllib.ray_address={address}"])
    with pytest.raises(rllib_backend.RayUnavailable, match=address):
        rllib_backend.connect(config.rllib)


def _loopback(ip: str) -> bool:
    address = ipaddress.ip_address(ip)
    mapped = getattr(address, "ipv4_mapped", None)  # ::ffff:127.0.0.1 is IPv4 loopback on a dual-stack socket
    return (mapped or address).is_loopback


def _listening_addresses(pids: set[int]) -> set[str]:
    return {c.laddr.ip for c in psutil.net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN and c.pid in pids}


@pytest.mark.slow
def test_rllib_backend_trains_exports_and_climb_eval_runs_it(tmp_path: Path) -> None:
    import ray

    sets = [
        f"env_config={ROOT / 'configs' / 'paper.yaml'}", "env_overrides.episode_seconds=2.0",
        "env_overrides.wall_pool_size=2", "total_timesteps=1000", "n_epochs=1",
        "rllib.num_env_runners=1", "rllib.envs_per_env_runner=2", "rllib.train_batch_size=200",
        "rllib.minibatch_size=100", "rllib.num_cpus=2",
        "net_arch=[16,16]",
    ]
    config = load_train_config(ROOT / "configs" / "train" / "rllib_ppo.yaml", sets)
    assert rllib_backend.connect(config.rllib)  # the backend's own local start, kept up for the checks
    try:
        ray_pids = {p.pid for p in psutil.Process(os.getpid()).children(recursive=True)}
        listening = _listening_addresses(ray_pids)
        assert listening and all(_loopback(ip) for ip in listening), listening
        stats = rllib_backend.train(config, tmp_path / "run")
    finally:
        ray.shutdown()
    assert stats["timesteps"] >= 1000
    rows = (tmp_path / "run" / "curve.csv").read_text().splitlines()
    assert len(rows) >= 2  # header and at least one iteration
    _, agent_steps, env_steps, *_ = rows[1].split(",")
    assert int(agent_steps) == 5 * int(env_steps) >= 5 * 200  # slot steps are agent-steps: 5 UAVs per env step
    policy_file = tmp_path / "run" / CHECKPOINT_DIR / POLICY_FILE
    policy = load_policy(policy_file)
    trained_on = config.env()
    assert policy.obs_dim == ClimbCore(trained_on, 1).obs_dim and policy.action_type == trained_on.action_type
    out = tmp_path / "eval"
    status = eval_cli.main(["--policy", str(policy_file), "--config", str(ROOT / "configs" / "paper.yaml"),
                            "--episodes", "1", "--seed", "0", "--out", str(out),
                            "--set", "episode_seconds=1.0", "--set", "wall_pool_size=2"])
    assert status == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["episodes"] and len(metrics["episodes"]) == 1


@pytest.mark.parametrize("vf_share_layers", [False, True])
def test_exported_actor_matches_the_rl_module(vf_share_layers: bool) -> None:
    """policy.pt from RLlib's default PPO module gives that module's deterministic action (its mean)."""
    from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import DefaultPPOTorchRLModule
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    env = adapter.make_env(FAST_ENV)
    space_obs, space_act = env.observation_spaces["uav_0"], env.action_spaces["uav_0"]
    module = DefaultPPOTorchRLModule(observation_space=space_obs, action_space=space_act,
                                     model_config=DefaultModelConfig(fcnet_hiddens=[8, 8], fcnet_activation="tanh",
                                                                     vf_share_layers=vf_share_layers))
    payload = rllib_backend.policy_payload_from_module(module, env.par_env.config, "tanh")
    policy = policy_from_payload(payload, env.par_env.config)
    obs = np.random.default_rng(0).normal(size=(7, space_obs.shape[0])).astype(np.float32)
    with torch.no_grad():
        out = module.forward_inference({Columns.OBS: torch.as_tensor(obs)})[Columns.ACTION_DIST_INPUTS].numpy()
    expected = np.clip(out[:, :4], -1.0, 1.0)
    np.testing.assert_allclose(policy.act(obs), expected, rtol=1e-5, atol=1e-6)


def test_climb_train_refuses_an_unreachable_cluster_before_writing(tmp_path: Path, capsys) -> None:
    from train import cli

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "run"
    status = cli.main(["--config", str(ROOT / "configs" / "train" / "rllib_ppo.yaml"), "--out", str(out),
                       "--set", f"env_config={ROOT / 'configs' / 'paper.yaml'}",
                       "--set", f"rllib.ray_address=127.0.0.1:{port}"])
    assert status == 2
    assert f"127.0.0.1:{port}" in capsys.readouterr().err
    assert not out.exists()  # nothing written for a run that could not start


def test_slot_env_creator_takes_rllibs_slot_count() -> None:
    """RLlib's vector entry point passes `num_envs` in slots: one core of num_envs / n_agents environments."""
    env = adapter.make_slot_env({**FAST_ENV, "num_envs": 15})
    assert env.num_worlds == 3 and env.num_envs == 15 and env.core.num_envs == 3
    settings = adapter.slot_runner_settings(envs_per_env_runner=3, n_agents=5)
    assert settings["num_envs_per_env_runner"] == 15 and settings["gym_env_vectorize_mode"] == "vector_entry_point"


def test_runner_records_what_the_module_would_sample() -> None:
    """An env runner on the slot env (the batched connectors): each step's recorded observation is the
    VectorEnv's, and its recorded log-probability is the module's for the recorded action (on-policy data)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    adapter.register_slots()
    config = (PPOConfig().environment(adapter.SLOTS_ENV_NAME, env_config=FAST_ENV)
              .rl_module(rl_module_spec=RLModuleSpec(model_config=DefaultModelConfig(fcnet_hiddens=[8])))
              .env_runners(num_env_runners=0, rollout_fragment_length=6, **adapter.slot_runner_settings(2, 5)))
    runner = SingleAgentEnvRunner(config=config)
    episodes = runner.sample(num_timesteps=60)
    assert len(episodes) == 10 and sum(len(e) for e in episodes) == 60
    obs = np.concatenate([e.get_observations()[:-1] for e in episodes])
    actions = np.concatenate([e.get_actions() for e in episodes])
    logp = np.concatenate([e.get_extra_model_outputs(Columns.ACTION_LOGP) for e in episodes])
    module = runner.module
    with torch.no_grad():
        inputs = module.forward_exploration({Columns.OBS: torch.as_tensor(obs)})[Columns.ACTION_DIST_INPUTS]
        dist = module.get_exploration_action_dist_cls().from_logits(inputs)
        expected = dist.logp(torch.as_tensor(actions)).numpy()
    np.testing.assert_allclose(logp, expected, rtol=1e-4, atol=1e-4)
    # the last observation of each slot's chunk is the VectorEnv's current one
    last = np.stack([e.get_observations(-1) for e in episodes])
    np.testing.assert_array_equal(last, runner.env.unwrapped.core.observe().reshape(10, -1))


@pytest.mark.parametrize("env_config, culprit", [({"num_envs": 7}, r"\(7\).*n_agents \(5\)"),
                                                 ({}, "vector_entry_point")])
def test_slot_env_creator_names_a_bad_slot_count(env_config: dict, culprit: str) -> None:
    with pytest.raises(ValueError, match=culprit):
        adapter.make_slot_env({**FAST_ENV, **env_config})


def test_sampled_steps_counts_slots_as_agent_steps() -> None:
    result = {"env_runners": {"num_env_steps_sampled_lifetime": 2000}}
    assert rllib_backend.sampled_steps(result, 5) == (400, 2000)
