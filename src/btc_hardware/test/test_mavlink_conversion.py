"""MAVLink bridge core: inverse thrust curve, DShot 3D, validation, NED/FRD <-> ENU/FLU, safety state machine."""

from __future__ import annotations

import dataclasses
import math
import os
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from btc_common.params_io import (
    ParameterError,
    dataclass_from_dict,
    node_section,
    package_config_path,
    read_params_file,
)
from btc_common.rotations import quat_from_euler_zyx, quat_to_rot
from btc_common.rotor_curve import rotor_thrust_n
from btc_common.vehicle import load_vehicle_params
from btc_hardware.bridge_safety import BridgeSafety, SafetyConfig
from btc_hardware.dshot import DSHOT_3D_LOWER, DSHOT_3D_UPPER, dshot3d_from_normalized
from btc_hardware.mavlink_commands import (
    command_rejection_reason,
    convert_command,
    disarmed_output,
    normalized_from_rotor_speed,
    normalized_from_thrust,
)
from btc_hardware.mavlink_frames import (
    quaternion_enu_flu_to_ned_frd,
    quaternion_ned_frd_to_enu_flu,
    scaled_imu_to_si,
    vector_frd_to_flu,
    vector_ned_to_enu,
    world_velocity_to_body,
)
from btc_hardware.mavlink_signing import (
    NEW_STREAM_WINDOW,
    SignatureCheck,
    SigningState,
    UdpPeer,
    load_signing_key,
    load_signing_state,
    save_signing_state,
    timestamp_from_unix,
)
from btc_hardware.params import MavlinkBridgeParams

VEHICLE = load_vehicle_params()


# --- inverse thrust curve ---------------------------------------------------------------------------


def plant_thrust_n(u, vehicle=VEHICLE):
    """The plant's thrust model at rotor speed u omega_max: F = kf(sign) Omega |Omega|."""
    return rotor_thrust_n(np.asarray(u) * vehicle.omega_max_rad_s, vehicle.kf_n_s2_rad2, vehicle.kf_rev)


@pytest.mark.parametrize("eta_rev", [VEHICLE.eta_rev, 0.5])
def test_inverse_thrust_curve_round_trips_with_the_plant_for_both_signs(eta_rev):
    vehicle = dataclasses.replace(VEHICLE, eta_rev=eta_rev)
    u = np.linspace(-1.0, 1.0, 401)
    np.testing.assert_allclose(normalized_from_thrust(plant_thrust_n(u, vehicle), vehicle), u, rtol=0, atol=1e-12)
    f = np.linspace(vehicle.min_thrust_per_rotor_n, vehicle.max_thrust_per_rotor_n, 301)
    np.testing.assert_allclose(plant_thrust_n(normalized_from_thrust(f, vehicle), vehicle), f, rtol=1e-12, atol=1e-12)


def test_inverse_thrust_curve_hand_numbers():
    # Hover thrust per rotor m g / 4 = 3.4335 N needs 549.62 rad/s forward: u = 0.54962.
    f_hover = VEHICLE.mass_kg * VEHICLE.gravity_m_s2 / 4
    assert normalized_from_thrust(f_hover, VEHICLE) == pytest.approx(0.54962, abs=1e-5)
    # The same thrust reversed needs sqrt(1 / eta_rev) more speed: 549.62 / sqrt(0.85) = 596.15 rad/s.
    assert normalized_from_thrust(-f_hover, VEHICLE) == pytest.approx(-0.59615, abs=1e-5)
    # Full forward / full reverse thrust are exactly +-1; zero thrust is zero.
    assert normalized_from_thrust(VEHICLE.max_thrust_per_rotor_n, VEHICLE) == pytest.approx(1.0, abs=1e-15)
    assert normalized_from_thrust(VEHICLE.min_thrust_per_rotor_n, VEHICLE) == pytest.approx(-1.0, abs=1e-15)
    assert normalized_from_thrust(0.0, VEHICLE) == 0.0
    # A thrust beyond the rotor's limit is not clipped here: validation must see and reject it.
    assert command_rejection_reason([normalized_from_thrust(1.01 * VEHICLE.max_thrust_per_rotor_n, VEHICLE),
                                     0, 0, 0]) is not None


