"""Rigid-body quadrotor dynamics: Newton-Euler with reversible rotors, and fixed-step RK4.

State x (17,), SI: p_world_m [0:3] (map, ENU), v_world_m_s [3:6], q_wxyz [6:10] (body FLU -> world, unit),
w_body_rad_s [10:13], omega_rad_s [13:17] (signed rotor speeds, rotors 1..4). Attitude is a quaternion
throughout (never Euler angles: the vehicle flips through 90 deg pitch). Two transcriptions of the same
equations: the reference ``state_derivative`` (one numpy function per equation, easy to check against the paper)
and ``ScalarModel`` (the same math hand-expanded in Python floats, for one vehicle); a unit test holds them
together (docs/design.md, "Fast paths").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from btc_common.rotations import E3, quat_derivative, quat_to_rot
from btc_common.vehicle import VehicleParams

from .params import IDEAL_PLANT_MODEL, PlantModelParams
from .rotors import motor_lag_derivative, rotor_reaction_torque_nm, rotor_thrust_n, spin_through_time_constant_s

STATE_SIZE = 17
P, V, Q, W, OMEGA = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 17)

# One external force: (force_world_n (3,), point_body_m (3,)).
ExternalForce = tuple[Sequence[float], Sequence[float]]


@dataclass(frozen=True)
class VehicleConstants:
    """Numbers of VehicleParams the integrator needs, precomputed once (properties build arrays per call)."""

    mass_kg: float
    g_m_s2: float
    inertia_kg_m2: np.ndarray  # (3, 3), diagonal
    inertia_inv: np.ndarray
    rotor_positions_body_m: np.ndarray  # (4, 3)
    spin: np.ndarray  # (4,)
    kf_fwd: float
    kf_rev: float
    km_fwd: float
    km_rev: float
    jr_kg_m2: float
    tau_m_s: float
    omega_max_rad_s: float
    dead_band_rad_s: float
    k_lin_n_s_m: np.ndarray  # (3,) world-frame linear drag
    k_ang_nm_s_rad: np.ndarray  # (3,) body-frame angular damping, in the model's angular_drag_form
    spin_through_band_rad_s: float = 0.0  # 3D ESC: slowed lag for |Omega| below this (0: none)
    spin_through_lag_factor: float = 1.0

    @classmethod
    def from_params(cls, vp: VehicleParams, model: PlantModelParams | None = None) -> VehicleConstants:
        """The airframe's numbers, with the model-honesty knobs of ``model`` (default: all off)."""
        model = IDEAL_PLANT_MODEL if model is None else model
        inertia = vp.inertia_kg_m2
        return cls(
            mass_kg=vp.mass_kg,
            g_m_s2=vp.gravity_m_s2,
            inertia_kg_m2=inertia,
            inertia_inv=np.linalg.inv(inertia),
            rotor_positions_body_m=vp.rotor_positions_body_m,
            spin=vp.spin,
            kf_fwd=vp.kf_n_s2_rad2,
            kf_rev=vp.kf_rev,
            km_fwd=vp.km_nm_s2_rad2,
            km_rev=vp.km_rev,
            jr_kg_m2=vp.rotor_inertia_kg_m2,
            tau_m_s=vp.motor_time_constant_s,
            omega_max_rad_s=vp.omega_max_rad_s,
            dead_band_rad_s=vp.esc_dead_band_rad_s,
            k_lin_n_s_m=np.asarray(vp.drag_linear_n_s_m, dtype=float),
            k_ang_nm_s_rad=angular_drag_coefficients(vp.drag_angular_nm_s_rad, vp.arm_length_m,
                                                     model.angular_drag_form),
            spin_through_band_rad_s=model.spin_through_band_rad_s,
            spin_through_lag_factor=model.spin_through_lag_factor,
        )


