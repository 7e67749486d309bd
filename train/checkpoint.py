"""Checkpoints of a run and the standalone policy file `load_policy` reads.

A run directory (see `train.run_store`) holds `config.yaml` (the full TrainConfig),
`checkpoint/model.zip` (SB3 model + optimiser, for
`--resume`), `checkpoint/vecnormalize.pkl` (observation statistics) and
`checkpoint/policy.pt`: the deterministic actor alone, small and independent
of SB3, with its observation size, action type and the scenario it was
trained on. Every file is written to a temporary name then `os.replace`d, so
a kill mid-write leaves the previous checkpoint whole.
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from climb_env.config.schema import EnvConfig, load_config
from climb_env.config.loading import to_plain_dict
from climb_env.sim.core import ACTION_DIM, ClimbCore

POLICY_FORMAT = "climb-formation-policy/1"
CHECKPOINT_DIR = "checkpoint"
POLICY_FILE = "policy.pt"
MODEL_FILE = "model.zip"
VECNORM_FILE = "vecnormalize.pkl"
_ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write `data` to `path` through a temporary file and `os.replace` (atomic on POSIX)."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def observation_size(env_config: EnvConfig) -> int:
    """The per-UAV observation length the scenario produces."""
    return ClimbCore(env_config, 1).obs_dim


@dataclass
class Policy:
    """A trained, deterministic shared policy: `act(obs (n, obs_dim)) -> (n, 4)` in [-1, 1]."""

    net: nn.Sequential
    obs_mean: np.ndarray
    obs_var: np.ndarray
    clip_obs: float
    epsilon: float
    squash: bool  #: SAC's tanh-squashed mean; PPO's mean is clipped instead
    obs_dim: int
    action_type: str
    env_config: EnvConfig

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions (n, 4) for observations (n, obs_dim), one row per UAV."""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (n, {self.obs_dim}), got {obs.shape}")
        x = np.clip((obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon), -self.clip_obs, self.clip_obs)
        with torch.no_grad():
            out = self.net(torch.as_tensor(x, dtype=torch.float32)).numpy()
        return np.tanh(out) if self.squash else np.clip(out, -1.0, 1.0)


def _actor_layers(model: Any) -> tuple[list[nn.Linear], nn.Linear, bool]:
    """The actor's hidden Linear layers and its mean head, for PPO or SAC."""
    policy = model.policy
    if hasattr(policy, "mlp_extractor"):
        hidden = [m for m in policy.mlp_extractor.policy_net if isinstance(m, nn.Linear)]
        return hidden, policy.action_net, False
    actor = policy.actor
    hidden = [m for m in actor.latent_pi if isinstance(m, nn.Linear)]
    return hidden, actor.mu, True


def policy_payload(model: Any, vecnorm: Any, env_config: EnvConfig, activation: str) -> dict[str, Any]:
    """The standalone policy file's content from an SB3 model and its VecNormalize (or None)."""
    hidden, head, squash = _actor_layers(model)
    obs_dim = hidden[0].in_features if hidden else head.in_features
    if vecnorm is not None and vecnorm.norm_obs:
        mean, var = vecnorm.obs_rms.mean, vecnorm.obs_rms.var
        clip_obs, eps = float(vecnorm.clip_obs), float(vecnorm.epsilon)
    else:
        mean, var, clip_obs, eps = np.zeros(obs_dim), np.ones(obs_dim), float("inf"), 0.0
    return {
        "format": POLICY_FORMAT,
        "obs_dim": int(obs_dim),
        "action_dim": ACTION_DIM,
        "action_type": env_config.action_type,
        "env_config": json.dumps(to_plain_dict(env_config)),
        "activation": activation,
        "squash": squash,
        "layers": [(m.weight.detach().clone(), m.bias.detach().clone()) for m in [*hidden, head]],
        "obs_mean": torch.as_tensor(np.asarray(mean, dtype=np.float64)),
        "obs_var": torch.as_tensor(np.asarray(var, dtype=np.float64)),
        "clip_obs": clip_obs,
        "epsilon": eps,
    }


def save_policy(path: str | Path, payload: dict[str, Any]) -> None:
    """Write a policy payload atomically."""
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    atomic_write_bytes(Path(path), buffer.getvalue())


def _resolve(path: Path) -> Path:
    if path.is_dir():
        for candidate in (path / POLICY_FILE, path / CHECKPOINT_DIR / POLICY_FILE):
            if candidate.is_file():
                return candidate
        raise ValueError(f"no {POLICY_FILE} in {path} or {path / CHECKPOINT_DIR}")
    if not path.is_file():
        raise ValueError(f"policy file {path} does not exist")
    return path


def load_policy(path: str | Path, env_config: EnvConfig | str | Path | None = None) -> Policy:
    """The deterministic policy saved at `path` (a policy.pt, or a run / checkpoint directory).

    `env_config` (an EnvConfig or scenario YAML; None = the one it was trained
    on) is the scenario the policy will act in: a different observation size
    or action type raises ValueError, as does a file that is not a policy.
    """
    file = _resolve(Path(path))
    try:
        payload = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        raise ValueError(f"{file} is not a readable policy file ({type(exc).__name__}: {exc})") from None
    if not isinstance(payload, dict) or payload.get("format") != POLICY_FORMAT:
        raise ValueError(f"{file} is not a {POLICY_FORMAT} policy file")
    return policy_from_payload(payload, env_config, str(file))


def policy_from_payload(payload: dict[str, Any], env_config: EnvConfig | str | Path | None = None,
                        file: str = "<policy>") -> Policy:
    """The Policy of a payload (see `load_policy`), checked against `env_config`."""
    trained_on = load_config(json.loads(payload["env_config"]))
    env = trained_on if env_config is None else load_config(env_config)
    if env.action_type != payload["action_type"]:
        raise ValueError(
            f"{file}: policy was trained for action_type {payload['action_type']!r}, "
            f"the env config uses {env.action_type!r}"
        )
    env_obs = observation_size(env)
    if env_obs != payload["obs_dim"]:
        raise ValueError(
            f"{file}: policy expects observations of size {payload['obs_dim']}, "
            f"the env config produces {env_obs} (n_agents, sensors or observation settings differ)"
        )
    layers: list[nn.Module] = []
    act = _ACTIVATIONS[payload["activation"]]
    weights = payload["layers"]
    for k, (w, b) in enumerate(weights):
        linear = nn.Linear(w.shape[1], w.shape[0])
        with torch.no_grad():
            linear.weight.copy_(w)
            linear.bias.copy_(b)
        layers.append(linear)
        if k < len(weights) - 1:
            layers.append(act())
    net = nn.Sequential(*layers).eval()
    return Policy(
        net=net,
        obs_mean=payload["obs_mean"].numpy(),
        obs_var=payload["obs_var"].numpy(),
        clip_obs=float(payload["clip_obs"]),
        epsilon=float(payload["epsilon"]),
        squash=bool(payload["squash"]),
        obs_dim=int(payload["obs_dim"]),
        action_type=str(payload["action_type"]),
        env_config=trained_on,
    )

