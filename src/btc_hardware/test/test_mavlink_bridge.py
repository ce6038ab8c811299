"""mavlink_bridge against a real pymavlink vehicle process on loopback UDP, commands over real DDS.

The bridge is the installed executable (ament index, as ``ros2 run``); the vehicle is mavlink_peer.py;
commands come from an rclpy probe in this process. Times are CLOCK_MONOTONIC, shared by all processes.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))  # the mavlink_* helpers next to this file

from mavlink_helpers import (  # noqa: E402
    BridgeProbe,
    MavlinkPeer,
    free_udp_port,
    motor_command,
    start_bridge,
    wait_until,
)

from btc_common.node_common import stamp_to_s  # noqa: E402
from btc_common.rotations import quat_from_euler_zyx, quat_to_rot  # noqa: E402
from btc_common.vehicle import load_vehicle_params  # noqa: E402
from btc_msgs.msg import BridgeStatus  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]

MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, MAV_CMD_DO_SET_ACTUATOR = 18, 8, 187
# command_timeout_s of the bridges under test. A test publisher starved for longer than the timeout trips the
# (correct) failsafe mid-stream; 0.25 s leaves it room on a loaded machine. The latency at the package default
# (0.1 s) is measured by bench/bench_mavlink.py.
COMMAND_TIMEOUT_S = 0.25
FAILSAFE_MARGIN_S = 1.0  # failsafe latency bound: command_timeout_s + this (CPU load delays the bridge's timer)
IMU_LEVEL = {"acc": [0.0, 0.0, -9.81], "gyro": [0.0, 0.0, 0.0]}
FIXED = (-0.25, 0.75, -1.0)  # motors 2..4 of the known stream; motor 1 carries k / 1000
T_ENU_NED = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], dtype=float)
T_FRD_FLU = np.diag([1.0, -1.0, -1.0])


def rot_zyx(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return (np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
            @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]]))


def quat_of(msg_q) -> np.ndarray:
    return np.array([msg_q.w, msg_q.x, msg_q.y, msg_q.z])


def vec_of(msg_v) -> np.ndarray:
    return np.array([msg_v.x, msg_v.y, msg_v.z])


def f32(x: float) -> float:
    return float(np.float32(x))


class KnownStream:
    """The k-th command: motor 1 = k / 1000 (identifies it at the vehicle), motors 2..4 = FIXED.

    From k = mixed_from on, some commands are invalid and must never reach the vehicle: k % 10 == 3 NaN,
    k % 10 == 6 out of range, k % 20 == 9 inf, k % 20 == 19 stamp older than the last, k % 50 == 1 stamped
    10 s in the future (one such command must not lock out the valid ones after it). From k = invalid_from
    on every command is invalid (NaN, out of range, inf or future, in turn).
    """

    def __init__(self):
        self.mixed_from = math.inf
        self.invalid_from = math.inf
        self.invalid: set[int] = set()
        self.lock = threading.Lock()

    def __call__(self, k: int):
        stamp = 100.0 + 0.01 * k
        u = [k / 1000.0, *FIXED]
        kind = None
        if k >= self.invalid_from:
            kind = ("nan", "range", "inf", "future")[k % 4]
        elif k >= self.mixed_from:
            kind = {3: "nan", 6: "range"}.get(k % 10) or {9: "inf", 19: "older"}.get(k % 20)
            kind = "future" if k % 50 == 1 else kind
        if kind == "nan":
            u[1] = math.nan
        elif kind == "range":
            u[2] = 1.5
        elif kind == "inf":
            u[3] = -math.inf
        elif kind == "older":
            stamp -= 0.5
        elif kind == "future":
            stamp = time.time() + 10.0  # the bridge's node clock is the system clock
        if kind is not None:
            with self.lock:
                self.invalid.add(k)
        return motor_command(stamp, normalized=u)


def actuator_targets(peer: MavlinkPeer, since: float = -math.inf) -> list[dict]:
    return peer.from_bridge("SET_ACTUATOR_CONTROL_TARGET", since)


def is_disarmed(r: dict) -> bool:
    return all(math.isnan(c) for c in r["fields"]["controls"][:4])


# ---------------------------------------------------------------------------------------------------
# Default bridge: SET_ACTUATOR_CONTROL_TARGET, no signing, odometry from LOCAL_POSITION_NED
# ---------------------------------------------------------------------------------------------------


@pytest.fixture(scope="class")
def link(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mavlink_default")
    peer = MavlinkPeer(tmp)
    bridge = start_bridge(tmp, {"connection_url": peer.url_for_bridge, "command_timeout_s": COMMAND_TIMEOUT_S})
    probe = BridgeProbe("mavlink_test_probe")
    try:
        probe.wait_for_bridge()
        yield peer, bridge, probe
    finally:
        probe.close()
        rc = bridge.stop()
        peer.stop()
        print(f"bridge exit code {rc}")


def forwarded_outputs(peer: MavlinkPeer) -> list[dict]:
    return [r for r in actuator_targets(peer) if not is_disarmed(r)]


class TestDefaultBridge:
    def test_arming_forwarding_and_failsafe(self, link):
        peer, bridge, probe = link
        stream_def = KnownStream()
        stream = probe.start_stream(stream_def, rate_hz=100.0)
        wait_until(lambda: stream.last_k > 30, 5.0, "commands flowing")
        # 1. Valid fresh commands but no vehicle heartbeat yet: arming is refused, only disarmed values go out.
        status = probe.latest_status()
        assert not status.link_up and math.isinf(status.heartbeat_age_s) and not status.armed
        response = probe.arm()
        assert not response.success and "heartbeat" in response.message, response.message
        wait_until(lambda: actuator_targets(peer), 5.0, "the disarmed value at the vehicle")
        assert all(is_disarmed(r) for r in actuator_targets(peer))
        # 2. The vehicle starts its heartbeat: link up, arming accepted, valid commands forwarded.
        peer.send(cmd="heartbeat", via="unsigned", rate_hz=1.0)
        probe.wait_status(lambda s: s.link_up, 5.0, "link up")
        response = probe.arm()
        assert response.success, response.message
        wait_until(lambda: len(forwarded_outputs(peer)) >= 50, 10.0, "50 forwarded commands")
        # Then a stretch with invalid commands mixed in (never forwarded, nor do they lock out the valid ones),
        stream_def.mixed_from = stream.last_k + 1
        wait_until(lambda: stream.last_k >= stream_def.mixed_from + 150, 10.0, "the mixed stream")
        # then only invalid commands: they do not refresh the failsafe timer, so it trips while they still arrive.
        stream_def.invalid_from = stream.last_k + 1
        probe.wait_status(lambda s: s.failsafe, 5.0, "the failsafe while only invalid commands arrive")
        stream.stop()
        wait_until(lambda: len([r for r in actuator_targets(peer) if is_disarmed(r)
                                and r["t"] > forwarded_outputs(peer)[-1]["t"]]) >= 6, 5.0,
                   "6 disarmed values after the last forwarded command")

        published = dict(stream.published)
        invalid = stream_def.invalid
        received = actuator_targets(peer)
        forwarded = [r for r in received if not is_disarmed(r)]  # none before arming (checked above)
        ks = [round(r["fields"]["controls"][0] * 1000) for r in forwarded]
        # Right values: each forwarded message is exactly one published valid command (float32 on the wire).
        for r, k in zip(forwarded, ks, strict=True):
            f = r["fields"]
            assert f["controls"][:4] == [f32(k / 1000), *map(f32, FIXED)], f
            assert all(math.isnan(c) for c in f["controls"][4:])  # no motors of ours: stay disarmed
            assert (f["target_system"], f["target_component"], f["group_mlx"]) == (1, 1, 0)
            assert r["mav2"]
        assert not set(ks) & invalid, f"invalid commands reached the vehicle: {sorted(set(ks) & invalid)}"
        assert ks == sorted(set(ks)), "outputs out of order or duplicated"
        assert set(ks) <= set(published)
        gaps = np.diff(sorted(published.values()))
        t_first, t_last_fwd = forwarded[0]["t"], forwarded[-1]["t"]
        # A publisher starved for longer than command_timeout_s trips the failsafe mid-stream: say so.
        assert not [r for r in received if is_disarmed(r) and t_first <= r["t"] <= t_last_fwd], (
            f"disarmed value inside the stream; largest publish gap {gaps.max():.3f} s")
        # The valid commands after the first future-stamped one still get through (no lock-out).
        first_future = min(k for k in invalid if k % 50 == 1 and k < stream_def.invalid_from)
        assert [k for k in ks if k > first_future], "a future-stamped command locked out the valid ones after it"
        # Keep-last-1 (latest wins) drops a command whenever the bridge is starved for a whole period: by design
        # (a queued command is a stale one). How many get through is a load figure (bench/bench_mavlink.py
        # prints it); here every output that arrived is checked, and the bridge's own count must match them.
        valid_mixed = [k for k in published if stream_def.mixed_from <= k < stream_def.invalid_from
                       and k not in invalid]
        got_mixed = [k for k in ks if stream_def.mixed_from <= k < stream_def.invalid_from]
        print(f"forwarded {len(got_mixed)} of {len(valid_mixed)} valid commands of the mixed stretch")
        # 3. Failsafe. The last forwarded command is the last valid one the bridge took (keep-last-1 may have
        # dropped later ones); it arrived after its publication, so the first disarmed value comes more than
        # command_timeout_s after that (the bridge cannot trip earlier), and within it plus a generous margin
        # for a loaded machine.
        t_last_taken_pub = published[ks[-1]]
        nans = [r for r in received if is_disarmed(r) and r["t"] > t_last_fwd]
        latency = nans[0]["t"] - t_last_taken_pub
        print(f"failsafe latency {1000 * latency:.1f} ms after the publication of the last forwarded command "
              f"(command_timeout_s {1000 * COMMAND_TIMEOUT_S:.0f} ms)")
        assert COMMAND_TIMEOUT_S < latency <= COMMAND_TIMEOUT_S + FAILSAFE_MARGIN_S, latency
        status = probe.latest_status(after=time.monotonic())
        assert status.failsafe and not status.armed and "no valid motor command" in status.reason, status
        assert all(math.isnan(x) for x in status.last_output)
        assert status.commands_sent == len(forwarded)
        # Rejections: counted, at most one per invalid command published, logged at most once per second.
        assert 0 < status.commands_rejected <= len(invalid), (status.commands_rejected, len(invalid))
        t_invalid = [published[k] for k in invalid]
        logged = bridge.output().count("motor command rejected")
        assert 1 <= logged <= 2 + (max(t_invalid) - min(t_invalid)), logged
        # 4. No commands: re-arming refused (the last command was invalid).
        response = probe.arm()
        assert not response.success and "invalid" in response.message, response.message
        assert probe.disarm().success
        status = probe.wait_status(lambda s: not s.failsafe, 2.0, "failsafe cleared by disarm")
        assert not status.armed and status.link_up

    def test_heartbeat_1hz_mavlink2_onboard_controller(self, link):
        peer, _, _ = link
        wait_until(lambda: len(peer.from_bridge("HEARTBEAT")) >= 4, 10.0, "four bridge heartbeats")
        beats = peer.from_bridge("HEARTBEAT")
        for b in beats:
            f = b["fields"]
            assert b["mav2"] and not b["signed"]
            assert (f["type"], f["autopilot"], f["mavlink_version"]) == (MAV_TYPE_ONBOARD_CONTROLLER,
                                                                         MAV_AUTOPILOT_INVALID, 3)
        intervals = np.diff([b["t"] for b in beats])
        print(f"heartbeat interval mean {intervals.mean():.3f} s, max {intervals.max():.3f} s over {len(intervals)}")
        # 1 Hz (heartbeat_rate_hz): never flooding, and no gap as long as the link timeout (2.5 s) a vehicle
        # applies to it. The jitter itself is a figure of bench/bench_mavlink.py.
        assert intervals.mean() >= 0.5 and intervals.max() < 2.5, intervals

    def test_telemetry_appears_in_enu_flu(self, link):
        peer, _, probe = link
        roll, pitch, yaw = np.deg2rad([20.0, 10.0, 90.0])  # NED: right wing down, nose up, heading east
        spec = {
            "attitude": {"q": quat_from_euler_zyx(roll, pitch, yaw).tolist(), "rates": [0.01, 0.02, 0.03]},
            "imu": {"acc": [0.5, 0.2, -9.81], "gyro": [0.1, 0.2, 0.3]},
            "local_position": {"pos": [1.0, 2.0, -3.0], "vel": [0.5, -1.0, -0.2]},
        }
        n_imu, n_odom = len(probe.imu), len(probe.odom)
        peer.send(cmd="telemetry", via="unsigned", rate_hz=20.0, **spec)
        wait_until(lambda: len(probe.imu) > n_imu + 3 and len(probe.odom) > n_odom + 3, 5.0, "imu and odometry")
        peer.send(cmd="telemetry_off")
        imu, odom = probe.imu[-1], probe.odom[-1]
        r_expected = T_ENU_NED @ rot_zyx(roll, pitch, yaw) @ T_FRD_FLU
        assert imu.header.frame_id == "base_link" and imu.orientation_covariance[0] != -1.0
        r = quat_to_rot(quat_of(imu.orientation))
        np.testing.assert_allclose(r, r_expected, atol=1e-6)
        assert r[0, 0] > 0.9 and r[2, 0] > 0.1 and r[2, 1] > 0.3  # nose east and up, left side up
        np.testing.assert_allclose(vec_of(imu.angular_velocity), [0.1, -0.2, -0.3], rtol=1e-6)
        np.testing.assert_allclose(vec_of(imu.linear_acceleration), [0.5, -0.2, 9.81], rtol=1e-6)
        assert (odom.header.frame_id, odom.child_frame_id) == ("map", "base_link")
        np.testing.assert_allclose(vec_of(odom.pose.pose.position), [2.0, 1.0, 3.0], rtol=1e-6)
        np.testing.assert_allclose(quat_to_rot(quat_of(odom.pose.pose.orientation)), r_expected, atol=1e-6)
        v_world_enu = np.array([-1.0, 0.5, 0.2])  # NED (0.5 N, -1.0 E, -0.2 D): west, north, up
        np.testing.assert_allclose(vec_of(odom.twist.twist.linear), r_expected.T @ v_world_enu, atol=1e-6)
        np.testing.assert_allclose(vec_of(odom.twist.twist.angular), [0.01, -0.02, -0.03], rtol=1e-6)


# ---------------------------------------------------------------------------------------------------
# COMMAND_LONG MAV_CMD_DO_SET_ACTUATOR, thrust commands through the inverse thrust curve, ODOMETRY in
# ---------------------------------------------------------------------------------------------------


def test_do_set_actuator_with_thrust_commands(tmp_path):
    vehicle = load_vehicle_params()
    f_hover = vehicle.mass_kg * vehicle.gravity_m_s2 / 4
    thrust = [f_hover, -f_hover, vehicle.max_thrust_per_rotor_n, 0.5 * vehicle.min_thrust_per_rotor_n]
    w_hover = vehicle.hover_rotor_speed_rad_s / vehicle.omega_max_rad_s  # 0.54962
    expected = [w_hover, -w_hover / math.sqrt(vehicle.eta_rev), 1.0, -math.sqrt(0.5)]
    peer = MavlinkPeer(tmp_path)
    bridge = start_bridge(tmp_path, {"connection_url": peer.url_for_bridge, "output_message": "do_set_actuator",
                                     "command_source": "thrust", "actuator_set_index": 2,
                                     "odometry_source": "odometry", "command_timeout_s": COMMAND_TIMEOUT_S})
    probe = BridgeProbe("mavlink_test_probe_cmd")

    def set_actuator(since=-math.inf):
        return [r for r in peer.from_bridge("COMMAND_LONG", since) if r["fields"]["command"] == MAV_CMD_DO_SET_ACTUATOR]

    def moving(r):
        return r["fields"]["param1"] != 0.0

    try:
        probe.wait_for_bridge()
        peer.send(cmd="heartbeat", via="unsigned", rate_hz=1.0)
        probe.wait_status(lambda s: s.link_up, 5.0, "link up")
        # normalized is garbage on purpose: this bridge forwards the thrust field.
        stream = probe.start_stream(lambda k: motor_command(100.0 + 0.01 * k, normalized=[math.nan] * 4,
                                                            thrust_n=thrust))
        wait_until(lambda: stream.last_k > 10, 5.0, "commands flowing")
        t_armed = time.monotonic()
        assert probe.arm().success
        # Enough samples to check every value (the rate is a figure of bench/bench_mavlink.py).
        wait_until(lambda: sum(map(moving, set_actuator(t_armed))) >= 20, 10.0, "20 forwarded commands")
        t_last_pub = stream.stop()
        wait_until(lambda: [r for r in set_actuator(t_last_pub) if not moving(r)], 5.0, "the stop value")
        cmds = set_actuator(t_armed)
        params = np.array([[r["fields"][f"param{i}"] for i in range(1, 8)] for r in cmds])
        is_moving = np.array([moving(r) for r in cmds])
        np.testing.assert_allclose(params[is_moving, :4], np.tile(expected, (is_moving.sum(), 1)), rtol=2e-7,
                                   atol=1e-7)
        assert np.all(np.isnan(params[:, 4:6])) and np.all(params[:, 6] == 2.0)  # 5, 6 ignored; actuator set 2
        assert all((r["fields"]["target_system"], r["fields"]["target_component"]) == (1, 1) for r in cmds)
        # Failsafe value of DO_SET_ACTUATOR is 0 (NaN would mean "keep the last value"), after the last forwarded
        # command and within the timeout plus a margin of the last publication (the exact bounds: the test above).
        t_last_fwd = max(r["t"] for r, m in zip(cmds, is_moving, strict=True) if m)
        stops = [r for r, m in zip(cmds, is_moving, strict=True) if not m and r["t"] > t_last_fwd]
        assert np.all(params[~is_moving, :4] == 0.0)
        assert stops[0]["t"] - t_last_pub <= COMMAND_TIMEOUT_S + FAILSAFE_MARGIN_S, stops[0]["t"] - t_last_pub
        # ODOMETRY (LOCAL_NED pose, BODY_FRD velocity) -> /btc/fc_odom.
        peer.send(cmd="telemetry", via="unsigned", rate_hz=20.0,
                  odometry={"pos": [4.0, -1.0, -2.0], "q": [1.0, 0.0, 0.0, 0.0], "vel": [1.0, 0.5, -0.3],
                            "rates": [0.1, 0.2, 0.3]})
        wait_until(lambda: len(probe.odom) >= 2, 5.0, "odometry")
        odom = probe.odom[-1]
        np.testing.assert_allclose(vec_of(odom.pose.pose.position), [-1.0, 4.0, 2.0], rtol=1e-6)
        np.testing.assert_allclose(quat_to_rot(quat_of(odom.pose.pose.orientation)),
                                   [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-6)  # nose north = ENU +y
        np.testing.assert_allclose(vec_of(odom.twist.twist.linear), [1.0, -0.5, 0.3], rtol=1e-6)
        np.testing.assert_allclose(vec_of(odom.twist.twist.angular), [0.1, -0.2, -0.3], rtol=1e-6)
    finally:
        probe.close()
        bridge.stop()
        peer.stop()


# ---------------------------------------------------------------------------------------------------
# MAVLink 2 signing
# ---------------------------------------------------------------------------------------------------


def write_keys(tmp_path):
    key, wrong = tmp_path / "link.key", tmp_path / "wrong.key"
    key.write_bytes(bytes(range(1, 33)))
    key.chmod(0o600)
    wrong.write_text(bytes(range(101, 133)).hex() + "\n")
    return key, wrong


def signing_params(key, **extra) -> dict:
    return {"signing": {"enabled": True, "key_file": str(key), "link_id": 3, **extra}}


def processed_after(probe: BridgeProbe, peer: MavlinkPeer, acc_x: float) -> BridgeStatus:
    """Barrier: send one signed HIGHRES_IMU (acc x = ``acc_x``), wait for it on /btc/imu, then return a bridge
    status published after it. UDP from one socket to another keeps its order, so everything the peer sent
    before the IMU has been judged by then, and the status counts it."""
    peer.send(cmd="telemetry_once", via="good", imu={"acc": [acc_x, 0.0, -9.81], "gyro": [0.0, 0.0, 0.0]})
    imu = wait_until(lambda: next((m for m in reversed(probe.imu) if m.linear_acceleration.x == acc_x), None),
                     5.0, f"the barrier imu {acc_x}")
    t_imu = stamp_to_s(imu.header.stamp)
    return probe.wait_status(lambda s: stamp_to_s(s.header.stamp) > t_imu, 2.0, "a status after the barrier")


def test_signing_rejects_unsigned_and_wrong_keys(tmp_path):
    key, wrong = write_keys(tmp_path)
    peer = MavlinkPeer(tmp_path, key_file=key, wrong_key_file=wrong)
    bridge = start_bridge(tmp_path, {"connection_url": peer.url_for_bridge, **signing_params(key)})
    probe = BridgeProbe("mavlink_test_probe_sign")
    try:
        probe.wait_for_bridge()
        # Everything from the bridge is signed with the key: the verifying peer decodes it, no BAD_DATA.
        wait_until(lambda: peer.from_bridge("HEARTBEAT") and peer.from_bridge("SET_ACTUATOR_CONTROL_TARGET"),
                   5.0, "signed bridge messages")
        assert all(r["signed"] for r in peer.from_bridge("HEARTBEAT") + peer.from_bridge("SET_ACTUATOR_CONTROL_TARGET"))
        assert not peer.records("BAD_DATA")
        assert probe.latest_status().signing_rejected == 0
        # Unsigned vehicle heartbeats are rejected and counted, exactly; the link stays down.
        peer.send(cmd="burst", via="unsigned", count=5)
        status = processed_after(probe, peer, 1.5)
        assert status.signing_rejected == 5 and not status.link_up, status
        # Signed with the wrong key: rejected and counted too.
        peer.send(cmd="burst", via="bad", count=5)
        status = processed_after(probe, peer, 2.5)
        assert status.signing_rejected == 10 and not status.link_up, status
        stream = probe.start_stream(lambda k: motor_command(100.0 + 0.01 * k, normalized=[0.1, 0.1, 0.1, 0.1]))
        wait_until(lambda: stream.last_k > 10, 5.0, "commands flowing")
        response = probe.arm()
        assert not response.success and "heartbeat" in response.message
        # Correctly signed: accepted (link up, arming possible, telemetry through), counter unchanged.
        peer.send(cmd="heartbeat", via="good", rate_hz=1.0)
        probe.wait_status(lambda s: s.link_up, 5.0, "link up on signed heartbeats")
        assert probe.arm().success
        roll = np.deg2rad(30.0)
        peer.send(cmd="telemetry", via="good", rate_hz=20.0,
                  attitude={"q": quat_from_euler_zyx(roll, 0.0, 0.0).tolist(), "rates": [0.0, 0.0, 0.0]},
                  imu=IMU_LEVEL)
        wait_until(lambda: len(probe.imu) >= 3 and probe.imu[-1].orientation_covariance[0] != -1.0, 5.0,
                   "imu from signed telemetry")
        assert quat_to_rot(quat_of(probe.imu[-1].orientation))[2, 1] == pytest.approx(math.sin(roll), abs=1e-6)
        assert probe.latest_status(after=time.monotonic()).signing_rejected == 10
        wait_until(lambda: forwarded_outputs(peer), 5.0, "forwarded outputs")
        assert all(r["signed"] for r in forwarded_outputs(peer))
        stream.stop()
    finally:
        probe.close()
        bridge.stop()
        peer.stop()


def test_signed_traffic_replayed_after_a_restart_is_rejected(tmp_path):
    """Issue 12, case 6: a recording of a genuine signed session, replayed to the restarted bridge."""
    key, _ = write_keys(tmp_path)
    peer = MavlinkPeer(tmp_path, key_file=key)
    params = {"connection_url": peer.url_for_bridge, **signing_params(key)}  # state file: the default, by the key
    bridge = start_bridge(tmp_path, params, label="bridge_before_restart")
    probe = BridgeProbe("mavlink_test_probe_replay")
    try:
        probe.wait_for_bridge()
        # 1. The genuine session, recorded as an eavesdropper would: link up, telemetry, arming accepted.
        stream = probe.start_stream(lambda k: motor_command(100.0 + 0.01 * k, normalized=[0.1, 0.1, 0.1, 0.1]))
        peer.send(cmd="record", on=True)
        peer.send(cmd="heartbeat", via="good", rate_hz=5.0)
        peer.send(cmd="telemetry", via="good", rate_hz=20.0, imu=IMU_LEVEL)
        probe.wait_status(lambda s: s.link_up, 5.0, "link up on signed heartbeats")
        wait_until(lambda: len(probe.imu) >= 5, 5.0, "signed telemetry on /btc/imu")
        assert probe.arm().success
        peer.send(cmd="heartbeat", via="off")
        peer.send(cmd="telemetry_off")
        processed_after(probe, peer, 7.5)  # the last recorded message, taken by the bridge
        peer.send(cmd="record", on=False)
        assert bridge.stop() == 0, bridge.output()
        # 2. Restart; the recording (seconds old, well inside MAVLink's one-minute window for a new stream)
        # comes back byte for byte.
        t_restart, t_restart_mono = time.time(), time.monotonic()
        bridge = start_bridge(tmp_path, params, label="bridge_after_restart")
        probe.wait_for_bridge(started_after_s=t_restart)
        wait_until(lambda: peer.from_bridge("HEARTBEAT", t_restart_mono), 5.0, "the restarted bridge at the peer")
        n_imu = len(probe.imu)
        peer.send(cmd="replay", rate_hz=50.0)
        n = wait_until(lambda: peer.records("REPLAY_DONE"), 30.0, "the replay sent")[0]["count"]
        status = probe.wait_status(lambda s: s.link_up or s.signing_rejected >= n, 10.0, "the replay judged")
        assert not status.link_up, "replayed signed heartbeats brought the link up after a restart"
        assert status.signing_rejected == n, (status.signing_rejected, n)
        assert len(probe.imu) == n_imu, "replayed telemetry was published"
        response = probe.arm()
        assert not response.success and "heartbeat" in response.message, response.message
        # 3. The genuine vehicle carries on (newer timestamps): accepted.
        peer.send(cmd="heartbeat", via="good", rate_hz=5.0)
        probe.wait_status(lambda s: s.link_up, 5.0, "link up on the vehicle's new signed heartbeats")
        assert probe.arm().success
        assert key.with_name(key.name + ".state").is_file()
        stream.stop()
    finally:
        probe.close()
        bridge.stop()
        peer.stop()


def test_corrupt_signing_state_refuses_to_start(tmp_path):
    key, _ = write_keys(tmp_path)
    state = key.with_name(key.name + ".state")
    state.write_text('{"version": 1, "timestamp": "garbage"')
    url = f"udpout:127.0.0.1:{free_udp_port()}"
    bridge = start_bridge(tmp_path, {"connection_url": url, **signing_params(key)}, label="bridge_corrupt_state")
    try:
        assert bridge.wait(30.0) == 2, bridge.output()
        out = bridge.output()
        assert "signing.state_file" in out and str(state) in out and "Traceback" not in out, out
    finally:
        bridge.stop()


@pytest.mark.parametrize("signed", [True, False], ids=["signed", "unsigned"])
def test_outputs_go_only_to_the_authenticated_peer(tmp_path, signed):
    """Issue 12, case 6: a bridge listening on UDP sends to the vehicle only, never to a peer without the key."""
    key, wrong = write_keys(tmp_path)
    port = free_udp_port()
    params = {"connection_url": f"udpin:127.0.0.1:{port}", **(signing_params(key) if signed else {})}
    bridge = start_bridge(tmp_path, params)
    probe = BridgeProbe(f"mavlink_test_probe_peer_{'signed' if signed else 'unsigned'}")
    vehicle = intruder = None
    try:
        probe.wait_for_bridge()
        vehicle = MavlinkPeer(tmp_path, key_file=key if signed else None, bridge_port=port, label="vehicle")
        intruder = MavlinkPeer(tmp_path, wrong_key_file=wrong, bridge_port=port, label="intruder")
        stream = probe.start_stream(lambda k: motor_command(100.0 + 0.01 * k, normalized=[0.1, 0.1, 0.1, 0.1]))
        if signed:
            # The intruder talks first (plain pymavlink would make it a client of every output from then on).
            intruder.send(cmd="heartbeat", via="unsigned", rate_hz=10.0)
            probe.wait_status(lambda s: s.signing_rejected >= 3, 5.0, "the intruder's heartbeats rejected")
            vehicle.send(cmd="heartbeat", via="good", rate_hz=1.0)
            probe.wait_status(lambda s: s.link_up, 5.0, "link up on the vehicle's signed heartbeats")
        else:
            # Unsigned: the source of the first vehicle heartbeat is the peer; the intruder then spoofs its ids.
            vehicle.send(cmd="heartbeat", via="unsigned", rate_hz=1.0)
            probe.wait_status(lambda s: s.link_up, 5.0, "link up on the vehicle's heartbeats")
            intruder.send(cmd="heartbeat", via="unsigned", rate_hz=10.0)
            wait_until(lambda: "not the vehicle peer" in bridge.output() or intruder.from_bridge(None), 10.0,
                       "the intruder's datagrams dropped")
        assert probe.arm().success
        wait_until(lambda: len(forwarded_outputs(vehicle)) >= 20, 10.0, "20 motor outputs at the vehicle")
        intruder.sync()  # whatever the bridge sent it before the vehicle had 20 outputs is in its log now
        got = intruder.from_bridge(None)
        outputs = [r for r in got if r["type"] == "SET_ACTUATOR_CONTROL_TARGET" and not is_disarmed(r)]
        assert not got, f"a peer without the key received {len(got)} bridge messages, {len(outputs)} motor outputs"
        assert all(r["signed"] == signed for r in forwarded_outputs(vehicle))
        stream.stop()
    finally:
        probe.close()
        bridge.stop()
        for peer in (vehicle, intruder):
            if peer is not None:
                peer.stop()


def test_key_is_never_taken_from_the_parameter_value(tmp_path):
    key_hex = bytes(range(1, 33)).hex()
    url = f"udpout:127.0.0.1:{free_udp_port()}"  # nothing listens there: the bridge exits before sending
    bridge = start_bridge(tmp_path, {"connection_url": url, "signing": {"enabled": True, "key_file": key_hex}},
                          label="bridge_key_in_param")
    assert bridge.wait(30.0) == 2, bridge.output()
    out = bridge.output()
    assert "signing.key_file" in out and key_hex not in out, out
    bad = start_bridge(tmp_path, {"connection_url": url, "signing": {"enabled": False, "key": key_hex}},
                       label="bridge_unknown_param")
    assert bad.wait(30.0) == 2, bad.output()
    assert "signing.key" in bad.output() and key_hex not in bad.output()
    bridge.stop()
    bad.stop()
