"""The signed rotor thrust curve and its inverse (docs/design.md, "Equation map"), shared by the plant, the
controller's allocation and the hardware bridges: one implementation (no rclpy).

F = kf(sign Omega) Omega |Omega| with kf(-) = eta_rev kf(+). Arrays of any shape broadcast.
"""

from __future__ import annotations

import numpy as np


def signed_coefficient(omega_rad_s: np.ndarray, coeff_fwd: float, coeff_rev: float) -> np.ndarray:
    """kf(sign Omega) or km(sign Omega): the forward coefficient for Omega >= 0, else the reversed one."""
    return np.where(np.asarray(omega_rad_s) >= 0.0, coeff_fwd, coeff_rev)


def rotor_thrust_n(omega_rad_s: np.ndarray, kf_fwd: float, kf_rev: float) -> np.ndarray:
    """Signed thrust along +z_body: F_i = kf(sign) Omega_i |Omega_i|, kf(-) = eta_rev kf(+)."""
    omega = np.asarray(omega_rad_s, dtype=float)
    return signed_coefficient(omega, kf_fwd, kf_rev) * omega * np.abs(omega)


def rotor_speed_for_thrust_rad_s(thrust_n: np.ndarray, kf_fwd: float, kf_rev: float) -> np.ndarray:
    """Inverse of :func:`rotor_thrust_n`: Omega = sign(F) sqrt(|F| / kf(sign F))."""
    f = np.asarray(thrust_n, dtype=float)
    return np.sign(f) * np.sqrt(np.abs(f) / signed_coefficient(f, kf_fwd, kf_rev))
