"""Quaternion and rotation helpers (core: numpy only, no rclpy).

Conventions (docs/design.md, "Frames and conventions"): quaternions are scalar-first ``[w, x, y, z]``, Hamilton product,
and a quaternion ``q`` maps body (base_link, FLU) vectors to world (map, ENU, z up):
``v_world = R(q) v_body``. Every function accepts a single quaternion of shape (4,) or a stack of
shape (..., 4) and broadcasts over the leading axes.
"""

from __future__ import annotations

import math

import numpy as np

_EPS_NORM = 1e-12
E3 = np.array([0.0, 0.0, 1.0])  # world z (up) and body z (thrust axis); never written to
E3.setflags(write=False)


def wrap_to_pi(angle: float) -> float:
    """Angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def quat_multiply(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product ``q1 (x) q2`` (apply q2 first, then q1)."""
    q1 = np.asarray(q1, dtype=float)
    q2 = np.asarray(q2, dtype=float)
    w1, x1, y1, z1 = q1[..., 0], q1[..., 1], q1[..., 2], q1[..., 3]
    w2, x2, y2, z2 = q2[..., 0], q2[..., 1], q2[..., 2], q2[..., 3]
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse rotation of a unit quaternion."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with the same rotation; raises on a zero or non-finite quaternion."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(n)) or np.any(n < _EPS_NORM):
        raise ValueError(f"cannot normalise quaternion {q!r}")
    return q / n


