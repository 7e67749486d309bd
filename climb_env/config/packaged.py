"""The YAML files installed with the package: quadrotor presets and scenarios, found by name.

They are package data of `climb_env.config` (`quadrotors/<name>.yaml`, `scenarios/<name>.yaml`),
read through `importlib.resources`, so an installed wheel finds them from any working directory.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path
from typing import Literal

from climb_env.config.loading import ConfigError

Kind = Literal["quadrotors", "scenarios"]
YAML_SUFFIXES = (".yaml", ".yml")


def _folder(kind: Kind) -> Path:
    """The installed folder of one kind; a real directory, which a scenario's relative
    `wall_file` is resolved against."""
    folder = files("climb_env.config") / kind
    if not isinstance(folder, Path):  # a zipped install: nothing to resolve wall files against
        raise RuntimeError(f"climb_env.config/{kind} is not a folder on disk ({folder!r})")
    return folder


def packaged_names(kind: Kind) -> list[str]:
    """The names of the packaged YAML files of one kind, sorted."""
    return sorted(p.stem for p in _folder(kind).iterdir() if p.suffix in YAML_SUFFIXES)


def packaged_file(kind: Kind, name: str) -> Path | None:
    """The packaged `<kind>/<name>.yaml`, or None if there is none of that name."""
    path = _folder(kind) / f"{name}.yaml"
    return path if path.is_file() else None


def looks_like_name(text: str) -> bool:
    """True for a bare name (`paper`): no path separator and no YAML suffix."""
    return "/" not in text and "\\" not in text and not text.endswith(YAML_SUFFIXES)


def scenario_file(config: str | Path) -> Path:
    """The YAML file a scenario argument means: a packaged scenario for a bare name that is not
    an existing file (`"paper"`), else the path as given. An unknown name is a ConfigError
    listing the known ones."""
    path = Path(config)
    if not isinstance(config, str) or path.exists() or not looks_like_name(config):
        return path
    found = packaged_file("scenarios", config)
    if found is None:
        raise ConfigError(
            f"no scenario {config!r}: not a file, and not a packaged scenario "
            f"(known: {', '.join(packaged_names('scenarios'))})"
        )
    return found
