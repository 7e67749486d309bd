"""RLlib adapter: the climb-formation ParallelEnv as an RLlib `MultiAgentEnv`, registered by name.

    import climb_env.rllib
    climb_env.rllib.register()                     # once per driver; workers import this module
    config = PPOConfig().environment(climb_env.rllib.ENV_NAME, env_config={"config": "configs/paper.yaml"})

`env_config` takes the keywords of `climb_env.parallel_env`: `config` (a YAML
path, a mapping or an EnvConfig) and overrides (e.g. `episode_seconds`).

For speed, `register_slots()` registers the batched core instead: each env
runner steps one `climb_env.slot_vector_env.ClimbSlotVectorEnv` (a gymnasium
VectorEnv, one slot per UAV, one policy shared by the UAVs) through RLlib's
single-agent runner. RLlib asks for `num_envs_per_env_runner` slots, so set it
to environments x n_agents (`slot_runner_settings`):

    climb_env.rllib.register_slots()
    config = (PPOConfig().environment(climb_env.rllib.SLOTS_ENV_NAME, env_config={"config": "paper"})
              .env_runners(**climb_env.rllib.slot_runner_settings(envs_per_env_runner=64, n_agents=5)))

Why not `ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv`: it ends
an episode only when every agent is terminated, or every agent truncated. Here
a crash terminates one UAV and truncates its mates, so that wrapper steps an
ended env. This adapter ends the episode (`__all__`) whenever the env does:
under `terminateds` when a UAV was terminated, under `truncateds` at the time
limit, keeping each UAV's own flags (a truncated mate is bootstrapped).

Ray is imported here, not by `climb_env`: only RLlib users need it.
"""

from __future__ import annotations

from typing import Any

from climb_env.config.schema import load_config
from climb_env.env import ClimbParallelEnv, parallel_env
from climb_env.slot_vector_env import ClimbSlotVectorEnv

#: The name the env is registered under (`PPOConfig().environment(ENV_NAME)`).
ENV_NAME = "climb_formation"
#: The name the batched slot VectorEnv is registered under (`register_slots`).
SLOTS_ENV_NAME = "climb_formation_slots"
#: Ray releases this adapter supports: [low, high). Tested on 2.61.
SUPPORTED_RAY = ((2, 40), (3, 0))


def supported_range() -> str:
    (lo_major, lo_minor), (hi_major, hi_minor) = SUPPORTED_RAY
    return f">={lo_major}.{lo_minor}, <{hi_major}.{hi_minor}"


def check_ray_version(version: str) -> None:
    """Raise RuntimeError naming the supported range if Ray `version` is outside it."""
    try:
        major, minor = (int(part) for part in version.split(".")[:2])
    except ValueError:
        raise RuntimeError(f"unrecognised Ray version {version!r}: climb_env.rllib supports ray {supported_range()}")
    low, high = SUPPORTED_RAY
    if not low <= (major, minor) < high:
        raise RuntimeError(f"Ray {version} is not supported by climb_env.rllib: install ray[rllib]{supported_range()}")


def import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise ImportError(f"climb_env.rllib needs Ray: pip install 'ray[rllib]{supported_range()}' ({exc})") from None
    check_ray_version(ray.__version__)
    return ray


import_ray()
import numpy as np  # noqa: E402
import torch  # noqa: E402
from ray.rllib.connectors.common.tensor_to_numpy import TensorToNumpy  # noqa: E402
from ray.rllib.connectors.connector_v2 import ConnectorV2  # noqa: E402
from ray.rllib.connectors.module_to_env.get_actions import GetActions  # noqa: E402
from ray.rllib.core.columns import Columns  # noqa: E402
from ray.rllib.env.multi_agent_env import MultiAgentEnv  # noqa: E402


class ClimbRLlibEnv(MultiAgentEnv):
    """The ParallelEnv behind RLlib's multi-agent API; the episode ends for RLlib when it ends here."""

    def __init__(self, env_config: dict[str, Any] | None = None) -> None:
        super().__init__()
        kwargs = dict(env_config or {})
        self.par_env: ClimbParallelEnv = parallel_env(**kwargs)
        self.possible_agents = list(self.par_env.possible_agents)
        self.agents = list(self.possible_agents)
        self.observation_spaces = dict(self.par_env.observation_spaces)
        self.action_spaces = dict(self.par_env.action_spaces)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, infos = self.par_env.reset(seed=seed, options=options)
        self.agents = list(self.par_env.agents)
        return obs, infos

    def step(self, action_dict: dict[str, Any]):
        obs, rewards, terminateds, truncateds, infos = self.par_env.step(action_dict)
        self.agents = list(self.par_env.agents)
        ended = not self.par_env.agents
        crashed = any(terminateds.values())
        terminateds["__all__"] = ended and crashed
        truncateds["__all__"] = ended and not crashed
        return obs, rewards, terminateds, truncateds, infos

    def render(self) -> Any:
        return self.par_env.render()

    def close(self) -> None:
        self.par_env.close()