def test_rotor_speed_and_command_sources():
    np.testing.assert_allclose(normalized_from_rotor_speed([1000.0, -1000.0, 500.0, 0.0], 1000.0), [1, -1, 0.5, 0])
    w = np.array([549.62, -596.15, 1000.0, -1000.0])
    np.testing.assert_allclose(convert_command("rotor_speed", w, VEHICLE), w / VEHICLE.omega_max_rad_s)
    f = plant_thrust_n([0.3, -0.7, 1.0, -1.0])
    np.testing.assert_allclose(convert_command("thrust", f, VEHICLE), [0.3, -0.7, 1.0, -1.0], atol=1e-12)
    u = [0.1, -0.2, 0.3, -0.4]
    np.testing.assert_array_equal(convert_command("normalized", u, VEHICLE), u)


# --- validation -----------------------------------------------------------------------------------------


def test_command_validation():
    assert command_rejection_reason([1.0, -1.0, 0.0, 0.5]) is None
    assert "NaN" in command_rejection_reason([0.1, math.nan, 0.0, 0.0])
    assert "inf" in command_rejection_reason([0.1, 0.0, math.inf, 0.0])
    assert "inf" in command_rejection_reason([0.1, 0.0, -math.inf, 0.0])
    assert "range" in command_rejection_reason([0.1, 0.0, 0.0, 1.0000001])
    assert "range" in command_rejection_reason([-1.5, 0.0, 0.0, 0.0])
    assert "4 values" in command_rejection_reason([0.1, 0.2, 0.3])


# --- DShot 3D -----------------------------------------------------------------------------------------------


def test_dshot3d_edges():
    u = [1.0, -1.0, 1e-9, -1e-9, 0.0, math.nan, 0.5, -0.25]
    # +1 -> fastest of 1049..2047; -1 -> fastest of 48..1047; just off zero -> slowest; 0 and NaN -> stop.
    # 0.5 -> 1049 + 0.5 * 998 = 1548; -0.25 -> 48 + 0.25 * 999 = 297.75 -> 298.
    np.testing.assert_array_equal(dshot3d_from_normalized(u), [2047, 1047, 1049, 48, 0, 0, 1548, 298])
    # The other wiring swaps the halves.
    np.testing.assert_array_equal(dshot3d_from_normalized([1.0, -1.0, 1e-9, -1e-9], forward_upper=False),
                                  [1047, 2047, 48, 1049])


def test_dshot3d_dead_band():
    db = 0.05
    out = dshot3d_from_normalized([0.05, -0.05, 0.0499, 0.0501, -0.0501], dead_band=db)
    # |u| <= dead band -> stop; just outside keeps the linear map: 1049 + round(0.0501 * 998) = 1099.
    np.testing.assert_array_equal(out, [0, 0, 0, 1099, 48 + round(0.0501 * 999)])
    # Every value is stop or a throttle of one range: never an ESC command (1..47), never 1048.
    u = np.linspace(-1, 1, 20001)
    v = dshot3d_from_normalized(u, dead_band=db)
    lo, hi = DSHOT_3D_LOWER, DSHOT_3D_UPPER
    legal = (v == 0) | ((v >= lo[0]) & (v <= lo[1])) | ((v >= hi[0]) & (v <= hi[1]))
    assert np.all(legal)
    assert np.all(v[np.abs(u) <= db] == 0)
    # Speed grows with |u| in each direction.
    assert np.all(np.diff(v[u > db]) >= 0) and np.all(np.diff(v[u < -db]) <= 0)


def test_dshot3d_rejects_invalid():
    for bad in ([1.01], [-1.5], [math.inf], [-math.inf]):
        with pytest.raises(ValueError):
            dshot3d_from_normalized(bad)
    with pytest.raises(ValueError):
        dshot3d_from_normalized([0.5], dead_band=1.0)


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


# --- output values -------------------------------------------------------------------------------------------


def test_disarmed_values():
    assert np.all(np.isnan(disarmed_output("set_actuator_control_target")))  # PX4 ActuatorMotors: NaN = off
    np.testing.assert_array_equal(disarmed_output("do_set_actuator"), [0, 0, 0, 0])  # NaN would mean "ignore"
    with pytest.raises(ValueError):
        disarmed_output("pwm")


