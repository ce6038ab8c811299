"""Field metadata of BTC's parameter dataclasses: what each parameter means and which values it accepts.

``tilt_max_rad: float = param("tilt limit of the position loop", "rad", gt=0, lt=math.pi / 2)`` is
``field(metadata=meta(...))``: generate_parameter_library's schema, without the library. :meth:`ParamSpec.check`
validates a value (bounds, per element for tuples; choices; prefixes; min_len; ordered; topic); a cross-field
:class:`Rule` (``rule=below("risk_enter")``) is its words and its predicate in one declaration. Both raise
:class:`ParameterError`. ``@params_dataclass`` applies them on every construction (``dataclasses.replace`` too).
The loader (params_io) and the ROS descriptors (parameter_descriptors) read the same metadata. No rclpy here.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Callable
from typing import Any


class ParameterError(ValueError):
    """A parameter file or value is invalid; ``key`` is the dotted name of the culprit."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"parameter '{key}': {message}")


SPEC_KEY = "btc_param"
DIMENSIONLESS = "1"  # unit of ratios, fractions, gains without a unit and counts
TOPIC_RULE = "a topic name (relative to the node's namespace, or absolute)"


def is_topic_name(name: str) -> bool:
    """Non-empty, no trailing '/', no blanks (the node resolves relative names in its namespace)."""
    return bool(name) and not name.endswith("/") and not any(c.isspace() for c in name)


def _num(v: float) -> str:
    return f"{v:.6g}"


@dataclasses.dataclass(frozen=True)
class Rule:
    """A cross-field rule of one parameter: its words and its predicate, declared once (see :func:`rule`).

    ``holds(params, value)`` sees the whole dataclass and the field's own value; ``got(params, value)`` words
    the values an error shows. ``holds=None``: a rule on values outside the dataclass, checked by the code
    that has them (:func:`check_rule`).
    """

    text: str
    holds: Callable[[Any, Any], bool] | None = None
    got: Callable[[Any, Any], str] | None = None

    def check(self, params: Any, value: Any, key: str) -> None:
        if self.holds is not None and not self.holds(params, value):
            raise ParameterError(key, f"{self.text} ({self.got(params, value) if self.got else f'got {value!r}'})")


def rule(text: str, holds: Callable[[Any, Any], bool] | None = None,
         got: Callable[[Any, Any], str] | None = None) -> Rule:
    """``param(..., rule=rule("must sum to 1", lambda p, v: abs(sum(v) - 1) < 1e-9))``."""
    return Rule(text, holds, got)


def _relation(op: str, test: Callable[[Any, Any], bool], other: str, wording: str) -> Rule:
    def value_of(p: Any) -> Any:
        for part in other.split("."):
            p = getattr(p, part)
        return p

    return Rule(f"must be {op} {wording or other}", lambda p, v: test(v, value_of(p)),
                lambda p, v: f"got {v!r}, {other} = {value_of(p)!r}")


def below(other: str, wording: str = "") -> Rule:
    """value < the field ``other`` (a dotted path into the dataclass); ``wording`` replaces its name in text."""
    return _relation("<", lambda a, b: a < b, other, wording)


def above(other: str, wording: str = "") -> Rule:
    return _relation(">", lambda a, b: a > b, other, wording)


def at_least(other: str, wording: str = "") -> Rule:
    return _relation(">=", lambda a, b: a >= b, other, wording)


def at_most(other: str, wording: str = "") -> Rule:
    return _relation("<=", lambda a, b: a <= b, other, wording)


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
    cross_rules: tuple[Rule, ...] = ()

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
        out.extend(r.text for r in self.cross_rules)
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
         topic: bool = False, rule: Rule | tuple[Rule, ...] = ()) -> dict[str, ParamSpec]:
    """Field metadata of a parameter: ``field(metadata=meta("tilt limit", "rad", gt=0, lt=pi / 2))``.

    ``description``: one line; ``unit``: SI symbol (``DIMENSIONLESS`` = "1" for ratios and counts, "" for
    strings and switches). Bounds: ``gt``/``ge`` (exclusive/inclusive lower), ``lt``/``le`` (upper); on a
    tuple they hold for each element. ``choices``: allowed strings (each element of a tuple of strings);
    ``prefixes``: a string (each element) must start with one of them; ``min_len``: shortest tuple (or
    1 for a non-empty string); ``ordered``: elements non-decreasing (a [min, max] range); ``topic``: a
    topic name (:data:`TOPIC_RULE`, each element of a tuple); ``rule``: cross-field :class:`Rule` (s), the
    words shown in ROS ``additional_constraints`` and errors, checked after every field's own rules.
    """
    if not description or "\n" in description:
        raise ValueError("a parameter needs a one-line description")
    if (gt is not None and ge is not None) or (lt is not None and le is not None):
        raise ValueError("give one lower bound (gt or ge) and one upper bound (lt or le)")
    prefixes = (prefixes,) if isinstance(prefixes, str) else tuple(prefixes)
    rules = (rule,) if isinstance(rule, Rule) else tuple(rule)
    return {SPEC_KEY: ParamSpec(description, unit, gt, ge, lt, le, tuple(choices), prefixes, min_len, ordered,
                                topic, rules)}


def param(description: str, unit: str = "", **rules: Any) -> Any:
    """A dataclass field with :func:`meta` metadata (no default: every parameter comes from the YAML)."""
    return dataclasses.field(metadata=meta(description, unit, **rules))


def spec_of(f: dataclasses.Field) -> ParamSpec | None:
    return f.metadata.get(SPEC_KEY)


def check_fields(obj: Any) -> None:
    """Apply every field's :class:`ParamSpec` to the values of dataclass instance ``obj``, then its rules."""
    specs = [(f.name, spec) for f in dataclasses.fields(obj) if (spec := spec_of(f)) is not None]
    for name, spec in specs:
        spec.check(getattr(obj, name), name)
    for name, spec in specs:
        for r in spec.cross_rules:
            r.check(obj, getattr(obj, name), name)


def check_rule(obj: Any, name: str, ok: bool, got: str, prefix: str = "") -> None:
    """Unless ``ok``: raise for ``prefix + name`` with the words of field ``name``'s context rule (``holds=None``)."""
    spec = spec_of(next(f for f in dataclasses.fields(obj) if f.name == name))
    text = next(r.text for r in spec.cross_rules if r.holds is None)
    if not ok:
        raise ParameterError(prefix + name, f"{text} ({got})")


@typing.dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, param))
def params_dataclass(cls: type) -> type:
    """``@dataclass(frozen=True)`` whose construction checks the field metadata and rules, then ``__post_init__``."""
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
