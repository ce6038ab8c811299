"""sim_node's airframe markers (sim_markers.AirframeMarkers): geometry, colours, the impulse arrow; no DDS."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from visualization_msgs.msg import Marker

from btc_common.rotations import quat_from_axis_angle, quat_to_rot
from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim.sim_markers import AirframeMarkers

VP = load_vehicle_params()


def xyz(point) -> list[float]:
    return [point.x, point.y, point.z]


def test_markers_follow_the_pose_and_the_impulse_arrow_ends_at_the_application_point():
    markers = AirframeMarkers(VP, "map")
    p = np.array([1.0, -2.0, 3.0])
    q = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), math.pi / 2)  # rolled 90 deg: body z along -y
    R = quat_to_rot(q)
    omega = np.array([1.0, -1.0, 0.0, 0.5]) * VP.omega_max_rad_s
    asked = []

    def point():
        asked.append(True)
        return (0.1, 0.0, 0.0)

    arr = markers.update(Time(sec=4), p, q, R, omega, np.zeros(3), point)
    assert len(arr.markers) == 7 and not asked  # no force acts: the point is not asked for
    arms, zb, imp = arr.markers[0], arr.markers[5], arr.markers[6]
    for i, r_body in enumerate(VP.rotor_positions_body_m):
        np.testing.assert_allclose(xyz(arms.points[2 * i]), p)
        np.testing.assert_allclose(xyz(arms.points[2 * i + 1]), p + R @ r_body, atol=1e-12)
        np.testing.assert_allclose(xyz(arr.markers[1 + i].pose.position), p + R @ r_body, atol=1e-12)
    colours = [(m.color.r, m.color.g, m.color.b) for m in arr.markers[1:5]]
    assert colours == [(1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 1.0, 1.0), (1.0, 0.5, 0.5)]
    np.testing.assert_allclose(xyz(zb.points[1]), p + [0.0, -0.3, 0.0], atol=1e-12)
    assert imp.action == Marker.DELETE and imp.header.stamp.sec == 4
    assert all(m.header.frame_id == "map" and m.ns == "btc_airframe" for m in arr.markers)

    arr2 = markers.update(Time(sec=5), p, q, R, omega, np.array([0.0, 0.0, 20.0]), point)
    assert arr2 is arr and asked  # filled in place
    imp = arr.markers[6]
    assert imp.action == Marker.ADD and imp.type == Marker.ARROW
    at = p + R @ np.array([0.1, 0.0, 0.0])
    np.testing.assert_allclose(xyz(imp.points[1]), at, atol=1e-12)
    np.testing.assert_allclose(xyz(imp.points[0]), at - [0.0, 0.0, 0.2], atol=1e-12)  # 1 cm per N, along F
    big = markers.update(Time(sec=6), p, q, R, omega, np.array([500.0, 0.0, 0.0]), point).markers[6]
    assert math.dist(xyz(big.points[0]), xyz(big.points[1])) == pytest.approx(0.8)  # capped

