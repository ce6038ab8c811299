"""Strict loading of ROS 2 parameter YAML files into typed, frozen dataclasses that describe themselves.

Every BTC package keeps its parameters in one YAML file under ``config/``, written in the ROS 2
params-file format (``<node or /**>: ros__parameters: {...}``) so that the same file can be passed
to a node with ``--ros-args --params-file``. The cores load it through this module; the nodes
declare the same keys as ROS parameters. Unknown keys, missing keys, wrong types and out-of-range
values are errors that name the offending key (a typo must never silently become a default).

Each field of a parameter dataclass carries its metadata (the generate_parameter_library schema,
without the library)::

    @params_dataclass
    class MpcParams:
        tilt_max_rad: float = param("tilt limit of the position loop", "rad", gt=0, lt=math.pi / 2)

``param(...)`` is ``field(metadata=meta(...))``. :meth:`ParamSpec.check` validates a value from that
metadata (bounds ``gt/ge/lt/le``, per element for tuples; ``choices``; ``prefixes``; ``min_len``;
``ordered``; ``topic``), :func:`dataclass_from_dict` applies it with the dotted key in every error, and
``@params_dataclass`` applies it on every construction (also ``dataclasses.replace``) before the class's
own ``__post_init__``, which keeps only the cross-field checks. The nodes turn the same metadata into
ROS ParameterDescriptors (btc_common.parameter_descriptors).

No rclpy import here: this is core code.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

ROS_PARAMS_KEY = "ros__parameters"
WILDCARD_NODE = "/**"


class ParameterError(ValueError):
    """A parameter file or value is invalid; ``key`` is the dotted name of the culprit."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"parameter '{key}': {message}")


class ParameterFileError(ParameterError):
    """A parameter file as a whole is unusable (missing, unreadable, not YAML, wrong layout); ``key`` is its path."""

    def __init__(self, path: str | Path, message: str):
        self.key = str(path)
        ValueError.__init__(self, f"parameter file '{path}': {message}")


# ---------------------------------------------------------------------------------------------
# Field metadata: unit, description and the per-field rules
# ---------------------------------------------------------------------------------------------

SPEC_KEY = "btc_param"
DIMENSIONLESS = "1"  # unit of ratios, fractions, gains without a unit and counts
TOPIC_RULE = "a topic name (relative to the node's namespace, or absolute)"


def is_topic_name(name: str) -> bool:
    """Non-empty, no trailing '/', no blanks (the node resolves relative names in its namespace)."""
    return bool(name) and not name.endswith("/") and not any(c.isspace() for c in name)


def _num(v: float) -> str:
    return f"{v:.6g}"


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """What one parameter means and which values it accepts (see :func:`meta`)."""

    description: str
    unit: str = ""
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] = ()
    prefixes: tuple[str, ...] = ()
    min_len: int | None = None
    ordered: bool = False
    topic: bool = False
    constraints: str = ""

    @property
    def lower(self) -> tuple[float, bool]:
        """(bound, inclusive); -inf when unbounded."""
        return (self.gt, False) if self.gt is not None else (-math.inf if self.ge is None else self.ge, True)

    @property
    def upper(self) -> tuple[float, bool]:
        return (self.lt, False) if self.lt is not None else (math.inf if self.le is None else self.le, True)

    @property
    def has_bounds(self) -> bool:
        return math.isfinite(self.lower[0]) or math.isfinite(self.upper[0])

    def bounds_text(self) -> str:
        """``in (0, 1.5708]``, ``> 0``, ``<= 10`` or "" (the wording of the errors)."""
        (lo, lo_in), (hi, hi_in) = self.lower, self.upper
        if math.isfinite(lo) and math.isfinite(hi):
            return f"in {'[' if lo_in else '('}{_num(lo)}, {_num(hi)}{']' if hi_in else ')'}"
        if math.isfinite(lo):
            return f"{'>=' if lo_in else '>'} {_num(lo)}"
        if math.isfinite(hi):
            return f"{'<=' if hi_in else '<'} {_num(hi)}"
        return ""

    def rules(self, sequence: bool = False) -> list[str]:
        """Every rule in words (for errors and ROS ``additional_constraints``)."""
        each = "each value must be" if sequence else "must be"
        out = []
        if self.bounds_text():
            out.append(f"{each} {self.bounds_text()}")
        if self.choices:
            out.append(f"{each} one of {', '.join(self.choices)}")
        if self.prefixes:
            what = "each value must" if sequence else "must"
            out.append(f"{what} start with {' or '.join(repr(p) for p in self.prefixes)}")
        if self.topic:
            out.append(f"{each} {TOPIC_RULE}")
        if self.min_len:
            out.append(f"at least {self.min_len} value(s)" if sequence else "must not be empty")
        if self.ordered:
            out.append("values must be non-decreasing ([min, max] with min <= max)")
        if self.constraints:
            out.append(self.constraints)
        return out

    def check(self, value: Any, key: str) -> None:
        """Raise :class:`ParameterError` for ``key`` unless ``value`` (scalar or tuple) obeys this spec."""
        sequence = isinstance(value, (tuple, list))
        items = list(value) if sequence else [value]
        if self.min_len is not None and len(value) < self.min_len:
            raise ParameterError(key, f"must have at least {self.min_len} value(s)" if sequence
                                 else "must not be empty")
        for i, v in enumerate(items):
            where = f" at index {i}" if sequence else ""
            self._check_item(v, key, "each value must be" if sequence else "must be", f" (got {v!r}{where})")
        if self.ordered and any(b < a for a, b in zip(items, items[1:], strict=False)):
            raise ParameterError(key, f"must be [min, max] with min <= max (got {list(items)})")

    def _check_item(self, v: Any, key: str, must: str, got: str) -> None:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if not math.isfinite(v):
                raise ParameterError(key, f"{must} finite{got}")
            (lo, lo_in), (hi, hi_in) = self.lower, self.upper
            if not ((v >= lo if lo_in else v > lo) and (v <= hi if hi_in else v < hi)):
                raise ParameterError(key, f"{must} {self.bounds_text()}{got}")
        if isinstance(v, str):
            if self.choices and v not in self.choices:
                raise ParameterError(key, f"{must} one of {', '.join(self.choices)}{got}")
            if self.prefixes and not v.startswith(self.prefixes):
                raise ParameterError(key, f"must start with {' or '.join(repr(p) for p in self.prefixes)}{got}")
            if self.topic and not is_topic_name(v):
                raise ParameterError(key, f"{must} {TOPIC_RULE}{got}")


