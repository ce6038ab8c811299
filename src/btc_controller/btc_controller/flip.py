"""Geometric flip controller (Algorithm 1 of the paper) with thrust direction eta in {+1, -1}.

a_des = -Kp e_p - Kv e_v + g e3 + r''_d;  F_d = m a_des;  z_bd = eta a_des / |a_des|;
R_d from z_bd and a yaw parameter on the current Hopf chart;  w_d from the corrected eq. 16 / 23;
M = -K_R e_R - K_w e_w + w x I w  with  e_R = 1/2 (R_d^T R - R^T R_d)^vee,  e_w = w - R^T R_d w_d;
signed collective thrust T = F_d . z_b (negative when inverted: reversed rotors).
While a flip is in progress (``capture``) the yaw parameter is re-chosen every tick as the one whose
R_d is nearest the current attitude, so the controller completes the rotation the impact started
instead of fighting it toward an arbitrary heading; once inverted it slews to the setpoint heading.
Two guards (both documented where they act): a_des is kept on the eta hemisphere (a_z >= a_z_min, tilt
<= tilt_max), and |e_R| is floored beyond a 90-degree error so a flip from rest leaves the 180-degree
saddle of e_R.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from btc_common.rotations import E3, wrap_to_pi

from .hopf import (
    CHART_N,
    ChartSelector,
    chart_base_quaternion,
    convert_yaw,
    desired_body_rates,
    min_error_yaw,
    rot_from_quat,
    rot_times_yaw,
    times_yaw,
    unit_vector_derivative,
    yaw_for_heading,
)
from .params import FlipParams


def vee(s: np.ndarray) -> np.ndarray:
    """(S)^vee of a skew-symmetric matrix: the vector v with S = hat(v)."""
    return np.array([s[2, 1], s[0, 2], s[1, 0]])


def attitude_error(rot: np.ndarray, rot_d: np.ndarray) -> np.ndarray:
    """e_R = 1/2 (R_d^T R - R^T R_d)^vee (Lee et al.; body frame)."""
    m = rot_d.T @ rot
    return 0.5 * vee(m - m.T)


def flip_attitude_error(rot: np.ndarray, rot_d: np.ndarray, min_norm: float) -> np.ndarray:
    """e_R with its 180-degree saddle removed: beyond a 90-degree error, |e_R| >= min_norm.

    e_R = sin(theta) n vanishes as the error angle theta -> 180 deg, so a flip commanded from rest (or
    any near-antipodal R_d) would never start. Past 90 deg the magnitude is floored at ``min_norm``
    along the error axis n (body frame); at exactly 180 deg, n is the axis of the half-turn R_d^T R
    (from R_d^T R + I = 2 n n^T).
    """
    e = attitude_error(rot, rot_d)
    m = rot_d.T @ rot
    cos_theta = 0.5 * (m[0, 0] + m[1, 1] + m[2, 2] - 1.0)
    if cos_theta >= 0.0:
        return e
    norm = math.sqrt(float(e @ e))
    if norm >= min_norm:
        return e
    if norm > 1e-9:
        return e * (min_norm / norm)
    sym = m + np.eye(3)
    col = sym[:, int(np.argmax(np.einsum("ij,ij->j", sym, sym)))]
    return col * (min_norm / math.sqrt(float(col @ col)))


def rate_error(rot: np.ndarray, rot_d: np.ndarray, w_body: np.ndarray, w_d: np.ndarray) -> np.ndarray:
    """e_w = w - R^T R_d w_d (desired rates carried into the current body frame)."""
    return w_body - rot.T @ (rot_d @ w_d)


def geometric_moment(e_r, e_w, w_body, inertia_diag, k_r, k_w) -> np.ndarray:
    """M = -K_R e_R - K_w e_w + w x I w (Algorithm 1, diagonal gains and inertia)."""
    wx, wy, wz = (float(v) for v in w_body)
    ix, iy, iz = (float(v) for v in inertia_diag)
    gyro = np.array([wy * iz * wz - wz * iy * wy, wz * ix * wx - wx * iz * wz, wx * iy * wy - wy * ix * wx])
    return -np.asarray(k_r) * e_r - np.asarray(k_w) * e_w + gyro


def desired_acceleration(e_p, e_v, kp, kv, g_m_s2: float, accel_ref=None) -> np.ndarray:
    """a_des = -Kp e_p - Kv e_v + g e3 + r''_d (Algorithm 1, line 1)."""
    a = -np.asarray(kp) * e_p - np.asarray(kv) * e_v + g_m_s2 * E3
    return a if accel_ref is None else a + accel_ref


def limit_desired_acceleration(a_des, da_des, a_z_min: float, tilt_max_rad: float):
    """Keep a_des_z >= a_z_min and the tilt of a_des <= tilt_max (derivatives of clipped parts -> 0).

    Why: Algorithm 1's eta sets the thrust sign, not the attitude; a downward a_des (braking a climb
    after a hit from below) would make z_bd = eta a_des/|a_des| point up for eta = -1, turning the
    vehicle back mid-flip. Braking is left to gravity instead, and z_bd stays on the eta hemisphere.
    """
    a = np.array(a_des, dtype=float)
    da = np.array(da_des, dtype=float)
    if a[2] < a_z_min:
        a[2] = a_z_min
        da[2] = 0.0
    horiz = math.hypot(a[0], a[1])
    limit = a[2] * math.tan(tilt_max_rad)
    if horiz > limit:
        a[0] *= limit / horiz
        a[1] *= limit / horiz
        da[0] = da[1] = 0.0
    return a, da


def thrust_direction(a_des: np.ndarray, eta: int) -> np.ndarray:
    """z_bd = eta a_des / |a_des| (Algorithm 1)."""
    return eta * a_des / math.sqrt(float(a_des @ a_des))


def signed_collective_thrust(f_d_world_n: np.ndarray, z_body_world: np.ndarray) -> float:
    """T = F_d . z_b: the projection of the desired force on the current thrust axis (sign included)."""
    return float(f_d_world_n @ z_body_world)


def tilt_kept_collective_thrust(f_d_world_n: np.ndarray, z_body_world: np.ndarray, cos_min: float) -> float:
    """T = |F_d| c / max(c^2, cos_min^2), c = F_d . z_b / |F_d|: T z_b keeps |F_d| along F_d while |c| >= cos_min
    (T = |F_d| / c), and inside T is linear in c through 0, continuous at |c| = cos_min. cos_min = 1 is
    :func:`signed_collective_thrust`, whose force along F_d is |F_d| c^2: it vanishes as z_b passes 90 deg."""
    f = float(math.sqrt(float(f_d_world_n @ f_d_world_n)))
    if f == 0.0:
        return 0.0
    c = float(f_d_world_n @ z_body_world) / f
    return f * c / max(c * c, cos_min * cos_min)


@dataclass(slots=True)  # per-tick value: see btc_controller.controller_types
class FlipOutput:
    thrust_n: float  # signed collective T
    moment_body_nm: np.ndarray  # (3,)
    a_des_world_m_s2: np.ndarray
    z_body_desired: np.ndarray  # (3,) unit, world
    q_desired_wxyz: np.ndarray
    w_desired_body_rad_s: np.ndarray
    e_r: np.ndarray
    e_w: np.ndarray
    chart: int
    chart_switched: bool
    z_error: float  # |z_b - z_bd|
    rate_error_rad_s: float  # |e_w|


class FlipController:
    """Algorithm 1 with chart bookkeeping and the heading policy described in the module doc."""

    def __init__(self, params: FlipParams, mass_kg: float, inertia_diag_kg_m2, g_m_s2: float, dt_s: float):
        self.params = params
        self.m = float(mass_kg)
        self.inertia = np.asarray(inertia_diag_kg_m2, dtype=float)
        self.g = float(g_m_s2)
        self.dt = float(dt_s)
        self.kp = np.asarray(params.kp, dtype=float)
        self.kv = np.asarray(params.kv, dtype=float)
        self.k_r = np.asarray(params.k_r, dtype=float)
        self.k_w = np.asarray(params.k_w, dtype=float)
        self.selector = ChartSelector(params.chart_switch_c, CHART_N)
        self.yaw = 0.0  # yaw parameter on the current chart

    @property
    def chart(self) -> int:
        return self.selector.chart

    def snapshot(self) -> tuple:
        """Chart in use and its yaw parameter (the law's only memory)."""
        return (self.selector.chart, self.yaw)

    def restore(self, snap: tuple) -> None:
        self.selector.chart, self.yaw = snap

    def track_chart(self, c: float) -> int:
        """Keep the chart current while another law flies (NOMINAL); a FLIP re-chooses the yaw anyway."""
        self.selector.update(c)
        return self.chart

    def step(
        self,
        p_world_m: np.ndarray,
        v_world_m_s: np.ndarray,
        rot: np.ndarray,
        w_body_rad_s: np.ndarray,
        p_ref_m: np.ndarray,
        heading_ref_rad: float,
        eta: int,
        capture: bool,
        accel_est_world_m_s2: np.ndarray | None = None,
    ) -> FlipOutput:
        """One tick of Algorithm 1 toward thrust direction ``eta``; ``capture`` while the flip is under way.

        ``accel_est_world_m_s2`` (the acceleration the applied thrust gives) feeds a_des' into the desired
        body rates (None: no feedforward).
        """
        prm = self.params
        e_p = np.asarray(p_world_m, dtype=float) - np.asarray(p_ref_m, dtype=float)
        n_ep = math.sqrt(float(e_p @ e_p))
        clipped = n_ep > prm.position_error_max_m
        if clipped:  # a far setpoint must not demand more than the flip can give
            e_p = e_p * (prm.position_error_max_m / n_ep)
        e_v = np.asarray(v_world_m_s, dtype=float)
        a_des = desired_acceleration(e_p, e_v, self.kp, self.kv, self.g)
        if accel_est_world_m_s2 is not None:
            da_des = (0.0 if clipped else -self.kp * e_v) - self.kv * np.asarray(accel_est_world_m_s2, dtype=float)
        else:
            da_des = np.zeros(3)
        a_des, da_des = limit_desired_acceleration(a_des, da_des, prm.accel_z_min_m_s2, prm.tilt_max_rad)
        xi = eta * a_des
        dxi = eta * da_des
        z_bd, dz_bd = unit_vector_derivative(xi, dxi)
        a, b, c = float(z_bd[0]), float(z_bd[1]), float(z_bd[2])
        da, db, dc = float(dz_bd[0]), float(dz_bd[1]), float(dz_bd[2])
        old_chart = self.chart
        chart, switched = self.selector.update(c)
        if switched:
            self.yaw = convert_yaw(old_chart, chart, a, b, self.yaw)
        q_base = chart_base_quaternion(chart, a, b, c)
        rot_base = rot_from_quat(q_base)
        if capture:
            self.yaw = min_error_yaw(rot_base, rot)
            dyaw = 0.0
        else:
            target = yaw_for_heading(rot_base, heading_ref_rad, self.yaw)
            step = wrap_to_pi(target - self.yaw)
            max_step = prm.heading_rate_max_rad_s * self.dt
            step = min(max(step, -max_step), max_step)
            self.yaw = wrap_to_pi(self.yaw + step)
            dyaw = step / self.dt
        q_d = times_yaw(q_base, self.yaw)
        rot_d = rot_times_yaw(rot_base, self.yaw)
        w_d = desired_body_rates(chart, a, b, c, da, db, dc, self.yaw, dyaw)
        w = np.asarray(w_body_rad_s, dtype=float)
        e_r = flip_attitude_error(rot, rot_d, prm.min_attitude_error)
        e_w = rate_error(rot, rot_d, w, w_d)
        moment = geometric_moment(e_r, e_w, w, self.inertia, self.k_r, self.k_w)
        z_b = rot[:, 2]
        f_d = self.m * a_des
        if prm.collective_cos_min < 1.0:
            thrust = tilt_kept_collective_thrust(f_d, z_b, prm.collective_cos_min)
        else:
            thrust = signed_collective_thrust(f_d, z_b)
        dz = z_b - z_bd
        return FlipOutput(
            thrust_n=thrust,
            moment_body_nm=moment,
            a_des_world_m_s2=a_des,
            z_body_desired=z_bd,
            q_desired_wxyz=q_d,
            w_desired_body_rad_s=w_d,
            e_r=e_r,
            e_w=e_w,
            chart=chart,
            chart_switched=switched,
            z_error=math.sqrt(float(dz @ dz)),
            rate_error_rad_s=math.sqrt(float(e_w @ e_w)),
        )
