"""The standalone policy file (`policy.pt`) and its loader: needs torch, not SB3.

A policy file is a `torch.save`d dict (format ``climb-formation-policy/2``) holding the
deterministic actor of a trained run, small and independent of the training library:

============== =====================================================================
entry          content
============== =====================================================================
format         ``POLICY_FORMAT``
layers         [(weight, bias), ...] of the MLP, input first; `activation` between them
activation     "tanh" or "relu"
squash         True: tanh of the output (SAC's mean); False: clipped to [-1, 1] (PPO)
obs_mean/var   the observation statistics (VecNormalize), float64 tensors (obs_dim,)
clip_obs       the normalised observation's clip; epsilon its variance floor
obs_dim        the per-UAV observation size
action_dim     4
action_type    the command level it was trained for
n_agents, uav_rays, climber_rays, include_shs: what shapes the observation
interface      the env interface it was trained with, by `--set` key
               (`evaluation.policy_interface`): n_agents, action_type, action.*,
               observation.*, sensors.*
env_config     the full scenario it was trained on (JSON)
sha256         SHA-256 of every other entry (`payload_digest`), checked at load
============== =====================================================================

A file written before `interface` was recorded has its interface read from what it holds
(`recorded_interface`: its env_config); `upgrade` adds the record, the weights unchanged.

`load_policy` refuses, with one `PolicyFileError` (a ValueError) naming the file: a missing
or unreadable file, a truncated or damaged one, a missing entry, a digest that does not match
(a changed byte in any tensor or entry), and a scenario the policy cannot act in (naming which
of n_agents, the sensors, the SHS observation or the action type differ).
"""

from __future__ import annotations

import hashlib
import io
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from climb_env.config.loading import to_plain_dict
from climb_env.config.schema import EnvConfig, load_config
from climb_env.sim.task import ACTION_DIM, observation_slices
from evaluation.policy_interface import interface_record
from evaluation.run_folder import atomic_write_bytes

POLICY_FORMAT = "climb-formation-policy/2"
LEGACY_FORMAT = "climb-formation-policy/1"
POLICY_FILE = "policy.pt"
#: A training run keeps its policy file in this sub-folder (`train.checkpoint`).
CHECKPOINT_DIR = "checkpoint"
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}
REQUIRED_ENTRIES = (
    "format", "layers", "activation", "squash", "obs_mean", "obs_var", "clip_obs", "epsilon",
    "obs_dim", "action_dim", "action_type", "n_agents", "uav_rays", "climber_rays", "include_shs",
    "env_config", "sha256",
)
DIGEST_KEY = "sha256"
INTERFACE_KEY = "interface"


class PolicyFileError(ValueError):
    """A policy file that cannot be used; the message is one line naming the file."""


def interface(config: EnvConfig) -> dict[str, Any]:
    """The header entries: what shapes a policy's input and output (checked at every load; the
    whole interface a policy needs is `interface_record`'s)."""
    return {
        "n_agents": int(config.n_agents),
        "uav_rays": int(config.sensors.uav_rays),
        "climber_rays": int(config.sensors.climber_rays),
        "include_shs": bool(config.observation.include_shs),
        "action_type": str(config.action_type),
        "obs_dim": observation_slices(config)["shs"].stop,
    }


def recorded_interface(payload: dict[str, Any], file: str = "<policy>") -> dict[str, Any]:
    """A policy file's interface record (`evaluation.policy_interface`); for a file without one,
    read from its env_config, which also fills in what a record of fewer settings lacks."""
    derived = interface_record(load_config(json.loads(payload["env_config"])))
    record = payload.get(INTERFACE_KEY)
    if record is None:
        return derived
    if not isinstance(record, dict) or set(record) - set(derived):
        unknown = sorted(set(record) - set(derived)) if isinstance(record, dict) else [type(record).__name__]
        raise PolicyFileError(f"policy file {file}: interface entry {unknown[0]!r} is not a setting of this version")
    return {**derived, **record}


def _feed(h: Any, value: Any) -> None:
    """Hash `value` canonically: type tags, tensor dtypes and shapes, raw bytes, exact float reprs."""
    if isinstance(value, torch.Tensor):
        t = value.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}:".encode())
        h.update(t.numpy().tobytes())
    elif isinstance(value, (list, tuple)):
        h.update(f"L{len(value)}:".encode())
        for item in value:
            _feed(h, item)
    elif isinstance(value, dict):
        h.update(f"D{len(value)}:".encode())
        for key in sorted(value):
            _feed(h, str(key))
            _feed(h, value[key])
    elif value is None or isinstance(value, (bool, int, float, str)):
        h.update(f"{type(value).__name__}:{value!r};".encode())
    else:
        raise TypeError(f"policy file entries must be tensors, lists, dicts or scalars, got {type(value).__name__}")


def payload_digest(payload: dict[str, Any]) -> str:
    """The SHA-256 (hex) of every entry of `payload` but the digest itself."""
    h = hashlib.sha256()
    _feed(h, {k: v for k, v in payload.items() if k != DIGEST_KEY})
    return h.hexdigest()


