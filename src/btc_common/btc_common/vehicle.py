"""The airframe model: typed VehicleParams, loaded from btc_common's config/vehicle.yaml (no rclpy).

``VehicleParams`` is the single source of the airframe: the simulator, the controller's allocation and
the hardware bridges' thrust curve all read it (never a copy of its numbers). vehicle.yaml is a ROS 2
params file (``/**: ros__parameters: vehicle: ...``), so the same file can be passed to any node with
``--ros-args --params-file``; every node that needs the airframe declares the ``vehicle.*`` parameters,
and every other node given them validates them all the same (btc_common.node_common): a physically
impossible airframe (negative mass, inertia violating the triangle inequality, rotors that cannot lift
it or lie on one line, overlapping propellers...) is an error naming the ``vehicle.*`` key in every node.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .param_spec import DIMENSIONLESS, below, param, params_dataclass, rule
from .params_io import (
    ParameterError,
    dataclass_from_dict,
    node_section,
    package_config_path,
    read_params_file,
)

PACKAGE = "btc_common"
VEHICLE_FILE = "vehicle.yaml"
Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]


def _triangle(p, v) -> bool:
    ixx, iyy, izz = v
    return ixx + iyy >= izz and iyy + izz >= ixx and izz + ixx >= iyy


def _authority(p, v) -> bool:
    """Thrust, roll and pitch from the four thrusts: rows 1, y_i, -x_i have rank 3 (rotors on a line or on one
    spot leave an axis without authority; the allocation would be singular)."""
    r = p.rotor_positions_body_m
    return np.linalg.matrix_rank(np.vstack([np.ones(4), r[:, 1], -r[:, 0]]), tol=1e-6 * p.arm_length_m) == 3


def _closest_rotor_axes_m(p) -> float:
    r = p.rotor_positions_body_m
    return min(float(np.linalg.norm(r[i] - r[j])) for i in range(4) for j in range(i + 1, 4))


@params_dataclass
class VehicleParams:
    """Quadrotor with reversible rotors (Table II with kf/km corrected: docs/design.md, "Deviations from the paper")."""

    mass_kg: float = param("vehicle mass m", "kg", gt=0)
    inertia_diag_kg_m2: Vec3 = param("principal inertia Ixx, Iyy, Izz about the base_link axes", "kg m^2", gt=0,
                                     rule=rule("must obey the triangle inequality of a rigid body (Ixx + Iyy >= "
                                               "Izz, ...)", _triangle))
    arm_length_m: float = param("distance l from the centre to each rotor axis", "m", gt=0)
    rotor_angles_deg: Vec4 = param("position angle of rotor i from +x_body, counter-clockwise (X: 45, 135, ...; "
                                   "rotor 1 front-left)",
                                   "deg", ge=-360, le=360,
                                   rule=rule("the rotors must give roll and pitch authority (not all on one line)",
                                             _authority))
    spin_directions: tuple[int, int, int, int] = param(
        "spin direction s_i: +1 counter-clockwise seen from above, -1 clockwise", DIMENSIONLESS, ge=-1, le=1,
        rule=rule("each must be +1 or -1, two of each (the reaction torques cancel)",
                  lambda p, v: all(s in (-1, 1) for s in v) and sum(v) == 0))
    kf_n_s2_rad2: float = param("forward thrust coefficient kf(+): F = kf Omega |Omega|", "N s^2/rad^2", gt=0)
    km_nm_s2_rad2: float = param("forward drag-torque coefficient km(+): tau = km Omega |Omega|", "N m s^2/rad^2",
                                 gt=0)
    eta_rev: float = param("reverse thrust efficiency: kf(-) = eta_rev kf(+)", DIMENSIONLESS, gt=0, le=1)
    km_rev_ratio: float = param("reverse drag-torque ratio: km(-) = km_rev_ratio km(+)", DIMENSIONLESS, gt=0, le=1)
    rotor_inertia_kg_m2: float = param("rotor + motor bell inertia Jr about the spin axis", "kg m^2", ge=0)
    motor_time_constant_s: float = param("first-order motor lag tau_m", "s", gt=0)
    omega_max_rad_s: float = param("rotor speed limit |Omega| <= omega_max", "rad/s", gt=0,
                                   rule=rule("must give 4 kf omega_max^2 > m g (the rotors can lift the vehicle)",
                                             lambda p, v: p.max_total_thrust_n > p.mass_kg * p.gravity_m_s2,
                                             lambda p, v: f"got {p.max_total_thrust_n:.4g} N for a weight of "
                                                          f"{p.mass_kg * p.gravity_m_s2:.4g} N"))
    esc_dead_band_rad_s: float = param("commands with |Omega_cmd| below this give Omega = 0 (ESC dead band)", "rad/s",
                                       ge=0, rule=below("omega_max_rad_s"))
    prop_diameter_m: float = param("propeller diameter", "m", gt=0,
                                   rule=rule("must be < the distance between neighbouring rotor axes (no overlap)",
                                             lambda p, v: v < _closest_rotor_axes_m(p),
                                             lambda p, v: f"got {v:g} m, closest rotor axes "
                                                          f"{_closest_rotor_axes_m(p):.3g} m apart"))
    drag_linear_n_s_m: Vec3 = param("linear drag K1..K3 (world frame)", "N s/m", ge=0)
    drag_angular_nm_s_rad: Vec3 = param("angular drag K4..K6 (body frame)", "N m s/rad", ge=0)
    gravity_m_s2: float = param("gravitational acceleration g", "m/s^2", gt=0)

    # Derived quantities (one place, so nobody re-derives them differently).
    @property
    def inertia_kg_m2(self) -> np.ndarray:
        return np.diag(self.inertia_diag_kg_m2)

    @property
    def rotor_positions_body_m(self) -> np.ndarray:
        """4x3 rotor hub positions in base_link (FLU), z = 0."""
        a = np.deg2rad(np.asarray(self.rotor_angles_deg))
        return self.arm_length_m * np.stack([np.cos(a), np.sin(a), np.zeros(4)], axis=1)

    @property
    def spin(self) -> np.ndarray:
        return np.asarray(self.spin_directions, dtype=float)

    @property
    def kf_rev(self) -> float:
        return self.eta_rev * self.kf_n_s2_rad2

    @property
    def km_rev(self) -> float:
        return self.km_rev_ratio * self.km_nm_s2_rad2

    @property
    def max_thrust_per_rotor_n(self) -> float:
        return self.kf_n_s2_rad2 * self.omega_max_rad_s**2

    @property
    def min_thrust_per_rotor_n(self) -> float:
        """Most negative thrust (full reverse), N."""
        return -self.kf_rev * self.omega_max_rad_s**2

    @property
    def max_total_thrust_n(self) -> float:
        return 4 * self.max_thrust_per_rotor_n

    @property
    def hover_rotor_speed_rad_s(self) -> float:
        """Forward speed at which four rotors carry m g: sqrt(m g / (4 kf))."""
        return math.sqrt(self.mass_kg * self.gravity_m_s2 / (4 * self.kf_n_s2_rad2))


def vehicle_config_path() -> Path:
    return package_config_path(PACKAGE, VEHICLE_FILE)


def vehicle_from_section(section: dict) -> VehicleParams:
    """The ``vehicle`` block of a merged node section (ROS params-file layout)."""
    if "vehicle" not in section:
        raise ParameterError("vehicle", "missing")
    return dataclass_from_dict(VehicleParams, section["vehicle"], prefix="vehicle.")


def load_vehicle_params(path: str | Path | None = None) -> VehicleParams:
    """Load the ``vehicle`` block of vehicle.yaml (the ``/**`` section), or of another params file."""
    return vehicle_from_section(node_section(read_params_file(path or vehicle_config_path()), "/**"))
