"""The position MPC's equations (btc_controller.mpc builds and solves the QP from them; no rclpy, no casadi).

Per axis a double integrator [p, v] with input a, the discrete-Riccati terminal weight, the thrust cone as an
inscribed octagon, the velocity bounds reachable by braking, and the capped position error of the plan.
"""

from __future__ import annotations

import math

import numpy as np


def discrete_double_integrator(dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of p'' = a: (A, B) with x = [p, v]."""
    return np.array([[1.0, dt_s], [0.0, 1.0]]), np.array([0.5 * dt_s * dt_s, dt_s])


def riccati_terminal_weight(dt_s: float, q_p: float, q_v: float, r: float, iterations: int = 5000) -> np.ndarray:
    """Fixed point P of the discrete algebraic Riccati equation of the double integrator (numpy iteration)."""
    a, b = discrete_double_integrator(dt_s)
    b = b.reshape(2, 1)
    q = np.diag([q_p, q_v])
    p = q.copy()
    for _ in range(iterations):
        k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
        p_new = q + a.T @ p @ (a - b @ k)
        if np.max(np.abs(p_new - p)) < 1e-12 * (1.0 + np.max(np.abs(p))):
            return p_new
        p = p_new
    return p


OCTAGON_COS = math.cos(math.pi / 8.0)  # inscribed regular octagon: edges at R cos(pi/8) from the centre
OCTAGON_NORMALS = tuple((math.cos(j * math.pi / 4.0), math.sin(j * math.pi / 4.0)) for j in range(8))


def cone_braking_fraction(brake: np.ndarray, g_m_s2: float, kappa: float) -> float:
    """Largest beta in [0, 1] with beta * brake inside the thrust cone n_j . b_xy <= kappa (b_z + g), all j.

    ``brake`` is the full-braking input per axis (0 for axes within their velocity limit); beta * brake
    is then a feasible input for the relaxed velocity bounds of every axis at once.
    """
    beta = 1.0
    for nx, ny in OCTAGON_NORMALS:
        lhs = nx * brake[0] + ny * brake[1] - kappa * brake[2]
        if lhs > 1e-12:
            beta = min(beta, kappa * g_m_s2 / lhs)
    return max(0.0, beta)


def reachable_velocity_bounds(
    v0: float, v_max: float, a_lo: float, a_hi: float, dt_s: float, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on v_1..v_n: [-v_max, v_max], widened to what full braking from v0 can reach by step k."""
    k = np.arange(1, n + 1) * dt_s
    ub = np.maximum(v_max, v0 + a_lo * k)  # a_lo < 0: braking from above
    lb = np.minimum(-v_max, v0 + a_hi * k)  # a_hi > 0: braking from below
    return lb, ub


def capped_position_error(err_m: np.ndarray, cap_m) -> np.ndarray:
    """``err_m`` with its horizontal norm capped at cap_m[0] and |z| at cap_m[2] (direction kept).

    Far from the setpoint the plan then tracks a reference at most this far ahead: its fly-back speed is
    ~(k_p / k_v) x cap of the weights' LQR gains, a smooth velocity loop, instead of the hard velocity bound
    at v_1 acting as a velocity loop of gain 1 / dt."""
    e = err_m.copy()
    n_xy = math.hypot(e[0], e[1])
    if n_xy > cap_m[0]:
        e[:2] *= cap_m[0] / n_xy
    if abs(e[2]) > cap_m[2]:
        e[2] = math.copysign(cap_m[2], e[2])
    return e
