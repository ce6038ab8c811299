"""The px4_bridge's cores without ROS: frames and variances, stamps, motor mapping and the thrust curve, safety."""

from __future__ import annotations

import math

import numpy as np
import pytest

from btc_common.rotations import quat_from_euler_zyx, quat_to_rot
from btc_common.vehicle import load_vehicle_params
from btc_hardware.bridge_safety import SafetyConfig
from btc_hardware.mavlink_commands import convert_command
from btc_hardware.px4_frames import (
    POSE_FRAME_NED,
    VELOCITY_FRAME_BODY_FRD,
    VELOCITY_FRAME_NED,
    odometry_ned_frd_to_enu_flu,
    odometry_rejection_reason,
    px4_timestamp_us,
    ros_stamp_ns_from_arrival,
    ros_stamp_ns_synced,
)
from btc_hardware.px4_motors import (
    actuator_controls,
    btc_commands_from_controls,
    px4_airframe_parameters,
    reversible_flags,
)
from btc_hardware.px4_safety import Px4BridgeSafety, arming_sequence, px4_status_lost_control

VEHICLE = load_vehicle_params()
T_ENU_NED = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], dtype=float)
T_FRD_FLU = np.diag([1.0, -1.0, -1.0])
ROLL, PITCH, YAW = np.deg2rad([20.0, 10.0, 90.0])  # NED: right wing down, nose up, heading east


def known_sample(velocity_frame=VELOCITY_FRAME_NED):
    q_ned_frd = quat_from_euler_zyx(ROLL, PITCH, YAW)
    return dict(pose_frame=POSE_FRAME_NED, velocity_frame=velocity_frame, position=[1.0, 2.0, -3.0], q=q_ned_frd,
                velocity=[0.5, -1.0, -0.2], angular_velocity=[0.1, 0.2, 0.3], position_variance=[0.01, 0.04, 0.09],
                orientation_variance=[1e-4, 1e-4, 4e-4], velocity_variance=[0.001, 0.002, 0.003])


def test_known_attitude_position_velocity_and_rates_in_enu_flu():
    o = odometry_ned_frd_to_enu_flu(**known_sample())
    r = quat_to_rot(o.q_map_base)
    r_expected = T_ENU_NED @ quat_to_rot(quat_from_euler_zyx(ROLL, PITCH, YAW)) @ T_FRD_FLU
    np.testing.assert_allclose(r, r_expected, atol=1e-12)
    assert r[0, 0] > 0.9 and r[2, 0] > 0.1 and r[2, 1] > 0.3  # nose east and up, left side up (right wing down)
    np.testing.assert_allclose(o.p_map_m, [2.0, 1.0, 3.0])  # 1 m north, 2 m east, 3 m up
    v_world_enu = np.array([-1.0, 0.5, 0.2])  # 0.5 m/s north, 1 m/s west, climbing 0.2 m/s
    np.testing.assert_allclose(o.v_base_m_s, r_expected.T @ v_world_enu, atol=1e-12)
    np.testing.assert_allclose(o.w_base_rad_s, [0.1, -0.2, -0.3])


def test_body_frame_velocity_is_only_flipped_to_flu():
    o = odometry_ned_frd_to_enu_flu(**known_sample(VELOCITY_FRAME_BODY_FRD))
    np.testing.assert_allclose(o.v_base_m_s, [0.5, 1.0, 0.2])


def test_variances_follow_the_axes():
    o = odometry_ned_frd_to_enu_flu(**known_sample())
    np.testing.assert_allclose(np.diag(o.pose_covariance)[:3], [0.04, 0.01, 0.09])  # east, north, up
    r = quat_to_rot(o.q_map_base)
    np.testing.assert_allclose(o.pose_covariance[3:, 3:], r @ np.diag([1e-4, 1e-4, 4e-4]) @ r.T, atol=1e-15)
    np.testing.assert_allclose(np.trace(o.twist_covariance[:3, :3]), 0.006)  # a rotation keeps the trace
    assert np.all(o.twist_covariance[3:, 3:] == 0.0)  # PX4 gives no rate variance: unknown


def test_invalid_samples_are_named():
    s = known_sample()
    assert odometry_rejection_reason(s["pose_frame"], s["velocity_frame"], s["position"], s["q"], s["velocity"],
                                     s["angular_velocity"]) is None
    assert "pose_frame" in odometry_rejection_reason(0, 1, s["position"], s["q"], s["velocity"], [0, 0, 0])
    assert "non-finite" in odometry_rejection_reason(1, 1, [math.nan, 0, 0], s["q"], s["velocity"], [0, 0, 0])


