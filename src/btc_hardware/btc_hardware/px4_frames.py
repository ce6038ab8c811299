"""PX4 VehicleOdometry (NED / FRD, microsecond timestamps) -> REP-103/105 odometry (no rclpy, no px4_msgs).

One function per conversion; the frame changes are mavlink_frames' (MAVLink and PX4 share NED / FRD): pose in
``pose_frame`` (NED or FRD) -> map ENU, velocity in ``velocity_frame`` (NED, FRD world or FRD body) -> base_link
FLU, per-axis variances -> 6x6 covariances. Samples the controller would refuse (a non-unit quaternion, with its
tolerance) are refused here, not normalised. Time: ``synced`` takes timestamp_sample (us) as the ROS stamp (the
uXRCE-DDS client's time sync puts PX4's stamps on the agent's clock); ``arrival`` never trusts PX4's clock base:
the arrival time on the node clock minus the age PX4 reported (timestamp - timestamp_sample).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from btc_common.rotations import quat_to_rot

from .mavlink_frames import (
    quaternion_ned_frd_to_enu_flu,
    vector_frd_to_flu,
    vector_ned_to_enu,
    world_velocity_to_body,
)

# px4_msgs/msg/VehicleOdometry constants (v1.16.0), repeated here so the core needs no px4_msgs import.
POSE_FRAME_NED, POSE_FRAME_FRD = 1, 2
VELOCITY_FRAME_NED, VELOCITY_FRAME_FRD, VELOCITY_FRAME_BODY_FRD = 1, 2, 3
NS_PER_US = 1000
STAMP_SOURCES = ("synced", "arrival")


@dataclass(frozen=True)
class OdometryEnuFlu:
    """Odometry in ROS frames: p, v_body, w_body (m, m/s, rad/s), q (wxyz, base_link -> map), 6x6 covariances."""

    p_map_m: np.ndarray
    q_map_base: np.ndarray
    v_base_m_s: np.ndarray
    w_base_rad_s: np.ndarray
    pose_covariance: np.ndarray  # 6x6, map frame (x, y, z, rotation about x, y, z)
    twist_covariance: np.ndarray  # 6x6, base_link frame


# ---------------------------------------------------------------------------------------------- time
def ros_stamp_ns_synced(timestamp_sample_us: int) -> int:
    """ROS stamp of a sample whose PX4 stamp is already on the ROS clock (uXRCE-DDS time sync): us -> ns."""
    return int(timestamp_sample_us) * NS_PER_US


def ros_stamp_ns_from_arrival(arrival_ns: int, timestamp_us: int, timestamp_sample_us: int) -> int:
    """ROS stamp = arrival on the node clock - the sample's age at publication (PX4's own clock difference)."""
    age_us = max(0, int(timestamp_us) - int(timestamp_sample_us))
    return int(arrival_ns) - age_us * NS_PER_US


def px4_timestamp_us(ros_ns: int) -> int:
    """PX4 timestamp (us) of a ROS time (ns); what a companion writes into /fmu/in messages."""
    return max(0, int(ros_ns) // NS_PER_US)


# -------------------------------------------------------------------------------------------- frames
@functools.cache
def controller_quaternion_tolerance() -> float:
    """The | |q| - 1 | beyond which the controller refuses odometry (btc_controller.yaml, supervisor.
    quaternion_norm_tolerance): the bridge refuses the same samples rather than normalise them into attitudes."""
    from btc_controller.params import load_controller_params

    return load_controller_params().supervisor.quaternion_norm_tolerance


def odometry_rejection_reason(pose_frame: int, velocity_frame: int, position, q, velocity,
                              angular_velocity, quaternion_tolerance: float | None = None) -> str | None:
    """Why a VehicleOdometry sample cannot become nav_msgs/Odometry (None: usable). ``quaternion_tolerance``:
    default the controller's (:func:`controller_quaternion_tolerance`)."""
    if pose_frame not in (POSE_FRAME_NED, POSE_FRAME_FRD):
        return f"pose_frame {pose_frame} is neither NED (1) nor FRD (2)"
    if velocity_frame not in (VELOCITY_FRAME_NED, VELOCITY_FRAME_FRD, VELOCITY_FRAME_BODY_FRD):
        return f"velocity_frame {velocity_frame} unknown"
    values = np.concatenate([np.ravel(position), np.ravel(q), np.ravel(velocity), np.ravel(angular_velocity)])
    if values.size != 13 or not np.all(np.isfinite(values)):
        return "non-finite (invalid) position, attitude, velocity or rate"
    tolerance = controller_quaternion_tolerance() if quaternion_tolerance is None else quaternion_tolerance
    norm = float(np.linalg.norm(np.asarray(q, dtype=float)))
    if abs(norm - 1.0) > tolerance:
        return f"attitude quaternion norm {norm:.4f} is not 1 (tolerance {tolerance:g}, the controller's)"
    return None