def build_payload(
    layers: list[tuple[torch.Tensor, torch.Tensor]], activation: str, squash: bool, obs_mean: np.ndarray,
    obs_var: np.ndarray, clip_obs: float, epsilon: float, env_config: EnvConfig,
) -> dict[str, Any]:
    """A policy file's content (without its digest, which `save_policy` adds)."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
    return {
        "format": POLICY_FORMAT,
        **interface(env_config),
        "action_dim": ACTION_DIM,
        INTERFACE_KEY: interface_record(env_config),
        "env_config": json.dumps(to_plain_dict(env_config)),
        "activation": activation,
        "squash": bool(squash),
        "layers": [(w.detach().clone(), b.detach().clone()) for w, b in layers],
        "obs_mean": torch.as_tensor(np.asarray(obs_mean, dtype=np.float64)),
        "obs_var": torch.as_tensor(np.asarray(obs_var, dtype=np.float64)),
        "clip_obs": float(clip_obs),
        "epsilon": float(epsilon),
    }


def policy_bytes(payload: dict[str, Any]) -> bytes:
    """The file's bytes: `payload` with its digest, `torch.save`d."""
    sealed = {k: v for k, v in payload.items() if k != DIGEST_KEY}
    sealed[DIGEST_KEY] = payload_digest(sealed)
    buffer = io.BytesIO()
    torch.save(sealed, buffer)
    return buffer.getvalue()


def save_policy(path: str | Path, payload: dict[str, Any]) -> None:
    """Write `payload` with its digest to `path` atomically (unique temporary, fsync, rename)."""
    atomic_write_bytes(path, policy_bytes(payload))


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
        """Deterministic actions (n, 4) for observations (n, obs_dim), one row per UAV:
        the MLP of the clipped normalised observation clip((o - mean) / sqrt(var + eps), +-clip_obs)."""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (n, {self.obs_dim}), got {obs.shape}")
        x = np.clip((obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon), -self.clip_obs, self.clip_obs)
        with torch.no_grad():
            out = self.net(torch.as_tensor(x, dtype=torch.float32)).numpy()
        return np.tanh(out) if self.squash else np.clip(out, -1.0, 1.0)


def resolve_policy_path(path: str | Path) -> Path:
    """`path` itself, or the policy file inside a run or checkpoint folder; PolicyFileError if none."""
    path = Path(path)
    if path.is_dir():
        for candidate in (path / POLICY_FILE, path / CHECKPOINT_DIR / POLICY_FILE):
            if candidate.is_file():
                return candidate
        raise PolicyFileError(f"no {POLICY_FILE} in {path} or {path / CHECKPOINT_DIR}")
    if not path.is_file():
        raise PolicyFileError(f"policy file {path} does not exist")
    return path


def read_payload(path: str | Path) -> tuple[dict[str, Any], Path]:
    """The verified content of a policy file and its resolved path (PolicyFileError otherwise)."""
    file = resolve_policy_path(path)
    try:
        data = file.read_bytes()
    except OSError as exc:
        raise PolicyFileError(f"policy file {file}: cannot read it ({exc.strerror or exc})") from None
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        first = str(exc).strip().splitlines()[0][:120] if str(exc).strip() else ""
        raise PolicyFileError(
            f"{file} is not a readable policy file (truncated or damaged: {type(exc).__name__}: {first})"
        ) from None
    if not isinstance(payload, dict) or "format" not in payload:
        raise PolicyFileError(f"{file} is not a {POLICY_FORMAT} policy file")
    if payload["format"] == LEGACY_FORMAT:
        raise PolicyFileError(
            f"{file} is a {LEGACY_FORMAT} policy file, without an integrity digest: if you trust it, "
            f"convert it once with `python -m evaluation.policy_file upgrade {file}`"
        )
    if payload["format"] != POLICY_FORMAT:
        raise PolicyFileError(f"{file} is not a {POLICY_FORMAT} policy file (format {payload['format']!r})")
    missing = [k for k in REQUIRED_ENTRIES if k not in payload]
    if missing:
        raise PolicyFileError(f"policy file {file}: missing entry {missing[0]!r} (damaged or incomplete)")
    try:
        digest = payload_digest(payload)
    except TypeError as exc:
        raise PolicyFileError(f"policy file {file}: {exc}") from None
    if digest != payload[DIGEST_KEY]:
        raise PolicyFileError(f"policy file {file}: SHA-256 mismatch, the file was changed or damaged after saving")
    return payload, file


def read_interface(path: str | Path) -> dict[str, Any]:
    """The env interface recorded in the policy file at `path` (verified; PolicyFileError otherwise)."""
    payload, file = read_payload(path)
    return recorded_interface(payload, str(file))


def load_policy(path: str | Path, env_config: EnvConfig | str | Path | None = None) -> Policy:
    """The deterministic policy saved at `path` (a policy.pt, or a run / checkpoint folder).

    `env_config` (an EnvConfig, a scenario name or YAML; None = the one it was trained on) is
    the scenario the policy will act in; see the module docstring for what is refused.
    """
    payload, file = read_payload(path)
    return policy_from_payload(payload, env_config, str(file))


