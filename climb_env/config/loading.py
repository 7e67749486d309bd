"""Loading validated dataclasses from YAML, with errors that name the key and the file.

Every section of a scenario is a dataclass; `load_dataclass` fills one from a
mapping, refusing unknown keys and wrong types, and re-raises a dataclass's
own validation error prefixed with where the value came from. Overrides use
dotted keys (`geometry.dc=4`) from the command line, or `geometry__dc=4` as
Python keyword arguments.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A bad configuration value; the message names the key and its source."""


class NumberLoader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2's float syntax and unique keys: the one loader of every
    YAML file the project reads (scenarios, quadrotor presets, training configs, a run's config).

    YAML 1.1 (PyYAML) reads `1e12`, `1.0e9` (no exponent sign), `nan` and `inf`
    as strings; a config means them as numbers, so they resolve to floats here.
    Only scalars that look like numbers are affected; `true`, `null` and quoted
    strings keep their meaning.

    A key given twice in one mapping (`n_agents: 5` ... `n_agents: 3`) is an error naming the key
    and both lines: PyYAML would keep the last silently, though YAML requires keys to be unique.
    Keys a merge (`<<: *base`) brings in may be overridden, as YAML's merge means.
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        first_seen: dict[Any, yaml.Mark] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                first = first_seen.setdefault(key, key_node.start_mark)
            except TypeError:  # an unhashable key: the base constructor names it
                continue
            again = key_node.start_mark
            if first is not again:
                where = _places(first, again)
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}: on {where[0]} and again on {where[1]}", again
                )
        return super().construct_mapping(node, deep=deep)


def _places(first: yaml.Mark, again: yaml.Mark) -> tuple[str, str]:
    """'line 2', 'line 7'; with the columns when both are on one line (a flow mapping)."""
    if first.line != again.line:
        return f"line {first.line + 1}", f"line {again.line + 1}"
    return (f"line {first.line + 1} column {first.column + 1}", f"line {again.line + 1} column {again.column + 1}")


_FLOAT = re.compile(
    r"""^(?:[-+]?[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+
    |[-+]?\.?(?:inf|Inf|INF)
    |\.?(?:nan|NaN|NAN))$""",
    re.X,
)
NumberLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789.iInN"))


def parse_yaml(text: str) -> Any:
    """Parse YAML text with `NumberLoader` (numbers like `1e9` and `nan` are floats)."""
    return yaml.load(text, Loader=NumberLoader)  # noqa: S506 - a SafeLoader subclass


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Parse a YAML mapping; errors name the file (and the line, for syntax errors)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}): not a YAML config") from None
    try:
        data = parse_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        raise ConfigError(f"{where}: not valid YAML ({getattr(exc, 'problem', exc)})") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of keys, got {type(data).__name__}")
    return data


def _coerce(value: Any, annotation: Any, key: str, source: str) -> Any:
    """Check `value` against a field's annotation, converting int->float where lossless."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(annotation)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _coerce(value, option, key, source)
            except ConfigError as exc:
                errors.append(exc)
        raise errors[0] if len(errors) == 1 else ConfigError(f"{source}: bad value for '{key}': {value!r}")
    if origin is typing.Literal:
        allowed = typing.get_args(annotation)
        if value not in allowed:
            raise ConfigError(f"{source}: '{key}' must be one of {list(allowed)}, got {value!r}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{source}: '{key}' must be a list, got {value!r}")
        args = typing.get_args(annotation)
        item = args[0] if args else Any
        return origin(_coerce(v, item, f"{key}[{i}]", source) for i, v in enumerate(value))
    if origin is dict or annotation is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{source}: '{key}' must be a mapping, got {value!r}")
        return dict(value)
    if dataclasses.is_dataclass(annotation):
        return load_dataclass(annotation, value, source, prefix=key)
    if annotation is Any:
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: '{key}' must be true or false, got {value!r}")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{source}: '{key}' must be a number, got {value!r}")
        if not math.isfinite(value):
            # No setting of a scenario or a run means infinity or NaN.
            raise ConfigError(f"{source}: '{key}' must be a finite number, got {value!r}")
        return float(value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: '{key}' must be an integer, got {value!r}")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: '{key}' must be a string, got {value!r}")
        return value
    return value


def load_dataclass(cls: type[T], data: Any, source: str = "<config>", prefix: str = "") -> T:
    """Build dataclass `cls` from a mapping; unknown keys and bad values name `prefix.key` and `source`."""
    if isinstance(data, cls):
        return data
    where = prefix or cls.__name__
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: '{where}' must be a mapping of keys, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        name = f"{prefix}.{unknown[0]}" if prefix else str(unknown[0])
        raise ConfigError(f"{source}: unknown key '{name}' (allowed under '{where}': {sorted(fields)})")
    kwargs = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else name
        kwargs[name] = _coerce(value, hints[name], key, source)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{source}: bad value under '{where}': {exc}") from exc


def set_dotted(data: dict[str, Any], dotted_key: str, value: Any) -> None:
    """Set `data['a']['b'] = value` for the key 'a.b', creating sections as needed."""
    parts = dotted_key.split(".")
    node = data
    for part in parts[:-1]:
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        elif not isinstance(child, dict):
            raise ConfigError(f"override '{dotted_key}': '{part}' is a value, not a section")
        node = child
    node[parts[-1]] = value


def parse_set_option(text: str) -> tuple[str, Any]:
    """Split a command-line `key=value` (the value parsed as YAML: 3, 0.5, true, [1, 2])."""
    if "=" not in text:
        raise ConfigError(f"--set expects key=value, got {text!r}")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"--set expects key=value, got {text!r}")
    try:
        return key, parse_yaml(raw)
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {key}: cannot parse value {raw!r}") from exc


def merge_overrides(data: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of `data` with overrides applied; keys may be dotted ('a.b') or use '__' ('a__b')."""
    merged = _deep_copy(data)
    for key, value in overrides.items():
        dotted = key.replace("__", ".")
        if isinstance(value, Mapping):
            for sub_key, sub_value in _flatten(value, dotted):
                set_dotted(merged, sub_key, sub_value)
        else:
            set_dotted(merged, dotted, value)
    return merged


def _flatten(mapping: Mapping[str, Any], prefix: str) -> list[tuple[str, Any]]:
    items: list[tuple[str, Any]] = []
    for key, value in mapping.items():
        dotted = f"{prefix}.{key}"
        if isinstance(value, Mapping):
            items.extend(_flatten(value, dotted))
        else:
            items.append((dotted, value))
    return items


def _deep_copy(data: Any) -> Any:
    if isinstance(data, Mapping):
        return {k: _deep_copy(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_deep_copy(v) for v in data]
    return data


def to_plain_dict(obj: Any) -> Any:
    """A dataclass tree as plain YAML-ready data (tuples become lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, (list, tuple)):
        return [to_plain_dict(v) for v in obj]
    if isinstance(obj, Mapping):
        return {k: to_plain_dict(v) for k, v in obj.items()}
    return obj
