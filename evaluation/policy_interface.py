"""A trained policy's env interface, and the scenario a policy runs in (torch-free).

The interface is what a policy's actions command and what its observations hold, by `--set`
key: `n_agents`, `action_type`, and every `action.*` (the command scales), `observation.*`
(the observation options) and `sensors.*` (the range sensors) setting. A policy file records
it (`evaluation.policy_file`), as rl-baselines3-zoo saves a model's env settings beside it.

`fit_scenario` gives the scenario a policy runs in: the scenario's own interface settings
(its YAML and the defaults) yield to the policy's, which `climb-eval` says in one line; a
setting given on the command line (`--set`) that contradicts the policy is refused naming both
values, and so is another number of UAVs from anywhere (a policy shared by N UAVs observes the
N - 1 others: it cannot adapt to another N). The range sensors are the policy's: the safety
filter reads them too, so a policy's `sensors.*` set its readings as well. The scenario's
geometry stays the scenario's, though the observation scales positions by its `shs_radius`.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

from climb_env.config.loading import to_plain_dict
from climb_env.config.schema import EnvConfig, load_config

#: The config sections whose every setting is part of a policy's interface.
INTERFACE_SECTIONS = ("action", "observation", "sensors")
#: Interface settings a policy cannot be run under another value of.
FIXED_SETTINGS = frozenset({"n_agents"})


def interface_record(config: EnvConfig) -> dict[str, Any]:
    """The env interface of a policy trained on `config`, by `--set` key (`sensors.uav_rays`)."""
    plain = to_plain_dict(config)
    record = {"n_agents": plain["n_agents"], "action_type": plain["action_type"]}
    for section in INTERFACE_SECTIONS:
        record.update({f"{section}.{key}": value for key, value in plain[section].items()})
    return record


def setting_text(value: Any) -> str:
    """A setting's value as `--set` reads it back (YAML: true, 4.0, velocity)."""
    return str(value).lower() if isinstance(value, bool) or value is None else str(value)


@dataclass(frozen=True)
class FittedScenario:
    """The scenario a policy runs in, and the policy's settings that replaced the scenario's."""

    config: EnvConfig
    applied: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> str:
        """`action_type=velocity, sensors.uav_rays=16`: what was applied."""
        return ", ".join(f"{key}={setting_text(value)}" for key, value in self.applied.items())


def fit_scenario(interface: Mapping[str, Any] | None, config: EnvConfig, explicit: Collection[str],
                 who: str) -> FittedScenario:
    """`config` with the interface settings of the policy `who` applied (module docstring);
    `explicit`: the `--set` keys (dotted) the user gave. ValueError naming both values."""
    if interface is None:  # a scripted policy reads any scenario
        return FittedScenario(config)
    have = interface_record(config)
    applied = {}
    for key, wanted in interface.items():
        if have[key] == wanted:
            continue
        if key in explicit or key.split(".")[0] in explicit:  # the setting, or its whole section
            why = ": a policy cannot adapt to it" if key in FIXED_SETTINGS else " (without the --set, the policy's is applied)"
            raise ValueError(f"--set {key}={setting_text(have[key])} contradicts {who}, which was trained with "
                             f"{key}={setting_text(wanted)}{why}")
        if key in FIXED_SETTINGS:
            raise ValueError(f"{who} was trained for {key}={setting_text(wanted)}, the scenario has "
                             f"{key}={setting_text(have[key])}: a policy cannot adapt to it")
        applied[key] = wanted
    if not applied:
        return FittedScenario(config)
    return FittedScenario(load_config(config, **{k.replace(".", "__"): v for k, v in applied.items()}), applied)
