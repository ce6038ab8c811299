"""px4_bridge over real DDS (system clock, synced stamps) against a probe playing PX4: answers that must not be
believed. The probe streams VehicleOdometry at 100 Hz and a VehicleStatus saying "disarmed, position control"
at 10 Hz, answers every odometry as the controller does, and acknowledges every VehicleCommand as the test
says: addressed to someone else, stamped 2^63 us, or properly. Odometry whose quaternion the controller would
refuse must not come out of the bridge.
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))  # the helpers next to this file

from mavlink_helpers import wait_until  # noqa: E402
from px4_support import Px4Probe, is_nan_output, ns, start_node  # noqa: E402

from btc_common.rotations import quat_from_euler_zyx  # noqa: E402
from btc_common.vehicle import load_vehicle_params  # noqa: E402
from btc_controller.params import load_controller_params  # noqa: E402
from px4_msgs.msg import VehicleCommandAck, VehicleOdometry, VehicleStatus  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

VEHICLE = load_vehicle_params()
MG4 = VEHICLE.mass_kg * VEHICLE.gravity_m_s2 / 4
ACK_TIMEOUT_S = 0.3
STATUS_PERIOD_S = 0.1  # the probe's VehicleStatus stream
TOLERANCE = load_controller_params().supervisor.quaternion_norm_tolerance
OWN = (1, 191)  # the bridge's source system / component (btc_hardware.yaml)


def now_us() -> int:
    return time.time_ns() // 1000


def level_odometry(q=(1.0, 0.0, 0.0, 0.0)) -> VehicleOdometry:
    m = VehicleOdometry()
    m.pose_frame, m.velocity_frame = VehicleOdometry.POSE_FRAME_NED, VehicleOdometry.VELOCITY_FRAME_NED
    m.position, m.velocity, m.angular_velocity = [0.0, 0.0, -2.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    m.q = [float(x) for x in q]
    return m


@pytest.fixture
def px4(tmp_path):
    """The bridge and a probe streaming PX4's odometry and status (timers of the probe's own executor)."""
    probe = Px4Probe("px4_answers_probe")
    bridge = start_node(tmp_path, "btc_hardware", "px4_bridge", "px4_bridge", {"ack_timeout_s": ACK_TIMEOUT_S})
    odom, status = level_odometry(), VehicleStatus()
    status.arming_state, status.nav_state = VehicleStatus.ARMING_STATE_DISARMED, VehicleStatus.NAVIGATION_STATE_POSCTL

    def publish_odometry():
        odom.timestamp = odom.timestamp_sample = now_us()
        probe.px4_odom_pub.publish(odom)

    def publish_status():
        status.timestamp = now_us()
        probe.px4_status_pub.publish(status)

    timers = [probe.node.create_timer(0.01, publish_odometry), probe.node.create_timer(STATUS_PERIOD_S, publish_status)]
    probe.answer_thrust_n = MG4
    try:
        wait_until(lambda: len(probe.answered) >= 10, 20.0, "the bridge's odometry answered by the probe")
        yield probe, bridge
    finally:
        for t in timers:
            probe.node.destroy_timer(t)
        bridge.stop()
        probe.close()


def ack(command_msg, target=OWN, stamp_us=None) -> VehicleCommandAck:
    a = VehicleCommandAck()
    a.timestamp = now_us() if stamp_us is None else stamp_us
    a.command, a.result = command_msg.command, VehicleCommandAck.VEHICLE_CMD_RESULT_ACCEPTED
    a.target_system, a.target_component = target
    return a


def outputs_after(probe, t_us: int):
    """The bridge's outputs stamped after t_us, once a disarmed one is among them (20 Hz while disarmed)."""
    wait_until(lambda: any(is_nan_output(m) and m.timestamp > t_us for m in probe.snapshot(probe.motors)),
               5.0, "a disarmed output")
    return [m for m in probe.snapshot(probe.motors) if m.timestamp > t_us]


def test_acks_addressed_to_someone_else_do_not_arm_the_bridge(px4):
    probe, bridge = px4
    probe.ack_with = lambda c: ack(c, target=(99, 99))  # PX4 silent; someone answers for another companion
    r = probe.call(probe.arm_client)
    assert not r.success and r.message == "arming failed: switch to offboard: no acknowledgement (timed out)", \
        r.message
    after = outputs_after(probe, now_us())
    assert all(is_nan_output(m) for m in after), "outputs forwarded after arming failed"
    assert not probe.snapshot(probe.status)[-1].armed
    assert "addressed to system/component 99/99, this bridge is 1/191" in bridge.output()