# --- safety state machine --------------------------------------------------------------------------------------

CFG = SafetyConfig(command_timeout_s=0.1, link_timeout_s=2.5, failsafe_latch=True, disarmed_output_period_s=0.05)
U = [0.1, -0.2, 0.3, -0.4]
CLOCK_S = 1000.0  # the node clock at arrival: ahead of every stamp below


def command(s: BridgeSafety, now_s: float, stamp_s: float, u, clock_s: float = CLOCK_S):
    return s.on_command(now_s, round(stamp_s * 1e9), u, round(clock_s * 1e9))


def armed_bridge(cfg=CFG) -> BridgeSafety:
    s = BridgeSafety(cfg)
    s.on_vehicle_heartbeat(0.0)
    command(s, 0.0, 1.0, U)
    assert s.request_arm(0.0)[0]
    return s


def test_arming_preconditions():
    s = BridgeSafety(CFG)
    ok, msg = s.request_arm(0.0)
    assert not ok and "heartbeat" in msg
    assert s.on_vehicle_heartbeat(0.0) == "vehicle heartbeat received: link up"
    ok, msg = s.request_arm(0.01)
    assert not ok and "no motor command" in msg
    assert not command(s, 0.02, 1.0, [0.1, math.nan, 0.0, 0.0]).accepted
    ok, msg = s.request_arm(0.03)
    assert not ok and "invalid" in msg
    result = command(s, 0.04, 1.01, U)
    assert result.accepted and not result.forward  # valid, but disarmed: not forwarded
    ok, msg = s.request_arm(0.2)
    assert not ok and "stale" in msg
    command(s, 0.2, 1.02, U)
    assert s.request_arm(0.21) == (True, "armed by service")
    assert s.forwarding and command(s, 0.22, 1.03, U).forward
    assert s.request_arm(0.23) == (True, "already armed")
    # A heartbeat older than the link timeout is no live link.
    s2 = BridgeSafety(CFG)
    s2.on_vehicle_heartbeat(0.0)
    command(s2, 3.0, 1.0, U)
    ok, msg = s2.request_arm(3.0)
    assert not ok and "3.00 s ago" in msg


def test_invalid_and_older_commands_are_rejected_and_counted():
    s = armed_bridge()
    for bad in ([math.nan] * 4, [math.inf, 0, 0, 0], [1.5, 0, 0, 0]):
        r = command(s, 0.01, 2.0, bad)
        assert not r.accepted and not r.forward
    r = command(s, 0.02, 0.5, U)  # older stamp than the last valid (1.0)
    assert not r.accepted and "out of order" in r.reason
    r = command(s, 0.03, 1.0, U)  # the same stamp again: ignored, neither forwarded nor counted
    assert not r.accepted and not r.forward and r.reason == ""
    assert command(s, 0.04, 1.01, U).forward
    assert s.commands_rejected == 4


def test_a_future_stamped_command_is_rejected_and_locks_nothing_out():
    """Issue 12, case 1 at the bridge: stamped ahead of the node clock (beyond the stamp policy's tolerance)."""
    s = armed_bridge()
    r = command(s, 0.01, CLOCK_S + 10.0, U)
    assert not r.accepted and not r.forward and "ahead of the node clock" in r.reason
    assert s.commands_rejected == 1
    assert command(s, 0.02, 1.01, U).forward  # the next valid command: not "older than" the future stamp
    r = command(s, 0.03, CLOCK_S + 0.01, U, clock_s=CLOCK_S)  # within the tolerance (50 ms): accepted
    assert r.accepted and r.forward
    # The failsafe timer runs on arrival (monotonic) time: a future stamp never extends it.
    s = armed_bridge()
    command(s, 1.0, 2.0, U)
    command(s, 1.05, CLOCK_S + 1e6, U)
    assert s.tick(1.101) is not None and s.failsafe