def velocity_to_base_flu(velocity_frame: int, v: Sequence[float], q_map_base: np.ndarray) -> np.ndarray:
    """Linear velocity in base_link (FLU): world NED / FRD velocities are rotated into the body."""
    if velocity_frame == VELOCITY_FRAME_BODY_FRD:
        return vector_frd_to_flu(v)
    return world_velocity_to_body(q_map_base, vector_ned_to_enu(v))


def axis_variance_ned_to_enu(var_ned: Sequence[float]) -> np.ndarray:
    """Per-axis variance of a world vector: ENU axes are (E, N, U) = (NED y, NED x, NED z); signs do not matter."""
    v = np.asarray(var_ned, dtype=float)
    return np.array([v[1], v[0], v[2]])


def rotated_covariance(variance_diag: Sequence[float], r_dst_src: np.ndarray) -> np.ndarray:
    """Covariance of a vector with per-axis variances in frame src, expressed in frame dst: R diag(var) R^T."""
    return r_dst_src @ np.diag(np.asarray(variance_diag, dtype=float)) @ r_dst_src.T


def _finite_or_zero(var: Sequence[float]) -> np.ndarray:
    """PX4 marks unknown variances NaN; nav_msgs has no such marker: unknown stays 0 (documented)."""
    v = np.asarray(var, dtype=float)
    return np.where(np.isfinite(v) & (v >= 0.0), v, 0.0)


def pose_covariance_map(position_variance_ned, orientation_variance_frd, q_map_base) -> np.ndarray:
    """6x6 pose covariance in map: position variances on the ENU axes, the body attitude-error variances
    rotated into map (a small body-frame error angle d_b is R d_b in the world)."""
    cov = np.zeros((6, 6))
    cov[:3, :3] = np.diag(axis_variance_ned_to_enu(_finite_or_zero(position_variance_ned)))
    # FRD -> FLU flips the sign of two axes: the per-axis variances stay where they are.
    cov[3:, 3:] = rotated_covariance(_finite_or_zero(orientation_variance_frd), quat_to_rot(q_map_base))
    return cov


def twist_covariance_base(velocity_frame: int, velocity_variance, q_map_base) -> np.ndarray:
    """6x6 twist covariance in base_link; PX4 gives no angular-rate variance (that block stays 0 = unknown)."""
    var = _finite_or_zero(velocity_variance)
    cov = np.zeros((6, 6))
    if velocity_frame == VELOCITY_FRAME_BODY_FRD:
        cov[:3, :3] = np.diag(var)
    else:
        cov[:3, :3] = rotated_covariance(axis_variance_ned_to_enu(var), quat_to_rot(q_map_base).T)
    return cov


def odometry_ned_frd_to_enu_flu(pose_frame: int, velocity_frame: int, position, q, velocity, angular_velocity,
                                position_variance, orientation_variance, velocity_variance) -> OdometryEnuFlu:
    """The whole VehicleOdometry -> ROS conversion (call :func:`odometry_rejection_reason` first)."""
    q_map_base = quaternion_ned_frd_to_enu_flu(np.asarray(q, dtype=float))
    return OdometryEnuFlu(
        p_map_m=vector_ned_to_enu(position),
        q_map_base=q_map_base,
        v_base_m_s=velocity_to_base_flu(velocity_frame, velocity, q_map_base),
        w_base_rad_s=vector_frd_to_flu(angular_velocity),
        pose_covariance=pose_covariance_map(position_variance, orientation_variance, q_map_base),
        twist_covariance=twist_covariance_base(velocity_frame, velocity_variance, q_map_base),
    )
