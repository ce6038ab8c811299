"""Desired accelerations -> collective thrust and roll/pitch references (z up; docs/design.md, "Equation map").

With R = Rz(psi) Ry(theta) Rx(phi) and thrust T along z_body, m p'' = T R e3 - m g e3, so U = p'' gives
T = m sqrt(Ux^2 + Uy^2 + (Uz + g)^2),
theta_d = atan((Ux cos psi + Uy sin psi) / (Uz + g)),
phi_d = atan(cos(theta_d) (Ux sin psi - Uy cos psi) / (Uz + g)).
When more collective acts than was commanded (the allocator raised it for roll/pitch room, or the rotors are
still spinning down), the tilt is for the thrust that acts: Uz + g is replaced by sqrt((T_acting/m)^2 - |U_h|^2)
in the angles, so the horizontal acceleration realised is the planned one (docs/design.md, "Measurements behind
the defaults").
"""

from __future__ import annotations

import math


def thrust_attitude_from_accel(
    ux: float,
    uy: float,
    uz: float,
    psi_rad: float,
    mass_kg: float,
    g_m_s2: float,
    tilt_max_rad: float | None = None,
    uz_plus_g_min: float = 0.5,
    thrust_acting_n: float | None = None,
) -> tuple[float, float, float]:
    """(T, phi_d, theta_d) for desired world accelerations (Ux, Uy, Uz) at yaw psi.

    Two guards keep the map defined: Uz + g is floored at ``uz_plus_g_min`` (an upright vehicle cannot
    pull down faster than gravity), and when ``tilt_max_rad`` is given the horizontal part is scaled so
    the thrust axis tilts at most that much (the MPC box bounds each axis, not their combination).
    ``thrust_acting_n`` (N): the collective that acts; above T, the angles are for it (module doc).
    """
    uzg = max(uz + g_m_s2, uz_plus_g_min)
    if tilt_max_rad is not None:
        horiz = math.hypot(ux, uy)
        limit = uzg * math.tan(tilt_max_rad)
        if horiz > limit:
            scale = limit / horiz
            ux *= scale
            uy *= scale
    thrust = mass_kg * math.sqrt(ux * ux + uy * uy + uzg * uzg)
    if thrust_acting_n is not None and thrust_acting_n > thrust:
        a_acting = thrust_acting_n / mass_kg
        uzg = math.sqrt(a_acting * a_acting - ux * ux - uy * uy)
    c, s = math.cos(psi_rad), math.sin(psi_rad)
    theta_d = math.atan((ux * c + uy * s) / uzg)
    phi_d = math.atan(math.cos(theta_d) * (ux * s - uy * c) / uzg)
    return thrust, phi_d, theta_d


def attitude_quaternion_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """q = q_z(yaw) (x) q_y(pitch) (x) q_x(roll) in closed form (the NOMINAL attitude reference, [w, x, y, z])."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
