"""Geometric tracking controller on SE(3) (Lee, Leok, McClamroch, CDC 2010), unidirectional thrust. No rclpy.

The baseline a normal quadrotor flies (forward-only rotors, no flip), with z up (their paper has z down):
  F_d = -k_x e_x - k_v e_v + m g e3 + m x''_d;  f = F_d . R e3, clamped >= 0                   (eq. 11)
  b3d = F_d / |F_d|;  b2d = b3d x b1d / |b3d x b1d|;  R_d = [b2d x b3d, b2d, b3d]              (Sec. III-A)
  e_R = 1/2 (R_d^T R - R^T R_d)^vee;  e_W = W - R^T R_d W_d                                   (eq. 10)
  M = -k_R e_R - k_W e_W + W x J W - J (hat(W) R^T R_d W_d - R^T R_d W_d')                    (eq. 12)
b1d points along the setpoint heading; W_d from b3d' (F_d' from the commanded thrust's acceleration), W_d' = 0.
Guards: |e_x| is capped, and F_d keeps an upward part and a tilt limit (b3d on the upper hemisphere). The wrench
goes through BTC's prioritized allocator with each rotor in [0, F_max].
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from btc_common.param_spec import DIMENSIONLESS, param, params_dataclass
from btc_common.params_io import dataclass_from_dict, node_section, read_params_file
from btc_common.rotations import E3, cross3, euler_zyx_from_quat, quat_to_rot
from btc_common.types import RiskSample, Setpoint, StateEstimate
from btc_common.vehicle import VehicleParams

from .allocation import Allocator
from .flip import attitude_error, limit_desired_acceleration, rate_error, vee
from .hopf import unit_vector_derivative
from .params import Vec3, default_config_path
from .supervisor import Mode

SECTION = "geometric_se3"


@params_dataclass
class Se3Params:
    """Gains and guards of the SE(3) baseline (section ``geometric_se3`` of btc_controller.yaml)."""

    rate_hz: float = param("control rate", "Hz", ge=10)
    k_x: Vec3 = param("position gain k_x of F_d = -k_x e_x - k_v e_v + m g e3, x y z", "N/m", gt=0)
    k_v: Vec3 = param("velocity gain k_v, x y z", "N s/m", gt=0)
    k_r: Vec3 = param("attitude gain k_R of M = -k_R e_R - k_W e_W + ..., roll pitch yaw", "N m/rad", gt=0)
    k_w: Vec3 = param("body-rate gain k_W, roll pitch yaw", "N m s/rad", gt=0)
    position_error_max_m: float = param("cap on |e_x|", "m", gt=0)
    thrust_z_min_fraction_of_weight: float = param("hemisphere guard: F_d,z >= fraction m g", DIMENSIONLESS, gt=0,
                                                   le=1)
    tilt_max_rad: float = param("hemisphere guard: tilt(F_d) <= tilt_max", "rad", gt=0, lt=math.pi / 2)
    use_rate_feedforward: bool = param("W_d from b3d' (F_d' from the model acceleration of the commanded thrust)")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz


def load_se3_params(path: str | Path | None = None) -> Se3Params:
    """The ``geometric_se3`` section of btc_controller.yaml (default: the package's own)."""
    return dataclass_from_dict(Se3Params, node_section(read_params_file(path or default_config_path()), SECTION))


def desired_force(e_x, e_v, k_x, k_v, mass_kg: float, g_m_s2: float, accel_ref=None) -> np.ndarray:
    """F_d = -k_x e_x - k_v e_v + m g e3 + m x''_d (Lee et al. eq. 11, z up)."""
    f = -np.asarray(k_x) * e_x - np.asarray(k_v) * e_v + mass_kg * g_m_s2 * E3
    return f if accel_ref is None else f + mass_kg * np.asarray(accel_ref)


def limit_desired_force(f_d, df_d, fz_min_n: float, tilt_max_rad: float):
    """Keep F_d on the upper hemisphere: F_d,z >= fz_min and tilt(F_d) <= tilt_max (clipped parts: F_d' = 0).

    The same cone limit as the flip law's (it is scale-free, so force or acceleration alike)."""
    return limit_desired_acceleration(f_d, df_d, fz_min_n, tilt_max_rad)


def desired_attitude(b3d, db3d, b1d) -> tuple[np.ndarray, np.ndarray]:
    """R_d = [b2d x b3d, b2d, b3d] with b2d = b3d x b1d / |b3d x b1d|, and R_d' for a constant b1d."""
    b1d = np.asarray(b1d, dtype=float)
    b2d, db2d = unit_vector_derivative(cross3(b3d, b1d), cross3(db3d, b1d))
    b1 = cross3(b2d, b3d)
    db1 = cross3(db2d, b3d) + cross3(b2d, db3d)
    return np.column_stack([b1, b2d, b3d]), np.column_stack([db1, db2d, db3d])


def lee_moment(e_r, e_w, w_body, inertia_diag, k_r, k_w, rot, rot_d, w_d, dw_d=None) -> np.ndarray:
    """M = -k_R e_R - k_W e_W + W x J W - J (hat(W) R^T R_d W_d - R^T R_d W_d') (Lee et al. eq. 12)."""
    j = np.asarray(inertia_diag, dtype=float)
    w = np.asarray(w_body, dtype=float)
    rtrd = rot.T @ rot_d
    w_d_body = rtrd @ w_d
    ff = cross3(w, w_d_body)
    if dw_d is not None:
        ff = ff - rtrd @ dw_d
    return -np.asarray(k_r) * e_r - np.asarray(k_w) * e_w + cross3(w, j * w) - j * ff


@dataclass(slots=True)  # per-tick value: see btc_controller.controller_types
class Se3Output:
    """What one tick commands; the fields the sweep and the nodes read share BtcController's names."""

    rotor_speed_rad_s: np.ndarray  # (4,) >= 0
    thrust_n: np.ndarray  # (4,) per-rotor, >= 0
    normalized: np.ndarray  # (4,) in [0, 1]
    collective_thrust_n: float
    moment_body_nm: np.ndarray  # (3,) achieved by the allocation
    force_desired_world_n: np.ndarray
    attitude_error: np.ndarray  # e_R
    rate_error_rad_s: np.ndarray  # e_W
    mode: Mode  # always NOMINAL: this controller has one law
    eta: int  # always +1
    disturbance: np.ndarray  # (3,) zeros: no observer
    step_time_s: float


class GeometricSe3Controller:
    """Lee et al.'s SE(3) controller with forward-only rotors; ``step`` has BtcController's signature."""

    def __init__(self, params: Se3Params, vehicle_params: VehicleParams):
        self.params, self.vp = params, vehicle_params
        self.dt = params.dt_s
        self.m = vehicle_params.mass_kg
        self.g = vehicle_params.gravity_m_s2
        self.inertia = np.asarray(vehicle_params.inertia_diag_kg_m2, dtype=float)
        self.allocator = Allocator(vehicle_params, sign_iterations=1)
        self.f_max = vehicle_params.max_thrust_per_rotor_n
        self.reset()

    def reset(self) -> None:
        self._setpoint = None
        self._thrust_n = self.m * self.g

    def snapshot(self) -> tuple:
        """Setpoint held, last achieved thrust (rate feedforward) and the allocator's sign pattern."""
        return (self._setpoint, self._thrust_n, self.allocator.snapshot())

    def restore(self, snap: tuple) -> None:
        self._setpoint, self._thrust_n, signs = snap
        self.allocator.restore(signs)

    def step(self, now_s: float, estimate: StateEstimate, risk: RiskSample | None = None,
             setpoint: Setpoint | None = None) -> Se3Output:
        """One tick on ``estimate`` (always valid: this baseline has no fault handling); ``risk`` is ignored."""
        t0 = time.perf_counter()
        prm = self.params
        p = np.asarray(estimate.p_world_m, dtype=float)
        v = np.asarray(estimate.v_world_m_s, dtype=float)
        q = np.asarray(estimate.q_wxyz, dtype=float)
        w = np.asarray(estimate.w_body_rad_s, dtype=float)
        rot = quat_to_rot(q / math.sqrt(float(q @ q)))
        if setpoint is not None:
            self._setpoint = (np.asarray(setpoint.position_m, dtype=float), float(setpoint.yaw_rad))
        elif self._setpoint is None:  # hold where it started
            self._setpoint = (p.copy(), float(euler_zyx_from_quat(q)[2]))
        p_ref, yaw_ref = self._setpoint
        e_x = p - p_ref
        n_ex = math.sqrt(float(e_x @ e_x))
        capped = n_ex > prm.position_error_max_m
        if capped:  # a far setpoint must not demand more than hover-and-tilt can give
            e_x *= prm.position_error_max_m / n_ex
        f_d = desired_force(e_x, v, prm.k_x, prm.k_v, self.m, self.g)
        if prm.use_rate_feedforward:
            accel = (self._thrust_n / self.m) * rot[:, 2] - self.g * E3
            df_d = (0.0 if capped else -np.asarray(prm.k_x) * v) - np.asarray(prm.k_v) * accel
        else:
            df_d = np.zeros(3)
        f_d, df_d = limit_desired_force(f_d, df_d, prm.thrust_z_min_fraction_of_weight * self.m * self.g,
                                        prm.tilt_max_rad)
        b3d, db3d = unit_vector_derivative(f_d, df_d)
        rot_d, drot_d = desired_attitude(b3d, db3d, (math.cos(yaw_ref), math.sin(yaw_ref), 0.0))
        w_d = vee(rot_d.T @ drot_d)
        e_r = attitude_error(rot, rot_d)
        e_w = rate_error(rot, rot_d, w, w_d)
        moment = lee_moment(e_r, e_w, w, self.inertia, prm.k_r, prm.k_w, rot, rot_d, w_d)
        thrust = max(0.0, float(f_d @ rot[:, 2]))  # unidirectional: no pulling
        mixed = self.allocator.mix((thrust, *moment), 0.0, self.f_max)
        self._thrust_n = float(mixed.wrench_achieved[0])
        omega = np.maximum(mixed.rotor_speed_rad_s, 0.0)  # forward-only ESCs (exact 0 never goes negative)
        return Se3Output(
            rotor_speed_rad_s=omega,
            thrust_n=mixed.thrust_n,
            normalized=omega / self.vp.omega_max_rad_s,
            collective_thrust_n=self._thrust_n,
            moment_body_nm=mixed.wrench_achieved[1:].copy(),
            force_desired_world_n=f_d,
            attitude_error=e_r,
            rate_error_rad_s=e_w,
            mode=Mode.NOMINAL,
            eta=1,
            disturbance=np.zeros(3),
            step_time_s=time.perf_counter() - t0,
        )