def meta(description: str, unit: str = "", *, gt: float | None = None, ge: float | None = None,
         lt: float | None = None, le: float | None = None, choices: tuple[str, ...] = (),
         prefixes: tuple[str, ...] | str = (), min_len: int | None = None, ordered: bool = False,
         topic: bool = False, constraints: str = "") -> dict[str, ParamSpec]:
    """Field metadata of a parameter: ``field(metadata=meta("tilt limit", "rad", gt=0, lt=pi / 2))``.

    ``description``: one line; ``unit``: SI symbol (``DIMENSIONLESS`` = "1" for ratios and counts, "" for
    strings and switches). Bounds: ``gt``/``ge`` (exclusive/inclusive lower), ``lt``/``le`` (upper); on a
    tuple they hold for each element. ``choices``: allowed strings (each element of a tuple of strings);
    ``prefixes``: a string (each element) must start with one of them; ``min_len``: shortest tuple (or
    1 for a non-empty string); ``ordered``: elements non-decreasing (a [min, max] range); ``topic``: a
    topic name (:data:`TOPIC_RULE`, each element of a tuple);
    ``constraints``: the cross-field rules checked in ``__post_init__``, in words.
    """
    if not description or "\n" in description:
        raise ValueError("a parameter needs a one-line description")
    if (gt is not None and ge is not None) or (lt is not None and le is not None):
        raise ValueError("give one lower bound (gt or ge) and one upper bound (lt or le)")
    prefixes = (prefixes,) if isinstance(prefixes, str) else tuple(prefixes)
    return {SPEC_KEY: ParamSpec(description, unit, gt, ge, lt, le, tuple(choices), prefixes, min_len, ordered,
                                topic, constraints)}


def param(description: str, unit: str = "", **rules: Any) -> Any:
    """A dataclass field with :func:`meta` metadata (no default: every parameter comes from the YAML)."""
    return dataclasses.field(metadata=meta(description, unit, **rules))


def spec_of(f: dataclasses.Field) -> ParamSpec | None:
    return f.metadata.get(SPEC_KEY)


def check_fields(obj: Any) -> None:
    """Apply every field's :class:`ParamSpec` to the values of dataclass instance ``obj``."""
    for f in dataclasses.fields(obj):
        spec = spec_of(f)
        if spec is not None:
            spec.check(getattr(obj, f.name), f.name)


@typing.dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, param))
def params_dataclass(cls: type) -> type:
    """``@dataclass(frozen=True)`` whose construction first checks the field metadata, then ``__post_init__``."""
    own_post_init = cls.__dict__.get("__post_init__")

    def __post_init__(self) -> None:
        check_fields(self)
        if own_post_init is not None:
            own_post_init(self)

    cls.__post_init__ = __post_init__
    return dataclasses.dataclass(frozen=True)(cls)


def parameter_specs(cls: type, prefix: str = "") -> dict[str, tuple[Any, ParamSpec | None]]:
    """``{dotted name: (field type, spec)}`` of every leaf parameter of dataclass ``cls`` (nested flattened)."""
    hints = typing.get_type_hints(cls)
    out: dict[str, tuple[Any, ParamSpec | None]] = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out.update(parameter_specs(tp, f"{prefix}{f.name}."))
        else:
            out[prefix + f.name] = (tp, spec_of(f))
    return out


def _yaml_error_text(exc: yaml.YAMLError) -> str:
    """One line: what the YAML parser found and where (line/column, 1-based)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return " ".join(f"{problem}{where}".split())


def _read_yaml(path: str | Path) -> Any:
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
        raise ParameterFileError(path, f"not valid YAML: {_yaml_error_text(exc)}") from exc


def read_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read a ROS 2 params file and return ``{node_name: ros__parameters dict}``."""
    path = Path(path)
    doc = _read_yaml(path)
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
    doc = _read_yaml(path)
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
        raise ParameterError(name, f"-p value {text!r} is not valid YAML: {_yaml_error_text(exc)}") from exc
    if value is None:
        return  # 'null' / '~': rcl takes the text as given
    if isinstance(value, Mapping):
        raise ParameterError(name, f"-p value {text!r} is a mapping: set nested names one by one (-p a.b:=1)")
    check_ros_parameter_value(name, value, f"-p {rule}")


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


def require(cond: bool, key: str, message: str) -> None:
    """Raise :class:`ParameterError` for ``key`` unless ``cond``; used in ``__post_init__``."""
    if not cond:
        raise ParameterError(key, message)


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
