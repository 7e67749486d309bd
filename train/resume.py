"""What `--resume` may change: the resumed config against the checkpoint's, before any folder is touched.

A resume continues the model in model.zip. What it was built for cannot change under it: the
backend and algorithm, the network, the observation statistics it was trained with (they are in
vecnormalize.pkl, or absent), and the env interface (`evaluation.policy_file.interface`: what the
policy reads and outputs). A change is refused naming the setting and both values, where SB3
would fail on a shape inside VecNormalize, or train on inputs the policy was not made for, or
record a setting in config.yaml that never ran. The hyperparameters `train.session` hands to the
loaded model (learning rate, epochs, minibatch, ...) may change; so may n_envs.
"""

from __future__ import annotations

from typing import Any

from climb_env.config.loading import ConfigError
from evaluation.policy_file import interface
from train.config import TrainConfig

#: Settings the model fixed when the run started.
FIXED_AT_START = ("backend", "algorithm", "net_arch", "activation", "log_std_init", "normalize_obs",
                  "normalize_reward")
#: The env interface's entries and the env keys that set them (its obs_dim follows from these:
#: `climb_env.sim.task.observation_slices`).
INTERFACE_KEYS = {"n_agents": "n_agents", "uav_rays": "sensors.uav_rays", "climber_rays": "sensors.climber_rays",
                  "include_shs": "observation.include_shs", "action_type": "action_type"}


def check_resume(saved: TrainConfig, resumed: TrainConfig, done: int) -> None:
    """Raise ConfigError if `resumed` (the checkpoint's config with --set) cannot continue the
    checkpoint of `done` agent-steps, trained with `saved`."""
    changed = [_changed(key, getattr(saved, key), getattr(resumed, key))
               for key in FIXED_AT_START if getattr(saved, key) != getattr(resumed, key)]
    changed += env_interface_changes(saved, resumed)
    if changed:
        raise ConfigError(f"--resume cannot change what the checkpoint's model was built for: {'; '.join(changed)} "
                          f"(drop the --set, or start a new run)")
    if resumed.total_timesteps <= done:
        raise ConfigError(f"--resume: total_timesteps ({resumed.total_timesteps}) is not above the {done} agent-steps "
                          f"the checkpoint holds: nothing to train (set total_timesteps above {done})")


def env_interface_changes(saved: TrainConfig, resumed: TrainConfig) -> list[str]:
    """The env settings that change the policy's interface, each with both values ([] if none)."""
    was, now = interface(saved.env()), interface(resumed.env())
    return [_changed(f"env_overrides.{setting}", was[key], now[key])
            for key, setting in INTERFACE_KEYS.items() if was[key] != now[key]]


def _changed(key: str, was: Any, now: Any) -> str:
    return f"{key} ({was!r} in the checkpoint, {now!r} now)"
