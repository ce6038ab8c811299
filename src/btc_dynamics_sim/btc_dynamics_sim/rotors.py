"""Reversible-rotor model, one function per equation (docs/design.md, "Equation map").

Rotor speeds are signed (rad/s): positive is the rotor's forward sense, which spins counter-clockwise
seen from above for s_i = +1 and clockwise for s_i = -1, and gives thrust along +z_body. All functions
take arrays of any shape (typically (4,) or (N, 4)) and broadcast.
"""

from __future__ import annotations

import numpy as np

from btc_common.rotor_curve import signed_coefficient


def rotor_reaction_torque_nm(
    omega_rad_s: np.ndarray,
    omega_dot_rad_s2: np.ndarray,
    spin: np.ndarray,
    km_fwd: float,
    km_rev: float,
    rotor_inertia_kg_m2: float,
) -> np.ndarray:
    """Torque of rotor i on the body about z_body: tau_i = -s_i km(sign) Omega_i|Omega_i| - s_i Jr dOmega_i/dt.

    The first term is aerodynamic drag (opposes the spin); the second is the reaction to the motor
    torque that spins the rotor up (also opposite to the spin-up).
    """
    omega = np.asarray(omega_rad_s, dtype=float)
    drag = signed_coefficient(omega, km_fwd, km_rev) * omega * np.abs(omega)
    return -spin * drag - spin * rotor_inertia_kg_m2 * np.asarray(omega_dot_rad_s2, dtype=float)


def apply_dead_band(omega_cmd_rad_s: np.ndarray, dead_band_rad_s: float) -> np.ndarray:
    """ESC dead band: commands with |Omega_cmd| < dead band give zero speed."""
    cmd = np.asarray(omega_cmd_rad_s, dtype=float)
    return np.where(np.abs(cmd) < dead_band_rad_s, 0.0, cmd)


def saturate_rotor_speed(omega_cmd_rad_s: np.ndarray, omega_max_rad_s: float) -> np.ndarray:
    """|Omega_cmd| <= Omega_max in both directions."""
    return np.clip(np.asarray(omega_cmd_rad_s, dtype=float), -omega_max_rad_s, omega_max_rad_s)


def effective_rotor_command(omega_cmd_rad_s: np.ndarray, omega_max_rad_s: float, dead_band_rad_s: float) -> np.ndarray:
    """What the motor actually tracks: the command after the ESC dead band and the speed limit."""
    return saturate_rotor_speed(apply_dead_band(omega_cmd_rad_s, dead_band_rad_s), omega_max_rad_s)


def effective_rotor_command_floats(cmd: list[float], omega_max_rad_s: float,
                                   dead_band_rad_s: float) -> tuple[float, float, float, float]:
    """:func:`effective_rotor_command` of four finite Python floats, without numpy (the plant's per-tick path):
    the same values, as the dead band and then np.clip of a finite value are written out here."""
    lim, band = omega_max_rad_s, dead_band_rad_s
    c1, c2, c3, c4 = cmd if not band > 0.0 else (0.0 if abs(c) < band else c for c in cmd)
    return (lim if c1 > lim else -lim if c1 < -lim else c1, lim if c2 > lim else -lim if c2 < -lim else c2,
            lim if c3 > lim else -lim if c3 < -lim else c3, lim if c4 > lim else -lim if c4 < -lim else c4)


def motor_lag_derivative(omega_rad_s: np.ndarray, omega_cmd_eff_rad_s: np.ndarray, tau_m_s: float) -> np.ndarray:
    """First-order motor lag: dOmega/dt = (Omega_cmd - Omega) / tau_m (the command already saturated).

    ``tau_m_s`` may be per rotor (spin_through_time_constant_s).
    """
    return (np.asarray(omega_cmd_eff_rad_s, dtype=float) - np.asarray(omega_rad_s, dtype=float)) / tau_m_s


# ---- 3D ESC thrust reversal (PlantModelParams; off unless a dead time or spin-through band is set) --------
# A bidirectional ESC cannot drive a rotor through zero: it brakes it to a stop, holds it there while it
# re-syncs to the other direction, then spins it up. The hybrid part lives at the physics-step level: a
# rotor on hold tracks 0 (so the lag keeps it at exactly 0 inside RK4), and a zero crossing at the end of a
# step clamps the speed to 0 and starts the hold.


def reversal_dead_time_steps(dead_time_s: float, physics_rate_hz: float) -> int:
    """Physics steps a reversing rotor is held at zero: the dead time rounded to whole steps."""
    return int(round(dead_time_s * physics_rate_hz))


def rotor_reversal_crossed(omega_before_rad_s: np.ndarray, omega_after_rad_s: np.ndarray) -> np.ndarray:
    """A spinning rotor reached or passed zero over a step: Omega_before != 0 and Omega_before Omega_after <= 0."""
    before = np.asarray(omega_before_rad_s, dtype=float)
    after = np.asarray(omega_after_rad_s, dtype=float)
    return (before != 0.0) & (before * after <= 0.0)


def esc_tracked_command(omega_cmd_eff_rad_s: np.ndarray, hold_steps: np.ndarray) -> np.ndarray:
    """What the motor tracks over a step: 0 while the ESC holds the rotor for a reversal, else the command."""
    return np.where(np.asarray(hold_steps) > 0, 0.0, np.asarray(omega_cmd_eff_rad_s, dtype=float))


def reversal_hold_update(hold_steps: np.ndarray, crossed: np.ndarray, dead_time_steps: int) -> np.ndarray:
    """Hold counter after a step: a running hold counts down; a fresh crossing starts one of dead_time_steps."""
    hold = np.asarray(hold_steps)
    return np.where(hold > 0, hold - 1, np.where(crossed, dead_time_steps, 0))


def spin_through_time_constant_s(omega_rad_s: np.ndarray, tau_m_s: float, band_rad_s: float,
                                 lag_factor: float) -> np.ndarray:
    """Motor lag time constant: tau_m, times ``lag_factor`` inside the spin-through band |Omega| < band."""
    omega = np.asarray(omega_rad_s, dtype=float)
    return np.where(np.abs(omega) < band_rad_s, tau_m_s * lag_factor, tau_m_s)