def make_env(env_config: dict[str, Any] | None = None) -> ClimbRLlibEnv:
    """The env creator RLlib calls on each env runner (`env_config` as in the module docstring)."""
    return ClimbRLlibEnv(env_config)


def register(name: str = ENV_NAME) -> str:
    """Register the env creator with Ray Tune's registry under `name`; returns the name."""
    from ray.tune.registry import register_env

    register_env(name, make_env)
    return name


def make_slot_env(env_config: dict[str, Any] | None = None) -> ClimbSlotVectorEnv:
    """The vector entry point RLlib calls on each env runner: `env_config` as in the module docstring,
    plus RLlib's `num_envs`, the slot count (environments x n_agents; ValueError naming both otherwise)."""
    kwargs = {key: value for key, value in dict(env_config or {}).items() if key != "num_envs"}
    slots = dict(env_config or {}).get("num_envs", None)
    config = load_config(kwargs.pop("config", None), **kwargs)
    if slots is None:
        raise ValueError(f"{SLOTS_ENV_NAME} is a vector env: set gym_env_vectorize_mode='vector_entry_point'")
    if slots % config.n_agents:
        raise ValueError(f"num_envs_per_env_runner ({slots}) must be a multiple of n_agents ({config.n_agents}): "
                         "it counts slots, environments x UAVs")
    return ClimbSlotVectorEnv(config, slots // config.n_agents)


class SlotObservationsToBatch(ConnectorV2):
    """Env-to-module: the slots' latest observations as one tensor, in slot order.

    What RLlib's default pipeline builds episode by episode (observations, batched, to torch), from
    the array the runner hands over under `Columns.OBS`: the same rows, without a Python pass per
    slot. For a module without state or time rank (the default MLP the backend builds).
    """

    def __call__(self, *, rl_module: Any, batch: dict, episodes: list, explore: bool | None = None,
                 shared_data: dict | None = None, **kwargs: Any) -> dict:
        observations = kwargs.get(Columns.OBS)
        if observations is None:
            observations = [episode.get_observations(-1) for episode in episodes]
        batch[Columns.OBS] = torch.as_tensor(np.stack(observations))
        return batch


def slot_env_to_module(env: Any = None, spaces: Any = None, device: Any = None) -> list[ConnectorV2]:
    return [SlotObservationsToBatch()]


def slot_module_to_env(env: Any = None, spaces: Any = None, device: Any = None) -> list[ConnectorV2]:
    """Actions sampled from the module's distribution, as one (slots, 4) array for the VectorEnv.

    RLlib's default pipeline also unbatches per slot and re-batches, and unsquashes into the Box;
    for this [-1, 1] Box that is a clip, which the core makes itself (`sim/kernels.pre_step`).
    """
    return [GetActions(), TensorToNumpy()]


def slot_runner_settings(envs_per_env_runner: int, n_agents: int) -> dict[str, Any]:
    """`AlgorithmConfig.env_runners` keywords for `SLOTS_ENV_NAME`: one core of `envs_per_env_runner`
    environments per runner (RLlib counts its `num_envs_per_env_runner` in slots) and the batched
    connectors between the VectorEnv and the module."""
    return {"num_envs_per_env_runner": envs_per_env_runner * n_agents, "gym_env_vectorize_mode": "vector_entry_point",
            "env_to_module_connector": slot_env_to_module, "add_default_connectors_to_env_to_module_pipeline": False,
            "module_to_env_connector": slot_module_to_env, "add_default_connectors_to_module_to_env_pipeline": False}


def register_slots(name: str = SLOTS_ENV_NAME) -> str:
    """Register `make_slot_env` with Ray Tune's registry under `name`; returns the name."""
    from ray.tune.registry import register_env

    register_env(name, make_slot_env)
    return name
