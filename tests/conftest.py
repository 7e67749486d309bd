"""Shared fixtures: the packaged scenarios by name, and fast env and config factories.

Scenarios are named as the package ships them (`"paper"`, `"rugged"`, see
`climb_env.config.packaged`), so no test depends on the working directory.

Hypothesis profiles (`HYPOTHESIS_PROFILE`): `dev`, the default, draws new
examples each run, so local runs keep exploring; `ci` (set by `.ci/run`) draws
the same examples for the same code, so a CI verdict depends on the change and
not on the draw. A failure prints the blob that replays it.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any, Callable

import pytest
from hypothesis import settings

import climb_env
from climb_env.config.packaged import packaged_names

if TYPE_CHECKING:  # the env and its kernels load on first use, not for every test module
    from climb_env.config.schema import EnvConfig
    from climb_env.env import ClimbParallelEnv

settings.register_profile("dev", print_blob=True)
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))

#: Short episodes and a small cached wall pool: env API and robustness tests, fast to reset.
SHORT_EPISODES = {"episode_seconds": 2.0, "wall_pool_size": 4}
#: A coarse physics rate and a short wall: kernel-versus-reference comparisons, cheap per step.
COARSE_PHYSICS = {"physics_rate": 100.0, "wall__length": 60.0}


@pytest.fixture(params=packaged_names("scenarios"))
def scenario(request: pytest.FixtureRequest) -> str:
    """Each packaged scenario's name in turn."""
    return request.param


@pytest.fixture
def short_env() -> Callable[..., ClimbParallelEnv]:
    """`short_env(**overrides)`: the paper's scenario as a ParallelEnv with `SHORT_EPISODES`."""
    def make(**overrides: Any) -> ClimbParallelEnv:
        return climb_env.parallel_env("paper", **{**SHORT_EPISODES, **overrides})

    return make


@pytest.fixture
def short_config() -> Callable[..., EnvConfig]:
    """`short_config(**overrides)`: the paper's scenario with `SHORT_EPISODES`."""
    return lambda **overrides: climb_env.load_config("paper", **{**SHORT_EPISODES, **overrides})


@pytest.fixture
def coarse_config() -> Callable[..., EnvConfig]:
    """`coarse_config(**overrides)`: the paper's scenario with `COARSE_PHYSICS`."""
    return lambda **overrides: climb_env.load_config("paper", **{**COARSE_PHYSICS, **overrides})


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Tests marked `early` first (otherwise in order): `pytest -n 2` hands tests out in this order,
    so a long one (the fresh-venv wheel test) runs on one worker beside the rest, not after it."""
    items.sort(key=lambda item: item.get_closest_marker("early") is None)