def test_an_ack_stamped_in_the_far_future_does_not_arm_the_bridge(px4):
    probe, bridge = px4
    probe.ack_with = lambda c: ack(c, stamp_us=2**63)  # right addressee, a stamp that would blind the guard
    r = probe.call(probe.arm_client)
    assert not r.success and r.message == "arming failed: switch to offboard: no acknowledgement (timed out)", \
        r.message
    assert all(is_nan_output(m) for m in outputs_after(probe, now_us()))
    log = bridge.output()
    assert "PX4 VehicleCommandAck rejected: stamp" in log and "ahead of the node clock" in log, log


def test_proper_acks_arm_and_the_next_disarmed_status_ends_it(px4):
    """The control: acks addressed to the bridge with PX4's current stamp arm it; the status stream saying
    disarmed (stamped after the arm ack) trips the failsafe at its next sample, 100 ms apart."""
    probe, _ = px4
    probe.ack_with = ack
    t_req_us = now_us()
    r = probe.call(probe.arm_client)
    assert r.success and r.message == "armed: switch to offboard: ACCEPTED, arm: ACCEPTED", r.message
    tripped = wait_until(lambda: [s for s in probe.snapshot(probe.status) if s.failsafe], 5.0, "the status guard")
    assert tripped[0].reason == "failsafe: PX4 reports disarmed (latched: disarmed, re-arm through the service)", \
        tripped[0].reason
    motors = probe.snapshot(probe.motors)
    forwarded = [m for m in motors if m.timestamp > t_req_us and not is_nan_output(m)]
    trip_us = ns(tripped[0].header.stamp) // 1000
    armed_for_s = (trip_us - forwarded[0].timestamp) / 1e6
    print(f"proper acks: {len(forwarded)} outputs forwarded, failsafe {1000 * armed_for_s:.0f} ms after the first")
    assert forwarded and armed_for_s < STATUS_PERIOD_S + 0.5  # the handshake, then one status (and DDS latency)
    assert not [m for m in motors if m.timestamp > trip_us and not is_nan_output(m)]


def test_odometry_with_a_non_unit_quaternion_is_not_republished(tmp_path):
    """Each bad sample is published alone (the bridge keeps the latest sample only) until the bridge has judged
    it: its reason in the log (refused) or its stamp on odom (republished); then unit samples until one is out."""
    probe = Px4Probe("px4_quaternion_probe")
    bridge = start_node(tmp_path, "btc_hardware", "px4_bridge", "px4_bridge", {})
    try:
        unit = quat_from_euler_zyx(0.2, -0.1, 0.5)
        just_out = 1 + 2 * TOLERANCE
        bad = {0.6: 0.6 * unit, 2.4: [1.2, 1.2, 1.2, 1.2], 5.0: 5.0 * unit, just_out: just_out * unit}
        sent: dict[int, float] = {}  # stamp (ns) -> norm of every sample published

        def out_norms() -> set[float]:
            return {sent[s] for s in (ns(o.header.stamp) for o in probe.snapshot(probe.odom)) if s in sent}

        def judged(q, norm):
            if f"norm {norm:.4f} is not 1" in bridge.output() or norm in out_norms():
                return True
            m = level_odometry(q)
            m.timestamp = m.timestamp_sample = max([now_us()] + [s // 1000 + 1 for s in sent])  # increasing
            sent[m.timestamp_sample * 1000] = norm
            probe.px4_odom_pub.publish(m)
            return False

        for norm, q in bad.items():
            wait_until(lambda q=q, norm=norm: judged(q, norm), 20.0, f"the sample of norm {norm} judged",
                       period_s=0.05)
        wait_until(lambda: judged(unit, 1.0), 10.0, "a unit-quaternion sample through the bridge", period_s=0.05)
        assert out_norms() == {1.0}, f"norms republished: {sorted(out_norms())}"
        for o in probe.snapshot(probe.odom):
            q = o.pose.pose.orientation
            assert math.isclose(np.linalg.norm([q.w, q.x, q.y, q.z]), 1.0, abs_tol=1e-9)
        why = f"VehicleOdometry ignored: attitude quaternion norm 2.4000 is not 1 (tolerance {TOLERANCE:g}, "
        assert why in bridge.output()
    finally:
        bridge.stop()
        probe.close()
