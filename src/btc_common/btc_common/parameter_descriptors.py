"""ROS ParameterDescriptors from the field metadata of BTC's parameter dataclasses (the ROS side of params_io).

Each leaf parameter of a dataclass (nested blocks flattened to dotted names, as in the YAML) is declared with

- ``description``: the field's one-line description and its unit in brackets (``... [rad]``);
- ``additional_constraints``: every rule of its :class:`~btc_common.params_io.ParamSpec` in words (bounds
  with their open/closed ends, per-element rules of arrays, choices, prefixes, cross-field rules);
- ``floating_point_range`` / ``integer_range`` for a scalar number whose lower and upper bounds are both
  finite. ROS ranges are inclusive. An exclusive integer bound is exact after the shift (``gt=0`` ->
  ``from_value=1``); an exclusive float bound is published as the closed interval and the open end is
  stated in ``additional_constraints``. The loader's validation (which runs before declaration and rejects
  the open end) is the authority; the range is what ``ros2 param describe`` and GUIs show.
- ``read_only=True``: every BTC node reads its parameters once, at start-up, into a frozen dataclass; a
  later ``ros2 param set`` would change nothing, so it is refused instead of silently ignored. Set values
  with ``--ros-args --params-file`` / ``-p`` (applied at declaration) and restart the node.
"""

from __future__ import annotations

import math
import typing
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from .param_spec import ParamSpec

READ_ONLY = True


def _scalar_type(tp: Any) -> Any:
    """float, int, str or bool of a field type (the element type of a tuple)."""
    if typing.get_origin(tp) is tuple:
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        return args[0] if args else None
    return tp


def describe(name: str, tp: Any, spec: ParamSpec | None) -> ParameterDescriptor:
    """The descriptor of parameter ``name`` of field type ``tp`` with metadata ``spec``."""
    d = ParameterDescriptor(name=name, read_only=READ_ONLY)
    if spec is None:
        return d
    d.description = f"{spec.description} [{spec.unit}]" if spec.unit else spec.description
    sequence = typing.get_origin(tp) is tuple
    d.additional_constraints = "; ".join(spec.rules(sequence))
    if sequence or not spec.has_bounds:
        return d
    (lo, lo_in), (hi, hi_in) = spec.lower, spec.upper
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return d
    elem = _scalar_type(tp)
    if elem is float:
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    elif elem is int:
        first = math.ceil(lo) if lo_in else math.floor(lo) + 1
        last = math.floor(hi) if hi_in else math.ceil(hi) - 1
        d.integer_range = [IntegerRange(from_value=int(first), to_value=int(last), step=1)]
    return d
