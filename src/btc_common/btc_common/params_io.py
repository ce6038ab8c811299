"""Strict loading of ROS 2 parameter YAML files into typed, frozen dataclasses.

Each package keeps its parameters in one ``config/`` YAML in params-file format (``<node or /**>:
ros__parameters: {...}``), so the same file can be passed to a node with ``--ros-args --params-file``; the cores
load it through this module and the nodes declare the same keys. Unknown keys, missing keys, wrong types and
out-of-range values are errors naming the dotted key (a typo must never silently become a default):
:class:`ParameterError` (from param_spec) for a key or value, :class:`ParameterFileError` for an unusable file.
:func:`dataclass_from_dict` applies each field's metadata. No rclpy import here: this is core code.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from .param_spec import ParameterError, spec_of

ROS_PARAMS_KEY = "ros__parameters"
WILDCARD_NODE = "/**"


class ParameterFileError(ParameterError):
    """A parameter file as a whole is unusable (missing, unreadable, not YAML, wrong layout); ``key`` is its path."""

    def __init__(self, path: str | Path, message: str):
        self.key = str(path)
        ValueError.__init__(self, f"parameter file '{path}': {message}")


def yaml_error_text(exc: yaml.YAMLError) -> str:
    """One line: what the YAML parser found and where (line/column, 1-based)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return " ".join(f"{problem}{where}".split())


def read_yaml_file(path: str | Path) -> Any:
    """The YAML document of a parameter file; ParameterError naming the path if missing, unreadable or invalid."""
    path = Path(path)
    if not path.exists():
        raise ParameterFileError(path, "does not exist")
    if not path.is_file():
        raise ParameterFileError(path, "is not a regular file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterFileError(path, f"cannot be read: {exc}") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterFileError(path, f"not valid YAML: {yaml_error_text(exc)}") from exc


def read_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read a ROS 2 params file and return ``{node_name: ros__parameters dict}``."""
    path = Path(path)
    doc = read_yaml_file(path)
    if not isinstance(doc, dict):
        raise ParameterFileError(path, "top level must be a mapping of node names")
    sections: dict[str, dict[str, Any]] = {}
    for node, body in doc.items():
        if not isinstance(body, dict) or set(body) != {ROS_PARAMS_KEY}:
            raise ParameterError(str(node), f"section must contain exactly '{ROS_PARAMS_KEY}'")
        params = body[ROS_PARAMS_KEY] or {}
        if not isinstance(params, dict):
            raise ParameterError(str(node), f"'{ROS_PARAMS_KEY}' must be a mapping")
        sections[str(node)] = params
    return sections


def node_section(sections: Mapping[str, Mapping[str, Any]], node_name: str) -> dict[str, Any]:
    """Merge the ``/**`` section with the node's own section (node keys win), as ROS does."""
    merged: dict[str, Any] = {}
    for name in (WILDCARD_NODE, node_name, "/" + node_name):
        if name in sections:
            merged = deep_merge(merged, sections[name])
    return merged


def deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{'a': {'b': 1}}`` -> ``{'a.b': 1}`` (ROS parameter names of nested YAML)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, v in flat.items():
        parts = name.split(".")
        cur = out
        for p in parts[:-1]:
            cur = cur.setdefault(p, {})
        cur[parts[-1]] = v
    return out


def _coerce(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ParameterError(key, f"expected a mapping, got {type(value).__name__}")
        return dataclass_from_dict(tp, value, prefix=key + ".")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ParameterError(key, f"expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ParameterError(key, f"expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ParameterError(key, f"expected true/false, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(key, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(key, f"must be finite (got {value!r})")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(key, f"expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ParameterError(key, f"expected a string, got {value!r}")
        return value
    raise TypeError(f"unsupported parameter type {tp!r} for {key}")


def dataclass_from_dict(cls: type, data: Mapping[str, Any], prefix: str = ""):
    """Build dataclass ``cls`` from ``data``; every field is required and no extra key is allowed.

    Each value is type-checked, then checked against its field's :class:`ParamSpec`; the class's
    ``__post_init__`` adds the cross-field checks (raising :class:`ParameterError` with the field name,
    re-raised here with the full dotted key).
    """
    if not isinstance(data, Mapping):
        raise ParameterError(prefix.rstrip(".") or cls.__name__, "expected a mapping")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ParameterError(prefix + unknown[0], f"unknown key (valid keys: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, f in fields.items():
        key = prefix + name
        if name not in data:
            raise ParameterError(key, "missing")
        kwargs[name] = _coerce(hints[name], data[name], key)
        spec = spec_of(f)
        if spec is not None:
            spec.check(kwargs[name], key)
    try:
        return cls(**kwargs)
    except ParameterError as exc:
        if exc.key.startswith(prefix) or not prefix:
            raise
        raise ParameterError(prefix + exc.key, str(exc).split(": ", 1)[1]) from exc


def dataclass_to_dict(obj) -> dict[str, Any]:
    """Inverse of :func:`dataclass_from_dict` with lists for tuples (YAML/ROS friendly)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = dataclass_to_dict(v)
        elif isinstance(v, tuple):
            out[f.name] = list(v)
        else:
            out[f.name] = v
    return out


def package_config_path(package: str, filename: str | None = None) -> Path:
    """Path of ``config/<package>.yaml``: installed share dir if found, else the source tree."""
    filename = filename or f"{package}.yaml"
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory(package)) / "config" / filename
        if p.is_file():
            return p
    except Exception:  # not installed (e.g. source-tree unit tests): fall through
        pass
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "src" / package / "config" / filename
        if cand.is_file():
            return cand
        cand = parent / package / "config" / filename
        if cand.is_file():
            return cand
    raise ParameterError(filename, f"cannot find config/{filename} of package {package}")