def _check_interface(payload: dict[str, Any], env: EnvConfig, file: str) -> None:
    want = interface(env)
    if payload["action_type"] != want["action_type"]:
        raise PolicyFileError(
            f"{file}: policy was trained for action_type {payload['action_type']!r}, "
            f"the env config uses {want['action_type']!r} (set action_type: {payload['action_type']}; "
            f"climb-eval: --set action_type={payload['action_type']})"
        )
    differ = [f"{k} (policy {payload[k]}, scenario {want[k]})" for k in ("n_agents", "uav_rays", "climber_rays",
                                                                         "include_shs") if payload[k] != want[k]]
    if differ:
        raise PolicyFileError(f"{file}: policy was trained for another scenario: {', '.join(differ)}")
    if payload["obs_dim"] != want["obs_dim"]:
        raise PolicyFileError(
            f"{file}: policy expects observations of size {payload['obs_dim']}, the env config produces {want['obs_dim']}"
        )


def _build_net(payload: dict[str, Any], file: str) -> nn.Sequential:
    act = ACTIVATIONS.get(payload["activation"])
    weights = payload["layers"]
    if act is None or not weights:
        raise PolicyFileError(f"{file}: activation {payload['activation']!r} or layers not usable")
    layers: list[nn.Module] = []
    expected_in = payload["obs_dim"]
    for k, (w, b) in enumerate(weights):
        if w.ndim != 2 or w.shape[1] != expected_in or b.shape != (w.shape[0],):
            raise PolicyFileError(f"{file}: layer {k} has shape {tuple(w.shape)}, expected (*, {expected_in})")
        linear = nn.Linear(w.shape[1], w.shape[0])
        with torch.no_grad():
            linear.weight.copy_(w)
            linear.bias.copy_(b)
        layers.append(linear)
        if k < len(weights) - 1:
            layers.append(act())
        expected_in = w.shape[0]
    if expected_in != payload["action_dim"]:
        raise PolicyFileError(f"{file}: the last layer gives {expected_in} outputs, not action_dim {payload['action_dim']}")
    return nn.Sequential(*layers).eval()


def policy_from_payload(payload: dict[str, Any], env_config: EnvConfig | str | Path | None = None,
                        file: str = "<policy>") -> Policy:
    """The Policy of a payload (see `load_policy`), checked against `env_config` (digest not required)."""
    missing = [k for k in REQUIRED_ENTRIES if k != DIGEST_KEY and k not in payload]
    if missing:
        raise PolicyFileError(f"policy file {file}: missing entry {missing[0]!r} (damaged or incomplete)")
    trained_on = load_config(json.loads(payload["env_config"]))
    env = trained_on if env_config is None else load_config(env_config)
    _check_interface(payload, env, file)
    net = _build_net(payload, file)
    obs_mean, obs_var = payload["obs_mean"].numpy(), payload["obs_var"].numpy()
    if obs_mean.shape != (payload["obs_dim"],) or obs_var.shape != (payload["obs_dim"],):
        raise PolicyFileError(f"{file}: observation statistics of shape {obs_mean.shape}, not ({payload['obs_dim']},)")
    return Policy(
        net=net, obs_mean=obs_mean, obs_var=obs_var, clip_obs=float(payload["clip_obs"]),
        epsilon=float(payload["epsilon"]), squash=bool(payload["squash"]), obs_dim=int(payload["obs_dim"]),
        action_type=str(payload["action_type"]), env_config=trained_on,
    )


def upgrade_policy_file(path: str | Path) -> None:
    """Rewrite a trusted `LEGACY_FORMAT` file in the current format (adds the interface and digest),
    or add the interface record to a current one without it (verified first); the tensors and the
    env_config are kept as they are, byte for byte."""
    file = resolve_policy_path(path)
    old = torch.load(file, map_location="cpu", weights_only=True)
    if isinstance(old, dict) and old.get("format") == POLICY_FORMAT:
        payload, _ = read_payload(file)
        if INTERFACE_KEY in payload:
            raise PolicyFileError(f"{file} already records its interface")
        payload = {**payload, INTERFACE_KEY: recorded_interface(payload, str(file))}
    elif isinstance(old, dict) and old.get("format") == LEGACY_FORMAT:
        config = load_config(json.loads(old["env_config"]))
        payload = build_payload(old["layers"], old["activation"], old["squash"], old["obs_mean"].numpy(),
                                old["obs_var"].numpy(), old["clip_obs"], old["epsilon"], config)
        payload["env_config"] = old["env_config"]  # as trained, byte for byte
    else:
        raise PolicyFileError(f"{file} is not a {LEGACY_FORMAT} or {POLICY_FORMAT} policy file")
    policy_from_payload(payload, None, str(file))  # refuses a file whose tensors do not fit its header
    save_policy(file, payload)


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] != "upgrade":
        sys.exit("usage: python -m evaluation.policy_file upgrade POLICY.pt")
    upgrade_policy_file(sys.argv[2])
    print(f"upgraded {sys.argv[2]} to {POLICY_FORMAT} with its interface record")