def angular_drag_coefficients(k4_k6: Sequence[float], arm_length_m: float, form: str) -> np.ndarray:
    """Damping of K_ang w in the Euler equation: ``direct`` (K4, K5, K6) or the paper's eq. 2 (l K4, l K5, K6)."""
    k = np.array(k4_k6, dtype=float)
    if form == "paper_eq2":
        k[0:2] *= arm_length_m
    elif form != "direct":
        raise ValueError(f"angular_drag_form must be direct or paper_eq2, got {form!r}")
    return k


# ---- reference transcription: one function per equation ---------------------------------------------


def rotor_moment_body_nm(thrusts_n: np.ndarray, reaction_torques_nm: np.ndarray, positions_body_m: np.ndarray):
    """M_rotors = sum_i r_i x (F_i e3) + sum_i tau_i e3 (thrust lever arms plus reaction torques)."""
    lever = np.cross(positions_body_m, thrusts_n[:, None] * E3).sum(axis=0)
    return lever + reaction_torques_nm.sum() * E3


def rotor_angular_momentum_body(omega_rad_s: np.ndarray, spin: np.ndarray, jr_kg_m2: float) -> np.ndarray:
    """h_r = Jr sum_i(s_i Omega_i) e3: the rotors' spin angular momentum in the body frame."""
    return jr_kg_m2 * float(np.dot(spin, omega_rad_s)) * E3


def external_wrench(rot_body_to_world: np.ndarray, forces: Sequence[ExternalForce]):
    """Sum of forces F_k (world) applied at r_k (body): (sum F_k world, sum r_k x (R^T F_k) body)."""
    f_world = np.zeros(3)
    m_body = np.zeros(3)
    for f, r in forces:
        f = np.asarray(f, dtype=float)
        f_world += f
        m_body += np.cross(np.asarray(r, dtype=float), rot_body_to_world.T @ f)
    return f_world, m_body


def translational_acceleration_world(
    rot_body_to_world: np.ndarray, thrust_total_n: float, v_world_m_s: np.ndarray, f_ext_world_n: np.ndarray,
    vc: VehicleConstants,
) -> np.ndarray:
    """Newton: m dv/dt = R T e3 - m g e3 - K_lin v + F_ext (world frame)."""
    force = rot_body_to_world @ (thrust_total_n * E3) - vc.mass_kg * vc.g_m_s2 * E3
    force = force - vc.k_lin_n_s_m * v_world_m_s + f_ext_world_n
    return force / vc.mass_kg


def angular_acceleration_body(
    w_body_rad_s: np.ndarray, m_body_nm: np.ndarray, h_rotor_body: np.ndarray, vc: VehicleConstants
) -> np.ndarray:
    """Euler: I dw/dt = M - w x (I w) - w x (Jr sum(s_i Omega_i) e3) - K_ang w (body frame).

    K_ang is VehicleConstants.k_ang_nm_s_rad: (K4, K5, K6) or the paper's eq. 2 (l K4, l K5, K6).
    """
    i_w = vc.inertia_kg_m2 @ w_body_rad_s
    rhs = m_body_nm - np.cross(w_body_rad_s, i_w) - np.cross(w_body_rad_s, h_rotor_body)
    rhs = rhs - vc.k_ang_nm_s_rad * w_body_rad_s
    return vc.inertia_inv @ rhs


def state_derivative(
    x: np.ndarray, omega_cmd_eff_rad_s: np.ndarray, vc: VehicleConstants, forces: Sequence[ExternalForce] = ()
) -> np.ndarray:
    """dx/dt of the 17-state (reference). ``omega_cmd_eff_rad_s`` is already dead-banded and saturated."""
    v, q, w, omega = x[V], x[Q], x[W], x[OMEGA]
    rot = quat_to_rot(q)
    tau = spin_through_time_constant_s(omega, vc.tau_m_s, vc.spin_through_band_rad_s, vc.spin_through_lag_factor)
    omega_dot = motor_lag_derivative(omega, omega_cmd_eff_rad_s, tau)
    thrusts = rotor_thrust_n(omega, vc.kf_fwd, vc.kf_rev)
    reaction = rotor_reaction_torque_nm(omega, omega_dot, vc.spin, vc.km_fwd, vc.km_rev, vc.jr_kg_m2)
    f_ext, m_ext = external_wrench(rot, forces)
    v_dot = translational_acceleration_world(rot, float(thrusts.sum()), v, f_ext, vc)
    m_body = rotor_moment_body_nm(thrusts, reaction, vc.rotor_positions_body_m) + m_ext
    w_dot = angular_acceleration_body(w, m_body, rotor_angular_momentum_body(omega, vc.spin, vc.jr_kg_m2), vc)
    return np.concatenate([v, v_dot, quat_derivative(q, w), w_dot, omega_dot])


