"""btc_common.odometry: the one nav_msgs/Odometry <-> StateEstimate conversion (REP-103 / REP-105 frames)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time as TimeMsg

from btc_common.odometry import (
    estimate_to_odometry,
    ns_to_stamp,
    odometry_frame_error,
    odometry_to_estimate,
    rotate_by_unit_quaternion,
    s_to_stamp,
    stamp_to_ns,
    stamp_to_s,
)
from btc_common.rotations import quat_from_euler_zyx, quat_to_rot
from btc_common.types import StateEstimate


def estimate(stamp_s=12.345, p=(1.0, -2.0, 3.5), v=(0.4, -0.3, 1.2), rpy=(0.3, -0.6, 2.1), w=(0.5, -1.5, 2.5)):
    q = quat_from_euler_zyx(*rpy)
    return StateEstimate(stamp_s, tuple(p), tuple(v), tuple(float(x) for x in q), tuple(w))


def test_round_trip_is_exact_up_to_the_velocity_rotation():
    est = estimate()
    back = odometry_to_estimate(estimate_to_odometry(est))
    assert back.stamp_s == est.stamp_s
    assert back.p_world_m == est.p_world_m
    assert back.q_wxyz == est.q_wxyz
    assert back.w_body_rad_s == est.w_body_rad_s
    np.testing.assert_allclose(back.v_world_m_s, est.v_world_m_s, rtol=0, atol=1e-15)


def test_pose_in_map_twist_in_base_link():
    # Yawed +90 deg (body x along world +y, body y along world -x), flying along world +x at 2 m/s and
    # climbing at 0.5 m/s: in FLU the vehicle moves to its right (-y) and up (+z).
    q = quat_from_euler_zyx(0.0, 0.0, math.pi / 2)
    est = StateEstimate(1.0, (4.0, 5.0, 6.0), (2.0, 0.0, 0.5), tuple(q), (0.0, 0.0, 0.7))
    msg = estimate_to_odometry(est)
    assert (msg.header.frame_id, msg.child_frame_id) == ("map", "base_link")
    p = msg.pose.pose.position
    assert (p.x, p.y, p.z) == (4.0, 5.0, 6.0)  # the pose is the world pose, untouched
    lin = msg.twist.twist.linear
    np.testing.assert_allclose([lin.x, lin.y, lin.z], [0.0, -2.0, 0.5], atol=1e-15)
    ang = msg.twist.twist.angular
    assert (ang.x, ang.y, ang.z) == (0.0, 0.0, 0.7)  # body rates are body-frame already


def test_body_twist_is_the_world_velocity_seen_from_the_body():
    est = estimate(rpy=(2.5, 0.4, -1.0))  # upside down: roll 143 deg
    lin = estimate_to_odometry(est).twist.twist.linear
    v_body = np.array([lin.x, lin.y, lin.z])
    R = quat_to_rot(np.asarray(est.q_wxyz))
    np.testing.assert_allclose(R @ v_body, est.v_world_m_s, atol=1e-15)
    assert np.linalg.norm(v_body) == pytest.approx(np.linalg.norm(est.v_world_m_s), rel=1e-15)  # a rotation


def test_frames_and_covariances_are_the_callers():
    cov = np.diag(np.arange(1.0, 7.0))
    msg = estimate_to_odometry(estimate(), "world", "body", pose_covariance=cov, twist_covariance=2 * cov)
    assert (msg.header.frame_id, msg.child_frame_id) == ("world", "body")
    np.testing.assert_array_equal(np.asarray(msg.pose.covariance).reshape(6, 6), cov)
    np.testing.assert_array_equal(np.asarray(msg.twist.covariance).reshape(6, 6), 2 * cov)
    assert odometry_frame_error(msg, "world", "body") is None
    assert "expected 'map'/'base_link'" in odometry_frame_error(msg)
    with pytest.raises(ValueError, match="36 values"):
        estimate_to_odometry(estimate(), pose_covariance=[1.0] * 6)


def test_an_invalid_quaternion_gives_nan_velocity_not_a_silent_value():
    msg = estimate_to_odometry(estimate())
    msg.pose.pose.orientation.w = float("nan")
    assert np.all(np.isnan(odometry_to_estimate(msg).v_world_m_s))
    o = msg.pose.pose.orientation
    o.w = o.x = o.y = o.z = 0.0
    assert np.all(np.isnan(odometry_to_estimate(msg).v_world_m_s))
    # A non-unit but finite quaternion is normalised for the velocity and passed on as received.
    msg = estimate_to_odometry(estimate())
    o = msg.pose.pose.orientation
    o.w, o.x, o.y, o.z = 2 * o.w, 2 * o.x, 2 * o.y, 2 * o.z
    back = odometry_to_estimate(msg)
    np.testing.assert_allclose(back.v_world_m_s, estimate().v_world_m_s, atol=1e-15)
    assert np.linalg.norm(back.q_wxyz) == pytest.approx(2.0)


def test_stamps():
    assert (s_to_stamp(5.0).sec, s_to_stamp(5.0).nanosec) == (5, 0)
    st = s_to_stamp(12.345)
    assert (st.sec, st.nanosec) == (12, 345_000_000)
    assert stamp_to_s(st) == pytest.approx(12.345, abs=1e-12)
    neg = s_to_stamp(-0.25)  # ROS time: sec floors, nanosec stays in [0, 1e9)
    assert (neg.sec, neg.nanosec) == (-1, 750_000_000)
    # Integer ns are exact at wall-clock epochs, where float seconds are not.
    wall = TimeMsg(sec=1_754_000_000, nanosec=123_456_789)
    assert stamp_to_ns(wall) == 1_754_000_000_123_456_789
    back = ns_to_stamp(stamp_to_ns(wall))
    assert (back.sec, back.nanosec) == (wall.sec, wall.nanosec)
    # Sim times survive seconds -> stamp -> seconds -> stamp to the ns (the lockstep pairs by stamp).
    for k in range(0, 100_000, 997):
        t = k * 0.01
        assert stamp_to_ns(s_to_stamp(stamp_to_s(s_to_stamp(t)))) == stamp_to_ns(s_to_stamp(t)) == round(t * 1e9)


def test_scalar_rotation_is_the_rotation_matrix_and_its_transpose():
    """rotate_by_unit_quaternion(q, v) = R(q) v, and with the conjugate R(q)^T v, for random unit quaternions."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        v = rng.standard_normal(3) * 5.0
        R = quat_to_rot(q)
        np.testing.assert_allclose(rotate_by_unit_quaternion(*q, *v), R @ v, rtol=0, atol=1e-13)
        np.testing.assert_allclose(rotate_by_unit_quaternion(q[0], *(-q[1:]), *v), R.T @ v, rtol=0, atol=1e-13)


def test_a_rosbags_message_reads_like_an_rclpy_one():
    """The raw subscriptions' decoded objects (btc_common.wire) convert to the same estimate as rclpy's message."""
    from rclpy.serialization import serialize_message

    from btc_common.wire import ODOMETRY, decode

    msg = estimate_to_odometry(estimate())
    decoded = decode(serialize_message(msg), ODOMETRY)
    assert odometry_to_estimate(decoded) == odometry_to_estimate(msg)
    assert odometry_frame_error(decoded) is None