def quat_from_axis_angle(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation by ``angle_rad`` about ``axis`` (any non-zero length; right-hand rule)."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    half = 0.5 * angle_rad
    return np.concatenate([[np.cos(half)], np.sin(half) * axis])


def quat_from_yaw(yaw_rad: float) -> np.ndarray:
    """Pure rotation about world z."""
    return np.array([np.cos(0.5 * yaw_rad), 0.0, 0.0, np.sin(0.5 * yaw_rad)])


def quat_to_rot(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix R (body -> world) of a unit quaternion; shape (..., 3, 3)."""
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape == (4,):  # one quaternion: the same float operations on Python floats (no 0-d arrays)
        w, x, y, z = q.tolist()
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def rot_to_quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix, Shepperd's method (stable for any angle)."""
    rot = np.asarray(rot, dtype=float)
    if rot.ndim > 2:
        return np.stack([rot_to_quat(r) for r in rot.reshape(-1, 3, 3)]).reshape(rot.shape[:-2] + (4,))
    tr = np.trace(rot)
    diag = np.diag(rot)
    # Pick the largest of 4w^2, 4x^2, 4y^2, 4z^2 to divide by: no catastrophic cancellation.
    k = int(np.argmax([tr, diag[0], diag[1], diag[2]]))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [0.25 * s, (rot[2, 1] - rot[1, 2]) / s, (rot[0, 2] - rot[2, 0]) / s, (rot[1, 0] - rot[0, 1]) / s]
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + rot[0, 0] - rot[1, 1] - rot[2, 2])
        q = [(rot[2, 1] - rot[1, 2]) / s, 0.25 * s, (rot[0, 1] + rot[1, 0]) / s, (rot[0, 2] + rot[2, 0]) / s]
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 + rot[1, 1] - rot[0, 0] - rot[2, 2])
        q = [(rot[0, 2] - rot[2, 0]) / s, (rot[0, 1] + rot[1, 0]) / s, 0.25 * s, (rot[1, 2] + rot[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + rot[2, 2] - rot[0, 0] - rot[1, 1])
        q = [(rot[1, 0] - rot[0, 1]) / s, (rot[0, 2] + rot[2, 0]) / s, (rot[1, 2] + rot[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q = q / np.linalg.norm(q)
    return -q if q[0] < 0 else q




def quat_rotate_inverse(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(q)^T v``: a world vector expressed in the body frame."""
    return np.einsum("...ji,...j->...i", quat_to_rot(q_wxyz), np.asarray(v, dtype=float))


def quat_derivative(q_wxyz: np.ndarray, w_body_rad_s: np.ndarray) -> np.ndarray:
    """Attitude kinematics dq/dt = 1/2 q (x) [0, w_body] (body rates, body->world quaternion)."""
    w = np.asarray(w_body_rad_s, dtype=float)
    omega_quat = np.concatenate([np.zeros(w.shape[:-1] + (1,)), w], axis=-1)
    return 0.5 * quat_multiply(q_wxyz, omega_quat)


def tilt_angle_rad(q_wxyz: np.ndarray) -> np.ndarray | float:
    """Angle between body z and world z, in [0, pi].

    Uses 2 atan2(|(x, y)|, |(w, z)|) rather than arccos(R_zz): exact near 0 and pi where arccos loses
    half the digits.
    """
    q = np.asarray(q_wxyz, dtype=float)
    s = np.hypot(q[..., 1], q[..., 2])
    c = np.hypot(q[..., 0], q[..., 3])
    out = 2.0 * np.arctan2(s, c)
    return float(out) if out.ndim == 0 else out


def tilt_angle_scalar(qw: float, qx: float, qy: float, qz: float) -> float:
    """:func:`tilt_angle_rad` of one quaternion in Python floats (the plant's per-substep fast path)."""
    return 2.0 * math.atan2(math.hypot(qx, qy), math.hypot(qw, qz))


def cos_tilt(q_wxyz) -> float:
    """z_b . e3 = R_zz = 1 - 2 (qx^2 + qy^2): cosine of the tilt (negative when inverted)."""
    qx, qy = float(q_wxyz[1]), float(q_wxyz[2])
    return 1.0 - 2.0 * (qx * qx + qy * qy)


def euler_zyx_from_quat(q_wxyz: np.ndarray) -> tuple:
    """(roll, pitch, yaw) of the intrinsic z-y'-x'' sequence, R = Rz(yaw) Ry(pitch) Rx(roll).

    For display and learned features only: singular at pitch = +-90 deg (never use in the integrator).
    """
    q = np.asarray(q_wxyz, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    if roll.ndim == 0:
        return float(roll), float(pitch), float(yaw)
    return roll, pitch, yaw


def quat_from_euler_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Inverse of :func:`euler_zyx_from_quat`: q = qz(yaw) (x) qy(pitch) (x) qx(roll)."""
    qx = quat_from_axis_angle([1.0, 0.0, 0.0], roll_rad)
    qy = quat_from_axis_angle([0.0, 1.0, 0.0], pitch_rad)
    qz = quat_from_axis_angle([0.0, 0.0, 1.0], yaw_rad)
    return quat_multiply(qz, quat_multiply(qy, qx))


def quat_log_rotation_vector(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, angle in [0, pi]) of a unit quaternion; the short way round."""
    q = np.asarray(q_wxyz, dtype=float)
    if q[0] < 0:  # q and -q are the same rotation: take the one with angle <= pi
        q = -q
    v = q[1:]
    s = np.linalg.norm(v)
    if s < 1e-9:  # small angle: 2 asin(s)/s -> 2, error O(s^2)
        return 2.0 * v / q[0]
    return 2.0 * np.arctan2(s, q[0]) * v / s


def quat_angle_between_rad(q1: np.ndarray, q2: np.ndarray) -> float:
    """Angle of the rotation taking q1 to q2 (sign of either quaternion ignored), in [0, pi]."""
    d = abs(float(np.dot(np_unit(q1), np_unit(q2))))
    return 2.0 * float(np.arccos(min(1.0, d)))


def quat_sign_continuous(q_wxyz: np.ndarray, q_prev_wxyz: np.ndarray) -> np.ndarray:
    """``q`` or ``-q``, whichever is closer to ``q_prev`` (no sign jumps in a quaternion stream)."""
    q = np.asarray(q_wxyz, dtype=float)
    return -q if float(np.dot(q, q_prev_wxyz)) < 0 else q


def cross3(a, b) -> np.ndarray:
    """a x b of two 3-vectors on Python floats: np.cross's own float operations (the same bits), without its
    ~15 us of axis handling per call, which dominated the SE(3) law's tick."""
    a0, a1, a2 = (float(x) for x in a)
    b0, b1, b2 = (float(x) for x in b)
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix: ``skew(a) @ b == np.cross(a, b)``."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def np_unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)
