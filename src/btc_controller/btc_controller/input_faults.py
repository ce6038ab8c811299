"""Whether the supervisor's inputs are usable: odometry and risk samples, values and age (no rclpy).

``odometry_fault`` and ``risk_fault`` return '' for a usable sample, else why not; BtcController feeds the
reasons to the supervisor (btc_controller.supervisor), which turns them into modes.
"""

from __future__ import annotations

import math

import numpy as np

from .flip_decision import probability_flip_fault as _flip_fault

# Values no flying quadrotor (or its estimator, when sane) can produce: beyond them the sample is invalid.
_ODOM_LIMITS = (("p_world_m", 1e4), ("v_world_m_s", 1e3), ("q_wxyz", 2.0), ("w_body_rad_s", 1e3))
STAMP_EPS_S = 1e-9  # a sample exactly timeout old (5 periods at 100 Hz) is not stale: float round-off margin


def odometry_fault(now_s: float, estimate, timeout_s: float, quat_tol: float) -> str:
    """'' if the estimate is usable at ``now_s``, else why not (invalid values or too old)."""
    if estimate is None:
        return "no odometry received"
    stamp = estimate.stamp_s
    if not math.isfinite(stamp):
        return "odometry stamp not finite"
    for name, limit in _ODOM_LIMITS:
        values = getattr(estimate, name)
        values = values.tolist() if isinstance(values, np.ndarray) else [float(v) for v in values]
        if name == "q_wxyz":
            quaternion = values
        # Every value finite and within the limit (a NaN fails the first test, an inf the second): the
        # common case in two C-level passes; otherwise the loop below names the first bad value.
        if values and math.isfinite(sum(values)) and max(map(abs, values)) <= limit:
            continue
        for v in values:
            if not math.isfinite(v):
                return f"odometry {name} not finite"
            if abs(v) > limit:
                return f"odometry {name} out of range ({v:.3g}, |.| <= {limit:g})"
    norm = math.sqrt(sum(v * v for v in quaternion))
    if abs(norm - 1.0) > quat_tol:
        return f"odometry quaternion norm {norm:.4f} is not 1"
    age = now_s - stamp
    if age > timeout_s + STAMP_EPS_S:
        return f"odometry stale: {age * 1e3:.0f} ms > {timeout_s * 1e3:.0f} ms"
    return ""


def risk_fault(now_s: float, risk, timeout_s: float) -> str:
    """'' if the risk sample is usable at ``now_s``, else why not."""
    if risk is None:
        return "no risk received"
    if not (math.isfinite(risk.stamp_s) and math.isfinite(risk.probability)):
        return "risk not finite"
    if not 0.0 <= risk.probability <= 1.0:
        return f"risk {risk.probability:.3f} outside [0, 1]"
    if why := _flip_fault(risk):  # NaN = absent (a 1-output model) is fine; inf or outside [0, 1] is not
        return why
    age = now_s - risk.stamp_s
    if age > timeout_s + STAMP_EPS_S:
        return f"risk stale: {age * 1e3:.0f} ms > {timeout_s * 1e3:.0f} ms"
    return ""
