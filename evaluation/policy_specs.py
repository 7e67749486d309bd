"""`climb-eval`'s `--policy` and `--policy-option` flags, read into one `PolicySpec` per policy.

    --policy NAME                          a policy by name (`evaluation.registry`) or a policy file
    --policy NAME:KEY=VALUE[,KEY=VALUE]    with options (only the scripted policies take any)
    --policy-option KEY=VALUE              an option of the only policy listed (as before)
    --policy-option NAME.KEY=VALUE         an option of every listed policy called NAME

`--policy` may be given several times (a paired comparison, `evaluation.paired`); the same
name may appear with different options, e.g. `--policy baseline --policy baseline:buffer=0.5`.
Values are read as YAML (0.5, true, off, [1, 2]). A `--policy` value is split at its first ':'
only when what comes before is a known policy name (a policy file's path may hold a ':'), and
its options at the commas that start a `KEY=`. Each policy's label (its table column and its
key in metrics.json) is its name, followed by `:` and its options as given when it has any.
Every mistake is a ValueError naming the flag and its value: an option for a policy not listed,
an unprefixed option when several are, an option given twice, a policy listed twice.
"""

from __future__ import annotations

import re
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: A comma that starts another KEY= (not one inside a value such as [1, 2]).
_OPTION_SEPARATOR = re.compile(r",(?=\s*[A-Za-z_]\w*\s*=)")


@dataclass
class PolicySpec:
    """One `--policy`: the name `evaluation.registry.make_policy` resolves, and its options."""

    name: str
    options: dict[str, Any] = field(default_factory=dict)
    given: list[str] = field(default_factory=list)  #: the options' KEY=VALUE texts, in the order given

    @property
    def label(self) -> str:
        return self.name if not self.given else f"{self.name}:{','.join(self.given)}"

    def add(self, key: str, value: Any, given: str, culprit: str) -> None:
        """Option `key` = `value`, written `given` in the label; `culprit`: the flag that gave it."""
        if key in self.options:
            raise ValueError(f"{culprit}: option {key} of --policy {self.name} is given twice")
        self.options[key] = value
        self.given.append(given)


def _option(text: str, flag: str) -> tuple[str, Any]:
    from climb_env.config.loading import parse_set_option

    try:
        return parse_set_option(text)
    except ValueError as exc:
        raise ValueError(str(exc).replace("--set", flag)) from None


def _split_policy(text: str, known: Collection[str]) -> PolicySpec:
    name, sep, rest = text.partition(":")
    if not sep or name not in known or Path(text).exists():
        return PolicySpec(text)
    spec = PolicySpec(name)
    if not rest.strip():
        raise ValueError(f"--policy {text}: no option after ':' (expected {name}:KEY=VALUE[,KEY=VALUE])")
    for item in _OPTION_SEPARATOR.split(rest):
        key, value = _option(item.strip(), f"--policy {name}:")
        spec.add(key, value, item.strip(), f"--policy {text}")
    return spec


def parse_policy_specs(policies: Sequence[str], options: Sequence[str], known: Collection[str]) -> list[PolicySpec]:
    """The `--policy` values with their options (module docstring); `known`: the policy names."""
    if not policies:
        raise ValueError("--policy: at least one is required")
    specs = [_split_policy(text, known) for text in policies]
    names = [s.name for s in specs]
    for text in options:
        key, value = _option(text, "--policy-option")
        target, dot, own_key = key.rpartition(".")
        if not dot:
            if len(specs) > 1:
                raise ValueError(
                    f"--policy-option {text}: {len(specs)} policies are listed; say which, e.g. "
                    f"--policy-option {names[0]}.{text} or --policy {names[0]}:{text}")
            specs[0].add(key, value, text, f"--policy-option {text}")
            continue
        if target not in names:
            raise ValueError(f"--policy-option {text}: {target} is not a listed --policy (listed: {', '.join(names)})")
        for spec in specs:
            if spec.name == target:
                spec.add(own_key, value, f"{own_key}={text.split('=', 1)[1]}", f"--policy-option {text}")
    labels = [s.label for s in specs]
    for label in labels:
        if labels.count(label) > 1:
            raise ValueError(f"--policy {label}: listed twice (the same policy with the same options)")
    return specs
