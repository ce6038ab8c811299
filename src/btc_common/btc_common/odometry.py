"""Message conversions shared by every node: nav_msgs/Odometry <-> StateEstimate, and stamps.

One place builds and parses odometry, so the sim, the mocap input, the controller and the risk node
agree on the frames (REP-103 / REP-105): the pose is in the world frame ``map`` (ENU, z up), the twist in
the body frame ``base_link`` (FLU); :class:`~btc_common.types.StateEstimate` carries the velocity in the
world frame (what the controller core integrates), so the conversions rotate it with the attitude.

No rclpy here (only message packages), so unit tests and offline tools use the same code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from nav_msgs.msg import Odometry

from .types import StateEstimate

FRAME_WORLD = "map"
FRAME_BODY = "base_link"
_NS_PER_S = 1_000_000_000


# ----------------------------------------------------------------------------------------- stamps
def stamp_to_s(stamp: TimeMsg) -> float:
    """builtin_interfaces/Time -> seconds (float; exact to the ns for sim times, ~0.2 us for wall epochs)."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def s_to_stamp(t_s: float) -> TimeMsg:
    """Seconds -> builtin_interfaces/Time, rounded to the nearest ns (nanosec always in [0, 1e9))."""
    sec, nanosec = s_to_sec_nanosec(t_s)
    return TimeMsg(sec=sec, nanosec=nanosec)


def s_to_sec_nanosec(t_s: float) -> tuple[int, int]:
    """Seconds -> the (sec, nanosec) of :func:`s_to_stamp`, for filling a message's stamp in place."""
    return divmod(int(round(t_s * 1e9)), _NS_PER_S)


def stamp_to_ns(stamp: TimeMsg) -> int:
    """builtin_interfaces/Time -> integer ns, exact (use it to pair messages by stamp)."""
    return int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(t_ns: int) -> TimeMsg:
    sec, nanosec = divmod(int(t_ns), _NS_PER_S)
    return TimeMsg(sec=sec, nanosec=nanosec)


# -------------------------------------------------------------------------------------- odometry
def estimate_to_odometry(est: StateEstimate, frame_world: str = FRAME_WORLD, frame_body: str = FRAME_BODY,
                         pose_covariance: Sequence[float] | None = None,
                         twist_covariance: Sequence[float] | None = None, out: Odometry | None = None) -> Odometry:
    """nav_msgs/Odometry of ``est``: header.stamp = est.stamp_s, pose in ``frame_world``, twist in ``frame_body``.

    The world-frame velocity of the estimate is expressed in the body frame (v_body = R^T v_world, R the
    body->world rotation of est.q_wxyz); body rates are already body-frame. Covariances are row-major 6x6
    (36 values); unset ones stay zero ("unknown" by nav_msgs convention is left to the caller).
    ``out``: a message this function filled before (with the same covariance arguments), filled again in
    place instead of a new one (a publisher's per-tick message: constructing an Odometry costs more than
    filling it); every field it sets is set again, the others keep what the first call left.
    """
    w, x, y, z = (float(c) for c in est.q_wxyz)
    vx, vy, vz = (float(c) for c in est.v_world_m_s)
    v_body = rotate_by_unit_quaternion(w, -x, -y, -z, vx, vy, vz)  # R^T v: the inverse rotation
    msg = Odometry() if out is None else out
    msg.header.stamp.sec, msg.header.stamp.nanosec = (s_to_sec_nanosec(est.stamp_s) if est.stamp_ns is None
                                                      else divmod(est.stamp_ns, _NS_PER_S))
    msg.header.frame_id = frame_world
    msg.child_frame_id = frame_body
    pose = msg.pose.pose
    pose.position.x, pose.position.y, pose.position.z = (float(x) for x in est.p_world_m)
    o = pose.orientation
    o.w, o.x, o.y, o.z = w, x, y, z
    tw = msg.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = v_body
    tw.angular.x, tw.angular.y, tw.angular.z = (float(x) for x in est.w_body_rad_s)
    if pose_covariance is not None:
        msg.pose.covariance = _covariance(pose_covariance, "pose_covariance")
    if twist_covariance is not None:
        msg.twist.covariance = _covariance(twist_covariance, "twist_covariance")
    return msg


def odometry_to_estimate(msg: Odometry) -> StateEstimate:
    """StateEstimate of an Odometry message (pose in map, twist in base_link), frames not checked.

    The quaternion is passed on as received (the consumer judges it); the body-frame linear twist is
    rotated into the world frame with the normalised attitude. Non-finite or zero quaternions give a NaN
    world velocity, so a NaN in the message reaches the consumer's validity check instead of vanishing.
    See :func:`odometry_frame_error` for the frame check.
    """
    pose, tw = msg.pose.pose, msg.twist.twist
    o, lin, ang = pose.orientation, tw.linear, tw.angular
    q = (o.w, o.x, o.y, o.z)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if math.isfinite(n) and n > 0:
        v_world = rotate_by_unit_quaternion(q[0] / n, q[1] / n, q[2] / n, q[3] / n, lin.x, lin.y, lin.z)
    else:
        v_world = (math.nan, math.nan, math.nan)
    return StateEstimate(stamp_to_s(msg.header.stamp), (pose.position.x, pose.position.y, pose.position.z),
                         v_world, q, (ang.x, ang.y, ang.z), stamp_to_ns(msg.header.stamp))


def rotate_by_unit_quaternion(w: float, x: float, y: float, z: float, vx: float, vy: float,
                              vz: float) -> tuple[float, float, float]:
    """R(q) v for a unit quaternion q = (w, x, y, z), in scalars (rotations.quat_to_rot(q) @ v without arrays):
    t = 2 (q_xyz x v), R(q) v = v + w t + q_xyz x t."""
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx))


def odometry_frame_error(msg: Odometry, frame_world: str = FRAME_WORLD, frame_body: str = FRAME_BODY) -> str | None:
    """Why the message's frames are not (frame_world, frame_body), or None when they are."""
    if msg.header.frame_id == frame_world and msg.child_frame_id == frame_body:
        return None
    return (f"frames '{msg.header.frame_id}'/'{msg.child_frame_id}', expected "
            f"'{frame_world}'/'{frame_body}'")


def _covariance(values: Sequence[float], what: str) -> list[float]:
    flat = np.asarray(values, dtype=float).ravel()
    if flat.size != 36:
        raise ValueError(f"{what} needs 36 values (row-major 6x6), got {flat.size}")
    return flat.tolist()
