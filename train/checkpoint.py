"""Checkpoints of a run (the SB3 parts); the standalone policy file is `evaluation.policy_file`.

A run folder (layout, manifest and resume checks: `train.run_store`) holds
`checkpoint/model.zip` (SB3 model + optimiser, for `--resume`),
`checkpoint/vecnormalize.pkl` (observation statistics) and `checkpoint/policy.pt`:
the deterministic actor alone, small and independent of SB3 (`evaluation.policy_file`:
its format, digest and loader).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from torch import nn

from climb_env.config.schema import EnvConfig
from evaluation.policy_file import (  # noqa: F401  (re-exported: the policy file lives in evaluation)
    CHECKPOINT_DIR,
    POLICY_FILE,
    Policy,
    build_payload,
    load_policy,
    policy_from_payload,
    save_policy,
)

MODEL_FILE = "model.zip"
VECNORM_FILE = "vecnormalize.pkl"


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
    return build_payload([(m.weight, m.bias) for m in [*hidden, head]], activation, squash, mean, var, clip_obs,
                         eps, env_config)