def rk4_step(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, h: float) -> np.ndarray:
    """One classical Runge-Kutta 4 step of dx/dt = f(x) (inputs held constant over the step)."""
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def normalize_state_quaternion(x: np.ndarray) -> np.ndarray:
    """Project q back onto the unit sphere after a step (RK4 drifts off it at O(h^5))."""
    x = x.copy()
    x[Q] /= np.linalg.norm(x[Q])
    return x


# ---- fast scalar transcription (single vehicle) -------------------------------------------------------


class ScalarModel:
    """The reference equations hand-expanded in Python floats (diagonal inertia, X layout from params).

    ``forces`` is a sequence of 6-tuples (Fx, Fy, Fz world N, rx, ry, rz body m).
    """

    def __init__(self, vc: VehicleConstants):
        if np.count_nonzero(vc.inertia_kg_m2 - np.diag(np.diag(vc.inertia_kg_m2))):
            raise ValueError("ScalarModel needs a diagonal inertia")
        self.m = vc.mass_kg
        self.g = vc.g_m_s2
        self.ixx, self.iyy, self.izz = (float(i) for i in np.diag(vc.inertia_kg_m2))
        self.rx = tuple(float(v) for v in vc.rotor_positions_body_m[:, 0])
        self.ry = tuple(float(v) for v in vc.rotor_positions_body_m[:, 1])
        self.s = tuple(float(v) for v in vc.spin)
        self.kfp, self.kfn, self.kmp, self.kmn = vc.kf_fwd, vc.kf_rev, vc.km_fwd, vc.km_rev
        self.jr = vc.jr_kg_m2
        self.inv_tau = 1.0 / vc.tau_m_s
        self.band = vc.spin_through_band_rad_s if vc.spin_through_lag_factor != 1.0 else 0.0
        self.inv_tau_band = 1.0 / (vc.tau_m_s * vc.spin_through_lag_factor)
        self.k1, self.k2, self.k3 = (float(k) for k in vc.k_lin_n_s_m)
        self.k4, self.k5, self.k6 = (float(k) for k in vc.k_ang_nm_s_rad)
        self._stage = self._stage_derivative()

    def _stage_derivative(self):
        """:meth:`derivative` without the position part, on scalars, the constants bound once (a closure):
        (v, q, w, O, cmd, forces) -> the 14 derivatives of v, q, w, O. The same expressions, in the same
        order, as :meth:`derivative` (bit for bit; test_plant checks rk4_step against rk4_step_lists)."""
        inv_tau, jr = self.inv_tau, self.jr
        s1, s2, s3, s4 = self.s
        band, ib = self.band, self.inv_tau_band
        kfp, kfn, kmp, kmn = self.kfp, self.kfn, self.kmp, self.kmn
        rx0, rx1, rx2, rx3 = self.rx
        ry0, ry1, ry2, ry3 = self.ry
        k1, k2, k3, k4, k5, k6 = self.k1, self.k2, self.k3, self.k4, self.k5, self.k6
        m, g = self.m, self.g
        ixx, iyy, izz = self.ixx, self.iyy, self.izz

        def stage(vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, o1, o2, o3, o4, c1, c2, c3, c4, forces):
            if band > 0.0:
                d1 = (c1 - o1) * (ib if abs(o1) < band else inv_tau)
                d2 = (c2 - o2) * (ib if abs(o2) < band else inv_tau)
                d3 = (c3 - o3) * (ib if abs(o3) < band else inv_tau)
                d4 = (c4 - o4) * (ib if abs(o4) < band else inv_tau)
            else:
                d1 = (c1 - o1) * inv_tau
                d2 = (c2 - o2) * inv_tau
                d3 = (c3 - o3) * inv_tau
                d4 = (c4 - o4) * inv_tau
            a1, a2, a3, a4 = o1 * abs(o1), o2 * abs(o2), o3 * abs(o3), o4 * abs(o4)
            f1 = (kfp if o1 >= 0.0 else kfn) * a1
            f2 = (kfp if o2 >= 0.0 else kfn) * a2
            f3 = (kfp if o3 >= 0.0 else kfn) * a3
            f4 = (kfp if o4 >= 0.0 else kfn) * a4
            thrust = f1 + f2 + f3 + f4
            mx = ry0 * f1 + ry1 * f2 + ry2 * f3 + ry3 * f4
            my = -(rx0 * f1 + rx1 * f2 + rx2 * f3 + rx3 * f4)
            mz = -(
                s1 * ((kmp if o1 >= 0.0 else kmn) * a1 + jr * d1)
                + s2 * ((kmp if o2 >= 0.0 else kmn) * a2 + jr * d2)
                + s3 * ((kmp if o3 >= 0.0 else kmn) * a3 + jr * d3)
                + s4 * ((kmp if o4 >= 0.0 else kmn) * a4 + jr * d4)
            )
            r02 = 2.0 * (qx * qz + qw * qy)
            r12 = 2.0 * (qy * qz - qw * qx)
            r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
            fx = thrust * r02 - k1 * vx
            fy = thrust * r12 - k2 * vy
            fz = thrust * r22 - k3 * vz - m * g
            if forces:
                r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
                r01 = 2.0 * (qx * qy - qw * qz)
                r10 = 2.0 * (qx * qy + qw * qz)
                r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
                r20 = 2.0 * (qx * qz - qw * qy)
                r21 = 2.0 * (qy * qz + qw * qx)
                for ex, ey, ez, px, py, pz in forces:
                    fx += ex
                    fy += ey
                    fz += ez
                    bx = r00 * ex + r10 * ey + r20 * ez
                    by = r01 * ex + r11 * ey + r21 * ez
                    bz = r02 * ex + r12 * ey + r22 * ez
                    mx += py * bz - pz * by
                    my += pz * bx - px * bz
                    mz += px * by - py * bx
            inv_m = 1.0 / m
            h = jr * (s1 * o1 + s2 * o2 + s3 * o3 + s4 * o4)
            return (
                fx * inv_m, fy * inv_m, fz * inv_m,
                0.5 * (-qx * wx - qy * wy - qz * wz),
                0.5 * (qw * wx + qy * wz - qz * wy),
                0.5 * (qw * wy - qx * wz + qz * wx),
                0.5 * (qw * wz + qx * wy - qy * wx),
                (mx - (izz - iyy) * wy * wz - h * wy - k4 * wx) / ixx,
                (my - (ixx - izz) * wz * wx + h * wx - k5 * wy) / iyy,
                (mz - (iyy - ixx) * wx * wy - k6 * wz) / izz,
                d1, d2, d3, d4,
            )  # fmt: skip

        return stage

    def derivative(self, x: Sequence[float], cmd: Sequence[float], forces: Sequence[Sequence[float]]) -> list:
        _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, o1, o2, o3, o4 = x
        inv_tau, jr = self.inv_tau, self.jr
        s1, s2, s3, s4 = self.s
        if self.band > 0.0:  # 3D ESC spin-through band: a slower lag near zero speed
            b, ib = self.band, self.inv_tau_band
            d1 = (cmd[0] - o1) * (ib if abs(o1) < b else inv_tau)
            d2 = (cmd[1] - o2) * (ib if abs(o2) < b else inv_tau)
            d3 = (cmd[2] - o3) * (ib if abs(o3) < b else inv_tau)
            d4 = (cmd[3] - o4) * (ib if abs(o4) < b else inv_tau)
        else:
            d1 = (cmd[0] - o1) * inv_tau
            d2 = (cmd[1] - o2) * inv_tau
            d3 = (cmd[2] - o3) * inv_tau
            d4 = (cmd[3] - o4) * inv_tau
        # F_i = kf(sign) O|O| and km(sign) O|O| share O|O|
        a1, a2, a3, a4 = o1 * abs(o1), o2 * abs(o2), o3 * abs(o3), o4 * abs(o4)
        kfp, kfn, kmp, kmn = self.kfp, self.kfn, self.kmp, self.kmn
        f1 = (kfp if o1 >= 0.0 else kfn) * a1
        f2 = (kfp if o2 >= 0.0 else kfn) * a2
        f3 = (kfp if o3 >= 0.0 else kfn) * a3
        f4 = (kfp if o4 >= 0.0 else kfn) * a4
        thrust = f1 + f2 + f3 + f4
        rx, ry = self.rx, self.ry
        mx = ry[0] * f1 + ry[1] * f2 + ry[2] * f3 + ry[3] * f4
        my = -(rx[0] * f1 + rx[1] * f2 + rx[2] * f3 + rx[3] * f4)
        mz = -(
            s1 * ((kmp if o1 >= 0.0 else kmn) * a1 + jr * d1)
            + s2 * ((kmp if o2 >= 0.0 else kmn) * a2 + jr * d2)
            + s3 * ((kmp if o3 >= 0.0 else kmn) * a3 + jr * d3)
            + s4 * ((kmp if o4 >= 0.0 else kmn) * a4 + jr * d4)
        )
        # Third column of R (body z in world) for the thrust direction.
        r02 = 2.0 * (qx * qz + qw * qy)
        r12 = 2.0 * (qy * qz - qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        fx = thrust * r02 - self.k1 * vx
        fy = thrust * r12 - self.k2 * vy
        fz = thrust * r22 - self.k3 * vz - self.m * self.g
        if forces:
            r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
            r01 = 2.0 * (qx * qy - qw * qz)
            r10 = 2.0 * (qx * qy + qw * qz)
            r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
            r20 = 2.0 * (qx * qz - qw * qy)
            r21 = 2.0 * (qy * qz + qw * qx)
            for ex, ey, ez, px, py, pz in forces:
                fx += ex
                fy += ey
                fz += ez
                bx = r00 * ex + r10 * ey + r20 * ez  # R^T F
                by = r01 * ex + r11 * ey + r21 * ez
                bz = r02 * ex + r12 * ey + r22 * ez
                mx += py * bz - pz * by  # r x (R^T F)
                my += pz * bx - px * bz
                mz += px * by - py * bx
        inv_m = 1.0 / self.m
        ixx, iyy, izz = self.ixx, self.iyy, self.izz
        h = jr * (s1 * o1 + s2 * o2 + s3 * o3 + s4 * o4)
        # - w x (I w) - w x (h e3) - K_ang w
        wdx = (mx - (izz - iyy) * wy * wz - h * wy - self.k4 * wx) / ixx
        wdy = (my - (ixx - izz) * wz * wx + h * wx - self.k5 * wy) / iyy
        wdz = (mz - (iyy - ixx) * wx * wy - self.k6 * wz) / izz
        return [
            vx, vy, vz,
            fx * inv_m, fy * inv_m, fz * inv_m,
            0.5 * (-qx * wx - qy * wy - qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx),
            0.5 * (qw * wz + qx * wy - qy * wx),
            wdx, wdy, wdz,
            d1, d2, d3, d4,
        ]  # fmt: skip

    def rk4_step(self, x: Sequence[float], cmd: Sequence[float], forces: Sequence[Sequence[float]], h: float) -> list:
        """RK4 with inputs held, then q renormalised: :meth:`rk4_step_lists` bit for bit, ~2x faster.

        The same float operations in the same order, with the stages in local scalars instead of lists:
        the position derivative of a stage is its velocity, so stage positions are never formed.
        """
        d = self._stage
        _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, o1, o2, o3, o4 = x
        c1, c2, c3, c4 = cmd
        hh = 0.5 * h
        # k1 (the derivative of a stage is (v, dv, dq, dw, dO); the stage state is x + c h k)
        a1 = d(vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, o1, o2, o3, o4, c1, c2, c3, c4, forces)
        b1 = d(vx + hh * a1[0], vy + hh * a1[1], vz + hh * a1[2], qw + hh * a1[3], qx + hh * a1[4],
               qy + hh * a1[5], qz + hh * a1[6], wx + hh * a1[7], wy + hh * a1[8], wz + hh * a1[9],
               o1 + hh * a1[10], o2 + hh * a1[11], o3 + hh * a1[12], o4 + hh * a1[13], c1, c2, c3, c4, forces)
        e1 = d(vx + hh * b1[0], vy + hh * b1[1], vz + hh * b1[2], qw + hh * b1[3], qx + hh * b1[4],
               qy + hh * b1[5], qz + hh * b1[6], wx + hh * b1[7], wy + hh * b1[8], wz + hh * b1[9],
               o1 + hh * b1[10], o2 + hh * b1[11], o3 + hh * b1[12], o4 + hh * b1[13], c1, c2, c3, c4, forces)
        g1 = d(vx + h * e1[0], vy + h * e1[1], vz + h * e1[2], qw + h * e1[3], qx + h * e1[4],
               qy + h * e1[5], qz + h * e1[6], wx + h * e1[7], wy + h * e1[8], wz + h * e1[9],
               o1 + h * e1[10], o2 + h * e1[11], o3 + h * e1[12], o4 + h * e1[13], c1, c2, c3, c4, forces)
        h6 = h / 6.0
        # Position: the stage velocities are the stage states' v = x_v + c h k_v (recomputed: same floats).
        vx2, vy2, vz2 = vx + hh * a1[0], vy + hh * a1[1], vz + hh * a1[2]
        vx3, vy3, vz3 = vx + hh * b1[0], vy + hh * b1[1], vz + hh * b1[2]
        vx4, vy4, vz4 = vx + h * e1[0], vy + h * e1[1], vz + h * e1[2]
        out = [x[0] + h6 * (vx + 2.0 * vx2 + 2.0 * vx3 + vx4),
               x[1] + h6 * (vy + 2.0 * vy2 + 2.0 * vy3 + vy4),
               x[2] + h6 * (vz + 2.0 * vz2 + 2.0 * vz3 + vz4)]
        rest = (vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, o1, o2, o3, o4)
        out += [xi + h6 * (p + 2.0 * q + 2.0 * r + s) for xi, p, q, r, s in zip(rest, a1, b1, e1, g1, strict=True)]
        n = 1.0 / math.sqrt(out[6] * out[6] + out[7] * out[7] + out[8] * out[8] + out[9] * out[9])
        out[6] *= n
        out[7] *= n
        out[8] *= n
        out[9] *= n
        return out

    def rk4_step_lists(self, x: list, cmd: Sequence[float], forces: Sequence[Sequence[float]], h: float) -> list:
        """RK4 with inputs held, then q renormalised (same as rk4_step + normalize_state_quaternion).

        The plain transcription of :meth:`rk4_step` (lists of stages through :meth:`derivative`); the fast
        one must equal it bit for bit (test_plant)."""
        f = self.derivative
        hh = 0.5 * h
        k1 = f(x, cmd, forces)
        k2 = f([a + hh * b for a, b in zip(x, k1, strict=True)], cmd, forces)
        k3 = f([a + hh * b for a, b in zip(x, k2, strict=True)], cmd, forces)
        k4 = f([a + h * b for a, b in zip(x, k3, strict=True)], cmd, forces)
        h6 = h / 6.0
        out = [a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]
        n = 1.0 / math.sqrt(out[6] * out[6] + out[7] * out[7] + out[8] * out[8] + out[9] * out[9])
        out[6] *= n
        out[7] *= n
        out[8] *= n
        out[9] *= n
        return out