def test_stale_command_failsafe_latches():
    s = armed_bridge(dataclasses.replace(CFG, command_timeout_s=0.125))  # binary-exact times
    command(s, 1.0, 2.0, U)
    assert s.tick(1.125) is None and s.forwarding  # exactly the timeout: not yet "> timeout"
    reason = s.tick(1.1255)
    assert reason.startswith("failsafe: no valid motor command for 125.5 ms")
    assert s.failsafe and not s.armed and not s.forwarding
    assert s.disarmed_output_due(1.1255)  # the disarmed value goes out at once
    # Invalid commands never refresh the timer, valid ones do not resume a latched failsafe.
    r = command(s, 1.2, 3.0, U)
    assert r.accepted and not r.forward and s.failsafe
    assert s.request_arm(1.2) == (True, "armed by service")
    assert s.forwarding and not s.failsafe


def test_invalid_stream_trips_the_failsafe():
    s = armed_bridge()
    command(s, 1.0, 2.0, U)
    for k in range(1, 11):
        command(s, 1.0 + 0.01 * k, 2.0 + k, [math.nan] * 4)
    assert s.tick(1.101) is not None and s.failsafe


def test_non_latched_failsafe_resumes_on_valid_commands():
    s = armed_bridge(dataclasses.replace(CFG, failsafe_latch=False))
    command(s, 1.0, 2.0, U)
    assert s.tick(1.2) is not None
    assert s.failsafe and s.armed and not s.forwarding
    r = command(s, 1.3, 3.0, U)
    assert r.forward and r.transition == "valid commands resumed: failsafe cleared"


def test_heartbeat_loss_while_armed_trips_the_failsafe():
    s = armed_bridge()
    for k in range(1, 300):  # commands keep coming at 100 Hz, the vehicle heartbeat stopped at t = 0
        command(s, 0.01 * k, 1.0 + k, U)
        reason = s.tick(0.01 * k)
        if reason:
            break
    assert 0.01 * k == pytest.approx(2.51)  # first tick past link_timeout_s = 2.5 s
    assert "link down" in reason or "heartbeat lost" in reason
    assert s.failsafe and not s.link_up(0.01 * k)


def test_disarmed_output_period_and_disarm():
    s = BridgeSafety(CFG)
    assert s.disarmed_output_due(0.0)
    s.note_output_sent(0.0)
    assert not s.disarmed_output_due(0.049) and s.disarmed_output_due(0.05)
    s = armed_bridge()
    assert not s.disarmed_output_due(10.0)  # forwarding: commands, not the disarmed value
    ok, msg = s.request_disarm(0.01)
    assert ok and msg == "disarmed by service" and not s.armed and s.disarmed_output_due(0.01)


# --- parameters and signing key ---------------------------------------------------------------------------------


def bridge_section():
    return node_section(read_params_file(package_config_path("btc_hardware")), "mavlink_bridge")


def test_package_yaml_section_is_valid():
    p = dataclass_from_dict(MavlinkBridgeParams, bridge_section())
    assert p.output_message == "set_actuator_control_target" and p.command_timeout_s == 0.1
    assert not p.signing.enabled and p.signing.key_file == ""


def test_parameter_errors_name_the_key():
    section = bridge_section()
    with pytest.raises(ParameterError, match="connection_url"):
        dataclass_from_dict(MavlinkBridgeParams, {**section, "connection_url": "http://x"})
    with pytest.raises(ParameterError, match="signing.key_file"):
        dataclass_from_dict(MavlinkBridgeParams, {**section, "signing": {**section["signing"], "enabled": True}})
    with pytest.raises(ParameterError, match="output_messag"):
        dataclass_from_dict(MavlinkBridgeParams, {**section, "output_messages": "x"})


def test_signing_key_file(tmp_path):
    key = bytes(range(32))
    raw = tmp_path / "raw.key"
    raw.write_bytes(key)
    assert load_signing_key(raw) == key
    hexfile = tmp_path / "hex.key"
    hexfile.write_text(key.hex() + "\n")
    assert load_signing_key(hexfile) == key
    short = tmp_path / "short.key"
    short.write_bytes(key[:31])
    with pytest.raises(ParameterError, match="signing.key_file"):
        load_signing_key(short)
    # The key pasted into the parameter is a missing path; the error never repeats it.
    with pytest.raises(ParameterError) as info:
        load_signing_key(key.hex())
    assert key.hex() not in str(info.value) and "path" in str(info.value)


