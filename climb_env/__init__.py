"""climb-formation: a PettingZoo environment of camera quadrotors filming a climber.

    import climb_env
    env = climb_env.parallel_env("paper")        # PettingZoo ParallelEnv; a packaged scenario or a YAML path
    venv = climb_env.make_vec_env(64, "rugged")   # SB3 VecEnv, 64 * n slots
"""

from __future__ import annotations

from typing import Any

__all__ = ["parallel_env", "make_vec_env", "EnvConfig", "load_config"]

# Lazy, so that `import climb_env.geometry.wall` does not pull in torch and the whole env.
_EXPORTS = {
    "parallel_env": ("climb_env.env", "parallel_env"),
    "make_vec_env": ("climb_env.vec_env", "make_vec_env"),
    "EnvConfig": ("climb_env.config.schema", "EnvConfig"),
    "load_config": ("climb_env.config.schema", "load_config"),
}


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'climb_env' has no attribute {name!r}")
    import importlib

    module, attr = _EXPORTS[name]
    return getattr(importlib.import_module(module), attr)
