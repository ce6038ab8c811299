"""mavlink_bridge with its default output (SET_ACTUATOR_CONTROL_TARGET, no signing, odometry from
LOCAL_POSITION_NED) against a real pymavlink vehicle process on loopback UDP, commands over real DDS.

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

from mavlink_bridge_support import (  # noqa: E402
    COMMAND_TIMEOUT_S,
    FAILSAFE_MARGIN_S,
    actuator_targets,
    forwarded_outputs,
    is_disarmed,
    quat_of,
    vec_of,
)
from mavlink_helpers import (  # noqa: E402
    BridgeProbe,
    MavlinkPeer,
    motor_command,
    start_bridge,
    wait_until,
)

from btc_common.rotations import quat_from_euler_zyx, quat_to_rot  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]

MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID = 18, 8
FIXED = (-0.25, 0.75, -1.0)  # motors 2..4 of the known stream; motor 1 carries k / 1000
T_ENU_NED = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], dtype=float)
T_FRD_FLU = np.diag([1.0, -1.0, -1.0])


def rot_zyx(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return (np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
            @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]]))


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
