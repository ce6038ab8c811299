"""mavlink_bridge with MAVLink 2 signing, against real pymavlink vehicle (and intruder) processes on loopback UDP,
commands over real DDS: unsigned and wrong-key traffic rejected, replays after a restart rejected, outputs only
to the authenticated peer, the key never taken from a parameter value.

The bridge is the installed executable (ament index, as ``ros2 run``); the vehicle is mavlink_peer.py;
commands come from an rclpy probe in this process. Times are CLOCK_MONOTONIC, shared by all processes.
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))  # the mavlink_* helpers next to this file

from mavlink_bridge_support import forwarded_outputs, is_disarmed, quat_of  # noqa: E402
from mavlink_helpers import (  # noqa: E402
    BridgeProbe,
    MavlinkPeer,
    free_udp_port,
    motor_command,
    start_bridge,
    wait_until,
)

from btc_common.odometry import stamp_to_s  # noqa: E402
from btc_common.rotations import quat_from_euler_zyx, quat_to_rot  # noqa: E402
from btc_msgs.msg import BridgeStatus  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]

IMU_LEVEL = {"acc": [0.0, 0.0, -9.81], "gyro": [0.0, 0.0, 0.0]}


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
    """A recording of a genuine signed session, replayed to the restarted bridge."""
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
    """A bridge listening on UDP sends to the vehicle only, never to a peer without the key."""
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