def test_stamps():
    assert ros_stamp_ns_synced(5_010_000) == 5_010_000_000
    # arrival 12.000 s on the node clock, the sample 3 ms old when PX4 published it
    assert ros_stamp_ns_from_arrival(12_000_000_000, 1_000_003_000, 1_000_000_000) == 11_997_000_000
    assert px4_timestamp_us(5_010_000_999) == 5_010_000


def test_hover_and_inverted_thrust_through_the_one_inverse_curve():
    mg4 = VEHICLE.mass_kg * VEHICLE.gravity_m_s2 / 4
    u_hover = convert_command("thrust", [mg4] * 4, VEHICLE)
    np.testing.assert_allclose(u_hover * VEHICLE.omega_max_rad_s, 549.6, atol=0.05)
    u_inv = convert_command("thrust", [-mg4] * 4, VEHICLE)
    omega_inv = math.sqrt(mg4 / (VEHICLE.eta_rev * VEHICLE.kf_n_s2_rad2))
    assert omega_inv == pytest.approx(596.15, abs=0.05)  # README: -596.2 rad/s inverted hover
    np.testing.assert_allclose(u_inv * VEHICLE.omega_max_rad_s, -omega_inv, rtol=1e-12)


def test_motor_order_slots_flags_and_nan_elsewhere():
    order = (2, 0, 3, 1)
    control = actuator_controls([0.1, -0.2, 0.3, -0.4], order)
    assert control[2] == 0.1 and control[0] == -0.2 and control[3] == 0.3 and control[1] == -0.4
    assert np.all(np.isnan(control[4:])) and control.shape == (12,)
    np.testing.assert_allclose(btc_commands_from_controls(control, order), [0.1, -0.2, 0.3, -0.4])
    assert reversible_flags(order) == 0b1111 and reversible_flags((0, 1, 2, 5)) == 0b100111


def test_ca_rotor_parameters_follow_px4s_frd_and_spin_convention():
    p = px4_airframe_parameters(VEHICLE, (0, 1, 2, 3))
    d = VEHICLE.arm_length_m / math.sqrt(2)
    # rotor 1 front-left (45 deg, FLU y > 0): FRD y < 0; counter-clockwise (+1): KM > 0
    assert (p["CA_ROTOR0_PX"], p["CA_ROTOR0_PY"]) == (pytest.approx(d, abs=1e-4), pytest.approx(-d, abs=1e-4))
    assert p["CA_ROTOR0_KM"] == pytest.approx(VEHICLE.km_nm_s2_rad2 / VEHICLE.kf_n_s2_rad2, abs=1e-5)
    assert p["CA_ROTOR1_KM"] < 0 and p["CA_ROTOR3_PY"] > 0  # rotor 2 clockwise; rotor 4 front-right
    assert p["CA_R_REV"] == 15 and p["THR_MDL_FAC"] == 0.0 and p["CA_ROTOR_COUNT"] == 4


def test_arming_needs_fresh_odometry_then_the_bridge_checks():
    s = Px4BridgeSafety(SafetyConfig(0.1, 1.0, True, 0.05), odometry_timeout_s=0.1, clock_stall_timeout_s=0.5)
    s.on_vehicle_heartbeat(1.0)
    s.on_command(1.0, 1_000_000_000, [0.5] * 4, 1_000_000_000)
    ok, why = s.request_arm(1.0, math.inf)
    assert not ok and "no VehicleOdometry" in why
    ok, why = s.request_arm(1.0, 0.5)
    assert not ok and "500 ms old" in why
    assert s.request_arm(1.0, 0.01)[0] and s.forwarding
    assert s.tick(1.05) is None and "no valid motor command" in s.tick(1.11)  # the 100 ms contract, latched
    assert not s.forwarding and s.failsafe


def test_clock_watchdog_and_status_loss():
    s = Px4BridgeSafety(SafetyConfig(0.1, 1.0, True, 0.05), odometry_timeout_s=0.1, clock_stall_timeout_s=0.5)
    s.on_vehicle_heartbeat(0.0)
    s.on_command(0.0, 1, [0.5] * 4, 1)
    assert s.request_arm(0.0, 0.0)[0]
    assert s.check_clock(1, 0) is None and s.check_clock(1, 400_000_000) is None
    assert "not advanced" in s.check_clock(1, 600_000_000) and not s.forwarding
    assert px4_status_lost_control(1, 14) == "PX4 reports disarmed" and px4_status_lost_control(2, 14) is None
    assert [c.command for c in arming_sequence()] == [176, 400]
