"""Policies by name, for `climb-eval --policy` and scripts: adding one is one line in `POLICIES`.

A name resolves, in order, to: an entry of `POLICIES` (the scripted policies and `random`),
a shipped trained policy (`evaluation.shipped`), or a policy file path (`evaluation.policy_file`).
Anything else fails listing the known names. `policy_interface` gives the env interface a
trained policy records (`evaluation.policy_interface`), None for a scripted one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

from agents.baseline import BaselineParams, FormationBaseline
from agents.baseline_plus import BaselinePlus, PlusParams
from climb_env.config.schema import EnvConfig
from evaluation.adapters import ArrayPolicy, RandomPolicy, ScriptedPolicy
from evaluation.runner import BatchPolicy
from evaluation.shipped import shipped_policy, shipped_policy_names

#: A factory: (scenario, options from --policy-option) -> a BatchPolicy; ValueError on bad options.
PolicyFactory = Callable[[EnvConfig, dict[str, Any]], BatchPolicy]


def scripted(planner: type, params: type, **fixed: Any) -> PolicyFactory:
    """A factory for a planner class `planner(env_view, params(**fixed, **options))`, one per slot."""
    # A params class may keep fields that are not options (nested settings): `option_names()` says which are.
    names = params.option_names() if hasattr(params, "option_names") else [f.name for f in fields(params)]
    allowed = set(names) - set(fixed)

    def factory(config: EnvConfig, options: dict[str, Any]) -> BatchPolicy:
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise ValueError(f"--policy-option {unknown[0]}: unknown (allowed: {', '.join(sorted(allowed))})")
        chosen = params(**fixed, **options)
        return ScriptedPolicy(planner.__name__, lambda view: planner(view, chosen))

    return factory


def _random(config: EnvConfig, options: dict[str, Any]) -> BatchPolicy:
    if options:
        raise ValueError(f"--policy-option {next(iter(options))}: the random policy takes no options")
    return RandomPolicy()


POLICIES: dict[str, PolicyFactory] = {
    "baseline": scripted(FormationBaseline, BaselineParams, method="heuristic"),
    "baseline-nlp": scripted(FormationBaseline, BaselineParams, method="nlp"),
    "baseline-plus": scripted(BaselinePlus, PlusParams),
    "random": _random,
}


def known_policy_names() -> list[str]:
    """The registry's names, then the shipped policies'."""
    return [*POLICIES, *shipped_policy_names()]


def policy_interface(name: str) -> dict[str, Any] | None:
    """The env interface the trained policy `name` records (`evaluation.policy_interface`), or
    None: a scripted policy reads any scenario, and a name that is no policy is `make_policy`'s
    to refuse. PolicyFileError (a ValueError) for a damaged file."""
    if name in POLICIES:
        return None
    path = shipped_policy(name) if name in shipped_policy_names() else Path(name)
    if not path.exists():
        return None
    from evaluation.policy_file import read_interface  # torch: only for learned policies

    return read_interface(path)


def learned_policy(path: str | Path, config: EnvConfig) -> BatchPolicy:
    """The trained policy in the policy file (or run folder) `path`, checked against `config`."""
    from evaluation.policy_file import load_policy  # torch: only for learned policies

    policy = load_policy(path, config)
    return ArrayPolicy(str(path), policy.act)


def make_policy(name: str, config: EnvConfig, options: dict[str, Any] | None = None) -> BatchPolicy:
    """The policy called `name` (module docstring) for `config`; ValueError naming the problem."""
    options = options or {}
    if name in POLICIES:
        try:
            return POLICIES[name](config, options)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"--policy {name}: {exc}") from None
    if options:
        raise ValueError(f"--policy-option {next(iter(options))}: a trained policy ({name}) takes no options")
    if name in shipped_policy_names():
        return learned_policy(shipped_policy(name), config)
    if Path(name).exists():
        return learned_policy(name, config)
    raise ValueError(
        f"--policy {name!r}: not one of {', '.join(known_policy_names())}, and no such policy file"
    )
