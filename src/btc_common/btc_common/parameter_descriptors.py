"""ROS ParameterDescriptors from the field metadata of BTC's parameter dataclasses (the ROS side of params_io).

Each leaf parameter (nested blocks flattened to dotted names, as in the YAML) gets its description with the unit
in brackets, every rule in words (``additional_constraints``), and a ``floating_point_range`` / ``integer_range``
where both bounds are finite. ROS ranges are inclusive: an open float bound is published closed and stated in the
text, and the loader, which validates before declaration, is the authority. ``read_only=True``: nodes read their
parameters once at start-up into frozen dataclasses, so a later ``ros2 param set`` is refused rather than
silently ignored (set values with ``--params-file`` / ``-p`` and restart the node).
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