def test_bridge_parameters_udp_peer_and_state(tmp_path):
    section = bridge_section()
    assert section["udp_peer"] == "" and section["signing"]["state_file"] == ""
    p = dataclass_from_dict(MavlinkBridgeParams, {**section, "udp_peer": "127.0.0.1:14580"})
    assert p.udp_peer == "127.0.0.1:14580"
    for bad in ("127.0.0.1", "127.0.0.1:0", "host:port"):
        with pytest.raises(ParameterError, match="udp_peer"):
            dataclass_from_dict(MavlinkBridgeParams, {**section, "udp_peer": bad})
    with pytest.raises(ParameterError, match="udp_peer"):  # udpout has its destination as the one peer
        dataclass_from_dict(MavlinkBridgeParams, {**section, "connection_url": "udpout:127.0.0.1:1",
                                                  "udp_peer": "127.0.0.1:2"})
    with pytest.raises(ParameterError, match="signing.state_save_period_s"):
        dataclass_from_dict(MavlinkBridgeParams, {**section, "signing": {**section["signing"],
                                                                          "state_save_period_s": 0.0}})


# --- MAVLink 2 signing: signature rules, persisted timestamps, UDP peer ------------------------------------------

KEY, WRONG_KEY = bytes(range(1, 33)), bytes(range(101, 133))
# The tests' local clock is pinned at import (T0_UNIX): the rules are relative to it, and a full suite runs
# minutes after collection (a receiver on the live clock would see T0 streams as over a minute old).
T0_UNIX = time.time()
T0 = timestamp_from_unix(T0_UNIX)


def sender(key=KEY, link_id=1, timestamp=T0, sysid=1, compid=1) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key, mav.signing.sign_outgoing = key, True
    mav.signing.link_id, mav.signing.timestamp = link_id, timestamp
    return mav


def heartbeat(mav: mavlink2.MAVLink) -> bytes:
    return mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav)  # signed with the sender's next timestamp


