"""Pre-check of what rcl parses from the command line: ``--params-file`` files and ``-p`` rules (no rclpy).

rcl parses every ``--params-file`` and every ``-p NAME:=VALUE`` while the process initialises ROS, before
any node code runs, and fails with a traceback-only error. btc_common.node_common.run_node runs these
checks before rclpy.init, so a params file or rule rcl would refuse makes the node exit with status 2 and
one line naming the path or the dotted key (:class:`~btc_common.param_spec.ParameterError`).

No rclpy import here: this is core code.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from .param_spec import ParameterError
from .params_io import ROS_PARAMS_KEY, ParameterFileError, read_yaml_file, yaml_error_text


def check_ros_params_file(path: str | Path) -> None:
    """Raise :class:`ParameterError` naming the path or the dotted key unless rcl can load this params file.

    rcl parses every ``--params-file`` while the process initialises ROS, before any node code runs, and
    fails with a traceback-only error; this check runs first and names the culprit. Rules (rcl's
    rcl_yaml_param_parser): the file exists and is YAML without aliases; the top level maps node names (or
    ``/**``, or namespaces nesting node names) to a mapping that is exactly ``{ros__parameters: {...}}``;
    parameters are mappings (nested names), scalars, or lists of scalars of one type (bool, integer,
    float or string: ``[1.0, 2]`` and ``[1.0, "a"]`` are both refused by rcl); a parameter must have a value.
    """
    path = Path(path)
    doc = read_yaml_file(path)
    text = path.read_text()
    if any(isinstance(ev, yaml.AliasEvent) for ev in yaml.parse(text)):
        raise ParameterFileError(path, "YAML aliases (*name) are not supported in ROS parameter files")
    if doc is None:
        return  # an empty file sets nothing (rcl accepts it)
    if not isinstance(doc, Mapping):
        raise ParameterFileError(path, "top level must be a mapping of node names to 'ros__parameters'")
    if ROS_PARAMS_KEY in doc:
        raise ParameterFileError(path, f"'{ROS_PARAMS_KEY}' needs a node name (or '/**') above it")
    _check_node_tree(doc, "", path)


def _check_node_tree(tree: Mapping[Any, Any], where: str, path: Path) -> None:
    for key, body in tree.items():
        node = f"{where}/{key}".replace("//", "/") if where else str(key)
        if not isinstance(body, Mapping):
            raise ParameterError(node, f"in {path}: section must contain '{ROS_PARAMS_KEY}' (a mapping)")
        if ROS_PARAMS_KEY in body:
            if len(body) != 1:
                other = sorted(str(k) for k in body if k != ROS_PARAMS_KEY)[0]
                raise ParameterError(node, f"in {path}: '{other}' beside '{ROS_PARAMS_KEY}' (only "
                                           f"'{ROS_PARAMS_KEY}' may be there)")
            params = body[ROS_PARAMS_KEY]
            if not isinstance(params, Mapping):
                raise ParameterError(node, f"in {path}: '{ROS_PARAMS_KEY}' must be a mapping of parameters")
            _check_parameter_tree(params, "", f"{path} ({node})")
        else:
            _check_node_tree(body, node, path)  # a namespace level


def _check_parameter_tree(params: Mapping[Any, Any], prefix: str, where: str) -> None:
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            if not value:
                raise ParameterError(name, f"in {where}: empty mapping (no value)")
            _check_parameter_tree(value, name + ".", where)
        else:
            check_ros_parameter_value(name, value, where)


def _scalar_kind(v: Any) -> str:
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, int):
        return "integer"
    if isinstance(v, float):
        return "float"
    return "string"


def check_ros_parameter_value(name: str, value: Any, where: str) -> None:
    """Raise :class:`ParameterError` for ``name`` unless rcl accepts ``value`` (parsed YAML) as a parameter."""
    if value is None:
        raise ParameterError(name, f"in {where}: no value")
    if isinstance(value, list):
        if any(isinstance(v, (list, Mapping)) or v is None for v in value):
            raise ParameterError(name, f"in {where}: a list parameter holds scalars only (got {value!r})")
        kinds = sorted({_scalar_kind(v) for v in value})
        if len(kinds) > 1:
            hint = " (write 1.0, not 1, in a float list)" if kinds == ["float", "integer"] else ""
            raise ParameterError(name, f"in {where}: the list mixes {' and '.join(kinds)} values (got {value!r}); "
                                       f"a ROS list parameter has one type{hint}")


def check_ros_parameter_override(rule: str) -> None:
    """Check a ``-p name:=value`` rule of the command line the way rcl parses it (value as YAML)."""
    name, sep, text = rule.partition(":=")
    if not sep or not name:
        raise ParameterError(rule, "a parameter override is NAME:=VALUE")
    if not text.strip():
        raise ParameterError(name, f"-p {rule}: no value")
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(name, f"-p value {text!r} is not valid YAML: {yaml_error_text(exc)}") from exc
    if value is None:
        return  # 'null' / '~': rcl takes the text as given
    if isinstance(value, Mapping):
        raise ParameterError(name, f"-p value {text!r} is a mapping: set nested names one by one (-p a.b:=1)")
    check_ros_parameter_value(name, value, f"-p {rule}")
