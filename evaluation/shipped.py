"""The trained policies installed with the package, found by name (torch-free).

Each is a folder `evaluation/policies/<name>/` (package data) holding `policy.pt` (the
checkpoint `train.checkpoint.load_policy` reads) and its README, training config and curves.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

CHECKPOINT = "policy.pt"


def _policies_folder() -> Path:
    folder = files("evaluation") / "policies"
    if not isinstance(folder, Path):  # a zipped install: torch.load needs a file on disk
        raise RuntimeError(f"evaluation/policies is not a folder on disk ({folder!r})")
    return folder


def shipped_policy_names() -> list[str]:
    """The names of the shipped policies (folders holding a `policy.pt`), sorted."""
    folder = _policies_folder()
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir() if (p / CHECKPOINT).is_file())


def shipped_policy(name: str) -> Path:
    """The `policy.pt` of the shipped policy `name`; ValueError listing the known names."""
    known = shipped_policy_names()
    if name not in known:
        raise ValueError(f"no shipped policy {name!r} (known: {', '.join(known) or 'none'})")
    return _policies_folder() / name / CHECKPOINT
