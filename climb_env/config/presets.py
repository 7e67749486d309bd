"""The quadrotor presets: a `QuadrotorParams` from a packaged YAML file (`quadrotors/<name>.yaml`) or a path.

Reading files is config's business: `climb_env.flight` takes its parameters as the plain dataclass and
imports nothing of config (the import order `tests/test_layout.py` checks).
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

from climb_env.config.loading import read_yaml
from climb_env.config.packaged import packaged_file, packaged_names
from climb_env.flight.dynamics import QuadrotorParams

#: The preset of `QuadrotorParams()`'s defaults (and of a scenario that names none).
DEFAULT_PRESET = "hummingbird"


def load_quadrotor_params(name_or_path: str | Path = DEFAULT_PRESET) -> QuadrotorParams:
    """Load a packaged preset (``climb_env/config/quadrotors/<name>.yaml``) or a YAML file path.

    The YAML holds the fields of ``QuadrotorParams`` (unknown keys are an error).
    """
    path: Path | None = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = packaged_file("quadrotors", str(name_or_path))
    if path is None or not path.is_file():
        known = packaged_names("quadrotors")
        raise ValueError(f"name_or_path: no quadrotor preset {str(name_or_path)!r} (known: {known})")
    data = read_yaml(path)  # errors name the file and line (a duplicated key, a YAML syntax error)
    allowed = {f.name for f in fields(QuadrotorParams)}
    unknown = set(data) - allowed
    if unknown:
        raise ValueError(f"{path.name}: unknown QuadrotorParams field(s) {sorted(unknown)}")
    data.setdefault("name", path.stem)
    return QuadrotorParams(**data)
