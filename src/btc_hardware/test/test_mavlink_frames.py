"""MAVLink bridge core, frames: NED/FRD <-> ENU/FLU vectors and attitudes, scaled IMU, world velocity in body."""

from __future__ import annotations

import math

import numpy as np
import pytest

from btc_common.rotations import quat_from_euler_zyx, quat_to_rot
from btc_hardware.mavlink_frames import (
    quaternion_enu_flu_to_ned_frd,
    quaternion_ned_frd_to_enu_flu,
    scaled_imu_to_si,
    vector_frd_to_flu,
    vector_ned_to_enu,
    world_velocity_to_body,
)

# --- frames -------------------------------------------------------------------------------------------------

T_ENU_NED = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], dtype=float)
T_FRD_FLU = np.diag([1.0, -1.0, -1.0])


def rot_zyx(roll, pitch, yaw):
    """Aerospace R = Rz(yaw) Ry(pitch) Rx(roll), written out as matrices (independent of the quaternion code)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def quat_ned(roll, pitch, yaw):
    """MAVLink ATTITUDE_QUATERNION (w, x, y, z) for roll/pitch/yaw in NED/FRD (ZYX)."""
    return quat_from_euler_zyx(roll, pitch, yaw)


def test_vector_conversions():
    np.testing.assert_array_equal(vector_ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])  # north 1, east 2, down 3
    np.testing.assert_array_equal(vector_frd_to_flu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    # At rest and level an accelerometer reads specific force -g along z_FRD, i.e. +g up in FLU (REP-145).
    np.testing.assert_allclose(vector_frd_to_flu([0.0, 0.0, -9.81]), [0.0, 0.0, 9.81])
    # A nose-up pitch rate is +q in FRD and negative about +y (left) in FLU; a right yaw rate is -z in FLU.
    np.testing.assert_allclose(vector_frd_to_flu([0.1, 0.2, 0.3]), [0.1, -0.2, -0.3])
    acc, gyro = scaled_imu_to_si([1000, -500, 0], [1000, 0, -250])
    np.testing.assert_allclose(acc, [9.80665, -4.903325, 0.0])
    np.testing.assert_allclose(gyro, [1.0, 0.0, -0.25])


def test_level_attitudes():
    # Nose north, level (identity in NED): in ENU the nose points +y, the left side -x (west), z up.
    r = quat_to_rot(quaternion_ned_frd_to_enu_flu([1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(r, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    # Nose east in NED (yaw +90 deg, clockwise from north) is the ENU identity.
    q = quaternion_ned_frd_to_enu_flu(quat_ned(0.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(q, [1.0, 0.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("rpy_deg", [(20.0, 10.0, 90.0), (-35.0, 60.0, -150.0), (170.0, -5.0, 30.0)])
def test_attitude_conversion_matches_the_frame_change_matrices(rpy_deg):
    roll, pitch, yaw = np.deg2rad(rpy_deg)
    q_enu = quaternion_ned_frd_to_enu_flu(quat_ned(roll, pitch, yaw))
    expected = T_ENU_NED @ rot_zyx(roll, pitch, yaw) @ T_FRD_FLU
    np.testing.assert_allclose(quat_to_rot(q_enu), expected, atol=1e-12)
    # ENU/FLU Euler angles: roll unchanged, pitch negated, yaw = 90 deg - yaw_NED.
    q_expected = quat_from_euler_zyx(roll, -pitch, math.pi / 2 - yaw)
    assert abs(abs(np.dot(q_enu, q_expected)) - 1.0) < 1e-12
    # Round trip back to NED/FRD (same rotation, sign may flip).
    q_back = quaternion_enu_flu_to_ned_frd(q_enu)
    assert abs(abs(np.dot(q_back, quat_ned(roll, pitch, yaw))) - 1.0) < 1e-12


def test_attitude_signs_are_physical():
    # Nose up 10 deg (NED pitch +10): the body forward axis points up in ENU.
    r = quat_to_rot(quaternion_ned_frd_to_enu_flu(quat_ned(0.0, np.deg2rad(10), 0.0)))
    assert r[2, 0] == pytest.approx(np.sin(np.deg2rad(10)))
    # Right wing down 20 deg (NED roll +20): the body left axis points up.
    r = quat_to_rot(quaternion_ned_frd_to_enu_flu(quat_ned(np.deg2rad(20), 0.0, 0.0)))
    assert r[2, 1] == pytest.approx(np.sin(np.deg2rad(20)))


def test_world_velocity_to_body():
    # Nose north (ENU yaw 90 deg): flying north is flying forward; flying east is flying to the right (-y).
    q = quaternion_ned_frd_to_enu_flu([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(world_velocity_to_body(q, vector_ned_to_enu([2.0, 0.0, 0.0])), [2.0, 0.0, 0.0],
                               atol=1e-12)
    np.testing.assert_allclose(world_velocity_to_body(q, vector_ned_to_enu([0.0, 1.0, 0.0])), [0.0, -1.0, 0.0],
                               atol=1e-12)
