"""What sim_node accepts: motor commands and impulses, checked before they reach the plant (no rclpy).

Each check returns the reason a value is refused, or None when it is valid.
"""

from __future__ import annotations

import math

import numpy as np

MAX_IMPULSE_LEVER_M = 1.0  # an application point farther than this from the CoM is not on the airframe
MAX_IMPULSE_FORCE_N = 1000.0


def validate_rotor_command(speeds: np.ndarray, omega_max: float) -> str | None:
    """Reason the command must be rejected, or None when it is valid (plain floats: cheaper than numpy here)."""
    if speeds.shape != (4,):
        return f"expected 4 rotor speeds, got {speeds.shape}"
    values = speeds.tolist()
    if not all(math.isfinite(v) for v in values):
        return f"non-finite rotor speed {values}"
    peak = max(abs(v) for v in values)
    if peak > omega_max * (1 + 1e-9):
        return f"rotor speed {peak:.1f} rad/s beyond omega_max {omega_max:.1f}"
    return None


def validate_impulse(force_world_n: np.ndarray, point_body_m: np.ndarray, duration_s: float) -> str | None:
    if not (np.all(np.isfinite(force_world_n)) and np.all(np.isfinite(point_body_m)) and math.isfinite(duration_s)):
        return "non-finite impulse field"
    if duration_s <= 0:
        return f"duration {duration_s} s must be > 0"
    if np.linalg.norm(point_body_m) > MAX_IMPULSE_LEVER_M:
        return f"application point {np.linalg.norm(point_body_m):.2f} m from the CoM is off the airframe"
    if np.linalg.norm(force_world_n) > MAX_IMPULSE_FORCE_N:
        return f"force {np.linalg.norm(force_world_n):.0f} N beyond {MAX_IMPULSE_FORCE_N:.0f} N"
    return None