def receiver(state: SigningState | None = None, stock: bool = False, t_unix: float | None = None):
    """A receiving parser with the bridge's set-up (``stock``: pymavlink's own check_signature instead)."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    mav.robust_parsing = True
    state = state or SigningState()
    mav.signing.secret_key = KEY
    mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: False
    mav.signing.timestamp = state.start_timestamp(time.time() if t_unix is None else t_unix)
    mav.signing.stream_timestamps = dict(state.streams)
    check = None
    if not stock:
        check = SignatureCheck(mav.signing)
        mav.check_signature = check
    return mav, check


def accepted(mav: mavlink2.MAVLink, buf: bytes) -> bool:
    msgs = mav.parse_buffer(buf)
    assert msgs is not None and len(msgs) == 1
    return msgs[0].get_type() == "HEARTBEAT"


def test_signature_rules_genuine_replay_wrong_key_new_stream():
    rx, check = receiver(t_unix=T0_UNIX)
    vehicle = sender()
    first = heartbeat(vehicle)
    assert accepted(rx, first) and check.changed
    assert not accepted(rx, first) and "replay" in check.last_reason  # the same bytes again
    assert accepted(rx, heartbeat(vehicle))  # newer: accepted
    assert not accepted(rx, heartbeat(sender(key=WRONG_KEY, timestamp=T0 + 10**6)))
    assert check.last_reason == "wrong signature" and check.bad_signatures == 1
    # A stream never seen: at most one minute behind the local timestamp.
    assert not accepted(rx, heartbeat(sender(link_id=2, timestamp=T0 - NEW_STREAM_WINDOW - 10)))
    assert "more than one minute" in check.last_reason
    assert accepted(rx, heartbeat(sender(link_id=3, timestamp=T0 - NEW_STREAM_WINDOW // 2)))
    assert set(rx.signing.stream_timestamps) == {(1, 1, 1), (3, 1, 1)}


def test_a_forgery_with_a_future_timestamp_does_not_lock_out_the_genuine_stream():
    forged = heartbeat(sender(key=WRONG_KEY, timestamp=T0 + 100 * 10**5))  # 100 s ahead, same stream
    for stock in (True, False):
        rx, _ = receiver(stock=stock, t_unix=T0_UNIX)
        vehicle = sender()
        assert accepted(rx, heartbeat(vehicle))
        assert not accepted(rx, forged)
        # pymavlink 2.4.50's own check stored the forged timestamp before comparing the signature.
        assert accepted(rx, heartbeat(vehicle)) is (not stock)


def test_replays_across_a_restart_are_rejected_with_the_persisted_state(tmp_path):
    """Issue 12, case 6: signed traffic recorded 13.6 s ago, replayed to a restarted receiver."""
    t_record = time.time() - 13.6
    vehicle = sender(timestamp=timestamp_from_unix(t_record))
    recording = [heartbeat(vehicle) for _ in range(5)]
    rx, _ = receiver(t_unix=t_record)
    assert all(accepted(rx, b) for b in recording)
    path = tmp_path / "link.key.state"
    save_signing_state(path, SigningState(rx.signing.timestamp, dict(rx.signing.stream_timestamps)))
    assert path.stat().st_mode & 0o777 == 0o600 and os.listdir(tmp_path) == ["link.key.state"]
    # Without the state (the old behaviour): a new stream inside the one-minute window, every replay accepted.
    fresh, _ = receiver()
    assert all(accepted(fresh, b) for b in recording)
    # With it: every replayed message rejected; the vehicle's next message accepted.
    restarted, check = receiver(load_signing_state(path))
    assert not any(accepted(restarted, b) for b in recording) and check.replays == len(recording)
    assert accepted(restarted, heartbeat(vehicle))


def test_signing_state_file_round_trip_missing_and_corrupt(tmp_path):
    path = tmp_path / "state"
    assert load_signing_state(path) is None  # first start
    state = SigningState(T0 + 5, {(1, 1, 1): T0 + 3, (2, 1, 191): T0 - 7})
    save_signing_state(path, state)
    assert load_signing_state(path) == state
    # Start-up: the larger of the system clock and the stored timestamp, never one already used.
    assert state.start_timestamp(0.0) == T0 + 6
    assert state.start_timestamp(time.time() + 100.0) >= T0 + 100 * 10**5
    good = path.read_text()
    corrupt = {
        "truncated": good[: len(good) // 2],
        "not json": "timestamp=5",
        "other format": '{"format": "x", "version": 1, "timestamp": 1, "streams": []}',
        "newer version": good.replace('"version": 1', '"version": 2'),
        "negative": good.replace(f'"timestamp": {T0 + 5}', '"timestamp": -5'),
        "over 48 bit": good.replace(f'"timestamp": {T0 + 5}', f'"timestamp": {1 << 48}'),
        "float": good.replace(f'"timestamp": {T0 + 5}', '"timestamp": 5.5'),
        "bad id": good.replace('"system": 1,', '"system": 256,', 1),
    }
    for what, text in corrupt.items():
        path.write_text(text)
        with pytest.raises(ParameterError, match="signing.state_file") as info:
            load_signing_state(path)
        assert str(path) in str(info.value), what
    path.write_bytes(b"\xff\xfe")
    with pytest.raises(ParameterError, match="signing.state_file"):
        load_signing_state(path)


def test_udp_peer_rules():
    a, b = ("127.0.0.1", 1000), ("127.0.0.1", 2000)
    peer = UdpPeer(timeout_s=2.5)
    assert peer.address is None and peer.admits(a, 0.0) and peer.admits(b, 0.0)  # free: anyone may claim it
    assert peer.on_vehicle_heartbeat(a, 0.0) and peer.address == a
    assert not peer.admits(b, 1.0) and not peer.on_vehicle_heartbeat(b, 1.0)  # a is live: b is not heard
    assert peer.on_vehicle_heartbeat(a, 2.0)
    assert not peer.admits(b, 4.5) and peer.admits(b, 4.51)  # a silent for longer than the link timeout
    assert peer.on_vehicle_heartbeat(b, 4.51) and peer.address == b and not peer.admits(a, 5.0)
    pinned = UdpPeer(timeout_s=2.5, fixed=a)  # udpout destination, or udp_peer set
    assert pinned.admits(a, 0.0) and not pinned.admits(b, 100.0) and not pinned.on_vehicle_heartbeat(b, 100.0)
    assert pinned.address == a
