"""The risk pipeline's input messages and their validation (no rclpy): odometry and controller state as the
pipeline sees them, the plausible envelope, and why a message is refused (window.py's module docstring says
what the pipeline then does).

Each check first tries a quick acceptance on Python floats (the risk node validates two messages per 10 ms
tick, and numpy's per-call overhead on 3- and 4-vectors dominated): it accepts only what the full check
accepts too, and anything else (float64 vectors of another shape, other dtypes, values near a limit,
non-finite or out-of-envelope values) goes to the full check, which alone words the reason. The quick and
the full check therefore give the same answer for every message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# The quick check accepts a quaternion when its squared norm lies this far inside (0.5^2, 1.5^2): the full
# check's np.linalg.norm (BLAS dot, another summation order) differs from the Python sum by a few ulp only.
_NORM2_MARGIN = 1e-9
_NORM2_LOW, _NORM2_HIGH = 0.25 * (1 + _NORM2_MARGIN), 2.25 * (1 - _NORM2_MARGIN)


@dataclass(frozen=True)
class InputEnvelope:
    """Plausible inputs of the risk model: beyond them a sample is refused (not clipped: it is garbage)."""

    position_m: float  # |x|, |y| in map
    altitude_m: tuple[float, float]  # z in map
    disturbance_rad_s2: float  # |d_x|, |d_y|, |d_z| (ESO z3)

    @classmethod
    def from_params(cls, p) -> InputEnvelope:
        """The envelope_* values of btc_frontend.params.RiskNodeParams ``p`` (the risk_node section)."""
        return cls(p.envelope_position_m, tuple(p.envelope_altitude_m), p.envelope_disturbance_rad_s2)


@dataclass(frozen=True)
class Odom:
    stamp_ns: int
    p_world_m: np.ndarray
    q_wxyz: np.ndarray


@dataclass(frozen=True)
class CtrlState:
    stamp_ns: int
    d_rad_s2: np.ndarray
    eta: int


def _float64_values(a, n: int) -> list[float] | None:
    """The n values of a float64 vector of shape (n,) as Python floats (exact), else None."""
    if type(a) is np.ndarray and a.dtype == np.float64 and a.shape == (n,):
        return a.tolist()
    return None


def _odom_plainly_valid(m: Odom, envelope: InputEnvelope) -> bool:
    """True only where :func:`odom_problem`'s full check finds no problem (see the module docstring)."""
    p, q = _float64_values(m.p_world_m, 3), _float64_values(m.q_wxyz, 4)
    if p is None or q is None:
        return False
    x, y, z = p
    w, qx, qy, qz = q
    norm2 = w * w + qx * qx + qy * qy + qz * qz  # NaN or inf for a non-finite quaternion: not accepted
    lo, hi = envelope.altitude_m
    return (math.isfinite(x + y + z) and _NORM2_LOW < norm2 < _NORM2_HIGH and abs(x) <= envelope.position_m
            and abs(y) <= envelope.position_m and lo <= z <= hi)


def odom_problem(m: Odom, envelope: InputEnvelope) -> str | None:
    if _odom_plainly_valid(m, envelope):
        return None
    if not (np.all(np.isfinite(m.p_world_m)) and np.all(np.isfinite(m.q_wxyz))):
        return "non-finite odometry"
    n = float(np.linalg.norm(m.q_wxyz))
    if not 0.5 < n < 1.5:
        return f"odometry quaternion norm {n:.3f} is not ~1"
    x, y, z = (float(v) for v in m.p_world_m)
    if max(abs(x), abs(y)) > envelope.position_m:
        return f"odometry position ({x:.3g}, {y:.3g}) m outside |x|, |y| <= {envelope.position_m:g} m"
    lo, hi = envelope.altitude_m
    if not lo <= z <= hi:
        return f"odometry altitude {z:.3g} m outside [{lo:g}, {hi:g}] m"
    return None


def _ctrl_plainly_valid(m: CtrlState, envelope: InputEnvelope) -> bool:
    """True only where :func:`ctrl_problem`'s full check finds no problem (see the module docstring)."""
    d = _float64_values(m.d_rad_s2, 3)
    if d is None or m.eta not in (-1, 1):
        return False
    dx, dy, dz = d
    limit = envelope.disturbance_rad_s2
    return math.isfinite(dx + dy + dz) and abs(dx) <= limit and abs(dy) <= limit and abs(dz) <= limit


def ctrl_problem(m: CtrlState, envelope: InputEnvelope) -> str | None:
    if _ctrl_plainly_valid(m, envelope):
        return None
    if not np.all(np.isfinite(m.d_rad_s2)):
        return "non-finite controller disturbance estimate"
    if m.eta not in (-1, 1):
        return f"controller eta {m.eta} is not +1 or -1"
    d = float(np.max(np.abs(m.d_rad_s2)))
    if d > envelope.disturbance_rad_s2:
        return f"controller disturbance estimate {d:.3g} rad/s^2 above {envelope.disturbance_rad_s2:g}"
    return None
