"""The layout's rules, read from the source: no import cycle among the project's modules (imports at
module level and inside functions alike), the wings' direction climb_env <- agents <- evaluation
<- train (climb_env imports none of the others, agents neither evaluation nor train, evaluation not
train), and inside climb_env the direction of its packages, lowest first:

    base (memory, threads) <- geometry <- flight <- config <- sim <- skins (env, vec_env, rllib, render,
    climb_env/__init__)

each importing only from itself and the ones before it. Why this order:

- base: the modules directly under climb_env that use the standard library only (`memory`'s per-array
  budget, `threads`' OpenMP settings), so that every layer may import them.
- geometry (walls, their segment index and queries, the climber's path, the SHS) is plane geometry:
  it knows nothing of quadrotors, scenarios or steps, and everything above uses it.
- flight (the rigid-body model, the cascade controller) is a quadrotor alone: it takes its
  parameters as plain dataclasses (`QuadrotorParams`, `CascadeGains`) and reads no file.
- config is the scenario as validated data: its sections are geometry's and flight's parameter
  dataclasses plus its own (the reward weights and the action-type names live here, so that a
  scenario is checked without the simulation), and it loads the YAML files (the scenarios and the
  quadrotor presets, `config.presets`).
- sim (the batched core, the task's actions, rewards and ends, the safety filter) is built from a
  config and flies flight's model in geometry's walls.
- the skins (the PettingZoo env, the SB3 VecEnv, RLlib, the renderer) wrap the core.

So the scenario is plain data below the simulation that reads it, and no package imports one
above it: not at module level, and not inside a function (a deferred import is still a dependency).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("climb_env", "agents", "evaluation", "train")
#: What each top-level package may import from the others.
ALLOWED = {
    "climb_env": set(),
    "agents": {"climb_env"},
    "evaluation": {"climb_env", "agents"},
    "train": {"climb_env", "evaluation"},
}
#: climb_env's layers, lowest first: a module imports only from its own and earlier ones (docstring).
CLIMB_ENV_LAYERS = ("base", "geometry", "flight", "config", "sim", "skins")
#: The modules directly under climb_env in the base layer (standard library only); the others there are skins.
CLIMB_ENV_BASE = ("climb_env.memory", "climb_env.threads")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}


def _imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules a file imports anywhere in it (`from a import b` counts a.b if it is a module)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        found |= {n for n in names if n in modules}
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        # A package's __init__ is imported with any of its modules: an edge to a package is an edge
        # to its __init__, and a module imports its parents' __init__ files.
        graph[name] = {m for m in _imports(path, modules) if m != name}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    colour: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        colour[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if colour.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in colour and (found := visit(nxt)):
                return found
        stack.pop()
        colour[node] = 2
        return None

    for node in sorted(graph):
        if node not in colour and (found := visit(node)):
            return found
    return None


def test_no_import_cycle() -> None:
    cycle = _cycle(_graph())
    assert cycle is None, " -> ".join(cycle)


def test_cycle_finder_finds_a_cycle() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


@pytest.mark.parametrize("package", PACKAGES)
def test_wings_import_in_one_direction(package: str) -> None:
    bad = sorted(
        f"{module} imports {target}"
        for module, targets in _graph().items() if module.split(".")[0] == package
        for target in targets
        if target.split(".")[0] != package and target.split(".")[0] not in ALLOWED[package]
    )
    assert not bad, bad


def test_no_private_name_imported_across_modules() -> None:
    """`from a.b import _c` reaches into another module's internals: make the name public instead."""
    modules = _modules()
    bad = []
    for name, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module in modules:
                bad += [f"{name}: {node.module}.{a.name}" for a in node.names
                        if a.name.startswith("_") and not a.name.startswith("__")]
    assert not bad, bad


def _climb_env_layer(module: str) -> int:
    """The index in CLIMB_ENV_LAYERS of a climb_env module: its sub-package's; for the modules directly
    under climb_env and the package's own __init__, base if in CLIMB_ENV_BASE, else the skins'."""
    parts = module.split(".")
    if module in CLIMB_ENV_BASE:
        return CLIMB_ENV_LAYERS.index("base")
    sub = parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in CLIMB_ENV_LAYERS) else "skins"
    return CLIMB_ENV_LAYERS.index(sub)


def _upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """The imports inside climb_env that reach a higher layer than the importing module's."""
    return sorted(
        f"{module} imports {target}"
        for module, targets in graph.items() if module.split(".")[0] == "climb_env"
        for target in targets
        if target.split(".")[0] == "climb_env" and _climb_env_layer(target) > _climb_env_layer(module)
    )


def test_climb_env_packages_import_in_one_direction() -> None:
    bad = _upward_imports(_graph())
    assert not bad, bad


def test_every_climb_env_module_has_a_layer() -> None:
    """A new sub-package must be placed in the order (it would otherwise count as a skin)."""
    subpackages = {p.parent.name for p in (ROOT / "climb_env").glob("*/__init__.py")}
    assert subpackages == set(CLIMB_ENV_LAYERS) - {"base", "skins"}
    assert {m for m in CLIMB_ENV_BASE if m in _modules()} == set(CLIMB_ENV_BASE), "a base module is gone"


def test_layer_check_catches_an_upward_import() -> None:
    graph = {
        "climb_env.memory": set(),
        "climb_env.geometry.wall": {"climb_env.memory"},
        "climb_env.flight.dynamics": {"climb_env.geometry.wall"},
        "climb_env.config.schema": {"climb_env.flight.dynamics", "climb_env.geometry.wall"},
        "climb_env.sim.core": {"climb_env.config.schema"},
        "climb_env.env": {"climb_env.sim.core", "climb_env.render"},
        "climb_env": {"climb_env.env"},
    }
    assert _upward_imports(graph) == []
    graph["climb_env.flight.dynamics"] |= {"climb_env.config.schema"}
    graph["climb_env.config.schema"] |= {"climb_env.sim.task"}
    graph["climb_env.geometry.wall"] |= {"climb_env.env"}
    graph["climb_env.memory"] |= {"climb_env.geometry.wall"}
    assert _upward_imports(graph) == [
        "climb_env.config.schema imports climb_env.sim.task",
        "climb_env.flight.dynamics imports climb_env.config.schema",
        "climb_env.geometry.wall imports climb_env.env",
        "climb_env.memory imports climb_env.geometry.wall",
    ]


def test_imports_inside_functions_count(tmp_path: Path) -> None:
    source = tmp_path / "deferred.py"
    source.write_text(
        "from __future__ import annotations\n\n\n"
        "def load():\n"
        "    from climb_env.config.loading import parse_yaml\n"
        "    import climb_env.sim.task\n"
        "    return parse_yaml, climb_env.sim.task\n"
    )
    modules = _modules()
    assert _imports(source, modules) == {"climb_env.config.loading", "climb_env.sim.task"}
