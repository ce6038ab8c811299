"""px4_bridge over real DDS: against a PX4 odometry publisher of the test, and against the stand-in autopilot.

Part 1 (bridge alone, system clock): arming is refused without odometry; a VehicleOdometry of known attitude,
position and velocity, published with PX4's QoS, comes out as map / base_link odometry the controller accepts;
an autopilot that never acknowledges makes arming fail back to NaN outputs.
Part 2 (bridge + px4_standin flying the plant core in lockstep, sim time): arming through the VehicleCommand /
VehicleCommandAck handshake; hover (+) and inverted (-) thrust forwarded with the airframe's inverse curve, signs
and magnitudes checked at PX4's input and at the plant; NaN within 100 ms (sim time, one 10 ms period of
resolution) of a stale command stream; disarm on shutdown while PX4's reader lags (the stand-in stopped, as a
starved process on a loaded machine): the disarm is repeated until acknowledged. Every timing is judged on the
stamps the nodes published, never on the wall clock.
"""

from __future__ import annotations

import math
import os
import re
import signal
import sys
import time

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))  # the helpers next to this file

from mavlink_helpers import wait_until  # noqa: E402
from px4_support import Px4Probe, f32, is_nan_output, motors_ours, ns, start_node  # noqa: E402

from btc_common.odometry import odometry_frame_error, odometry_to_estimate  # noqa: E402
from btc_common.rotations import quat_from_euler_zyx, quat_to_rot  # noqa: E402
from btc_common.vehicle import load_vehicle_params  # noqa: E402
from px4_msgs.msg import VehicleCommand, VehicleOdometry, VehicleStatus  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.timeout(170)]

VEHICLE = load_vehicle_params()
MG4 = VEHICLE.mass_kg * VEHICLE.gravity_m_s2 / 4  # hover thrust per rotor, N
U_HOVER = math.sqrt(MG4 / VEHICLE.kf_n_s2_rad2) / VEHICLE.omega_max_rad_s  # 0.5496
U_INVERTED = -math.sqrt(MG4 / VEHICLE.kf_rev) / VEHICLE.omega_max_rad_s  # -0.5961
T_ENU_NED = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], dtype=float)
T_FRD_FLU = np.diag([1.0, -1.0, -1.0])
COMMAND_TIMEOUT_S, DT_S = 0.1, 0.01  # the bridge's contract; the stand-in's control period


@pytest.fixture
def probe():
    p = Px4Probe("px4_test_probe")
    yield p
    p.close()


def test_bridge_alone_frames_and_refusals(probe, tmp_path):
    bridge = start_node(tmp_path, "btc_hardware", "px4_bridge", "px4_bridge", {"ack_timeout_s": 0.3})
    try:
        r = probe.call(probe.arm_client)
        assert not r.success and "no fresh odometry" in r.message and "no VehicleOdometry" in r.message, r.message
        roll, pitch, yaw = np.deg2rad([20.0, 10.0, 90.0])  # NED: right wing down, nose up, heading east
        m = VehicleOdometry()
        m.pose_frame, m.velocity_frame = VehicleOdometry.POSE_FRAME_NED, VehicleOdometry.VELOCITY_FRAME_NED
        m.position, m.velocity = [1.0, 2.0, -3.0], [0.5, -1.0, -0.2]
        m.q = quat_from_euler_zyx(roll, pitch, yaw).tolist()
        m.angular_velocity = [0.1, 0.2, 0.3]
        m.position_variance, m.velocity_variance = [0.01, 0.04, 0.09], [0.001, 0.001, 0.001]
        m.orientation_variance = [1e-4, 1e-4, 1e-4]

        def publish():  # synced stamps: PX4's time is the ROS clock (here the system clock)
            m.timestamp = m.timestamp_sample = time.time_ns() // 1000
            probe.px4_odom_pub.publish(m)
            return probe.snapshot(probe.odom)

        wait_until(publish, 10.0, "odometry from the bridge", period_s=0.02)
        odom = probe.snapshot(probe.odom)[-1]
        assert odometry_frame_error(odom) is None  # the controller's own checks
        est = odometry_to_estimate(odom)
        r_expected = T_ENU_NED @ quat_to_rot(quat_from_euler_zyx(roll, pitch, yaw)) @ T_FRD_FLU
        np.testing.assert_allclose(quat_to_rot(np.array(est.q_wxyz)), r_expected, atol=1e-6)
        np.testing.assert_allclose(est.p_world_m, [2.0, 1.0, 3.0], atol=1e-6)  # 1 m N, 2 m E, 3 m up
        np.testing.assert_allclose(est.v_world_m_s, [-1.0, 0.5, 0.2], atol=1e-6)  # west 1, north 0.5, climb 0.2
        np.testing.assert_allclose(est.w_body_rad_s, [0.1, -0.2, -0.3], atol=1e-6)
        np.testing.assert_allclose(np.diag(np.reshape(odom.pose.covariance, (6, 6)))[:3], [0.04, 0.01, 0.09],
                                   rtol=1e-6)
        # Odometry and fresh commands, but no autopilot answers: the handshake times out, outputs back to NaN.
        for _ in range(3):
            publish()
            cmd_time = time.time()
            probe.answer_thrust_n = MG4  # answers the next odometry
            wait_until(lambda t=cmd_time: probe.answered and probe.answered[-1] / 1e9 > t - 1.0, 5.0, "a command")
        probe.answer_thrust_n = None
        r = probe.call(probe.arm_client)
        assert not r.success and "no acknowledgement" in r.message, r.message
        last = probe.snapshot(probe.status)[-1]
        assert not last.armed
        assert is_nan_output(probe.snapshot(probe.motors)[-1])
    finally:
        bridge.stop()


def test_arm_forward_failsafe_and_disarm_through_the_standin(probe, tmp_path):
    standin = start_node(tmp_path, "btc_dynamics_sim", "px4_standin", "sim_node",
                         {"lockstep": True, "lockstep_timeout_s": 0.1, "publish_markers": False})
    # shutdown_disarm_timeout_s: the bridge's disarm window has to outlast the test's own SIGCONT of the stand-in
    # below, which waits for the probe to see two of the repeated sends. Seen once in CI with the 2 s default: 10
    # sends, no ack, PX4 disarmed afterwards: the likely cause a probe slow to see the sends on a busy machine, so
    # the stand-in resumed after the window had closed (the failure message now says how long it was stopped).
    bridge = start_node(tmp_path, "btc_hardware", "px4_bridge", "px4_bridge",
                        {"use_sim_time": True, "command_source": "thrust", "clock_stall_timeout_s": 5.0,
                         "shutdown_disarm_timeout_s": 4.0})  # the most the parameter allows
    try:
        probe.answer_thrust_n = MG4
        wait_until(lambda: probe.answered, 30.0, "the first odometry answered")
        r = probe.call(probe.arm_client)
        assert r.success, r.message
        assert "switch to offboard: ACCEPTED" in r.message and "arm: ACCEPTED" in r.message, r.message
        wait_until(lambda: any(s.arming_state == VehicleStatus.ARMING_STATE_ARMED
                               and s.nav_state == VehicleStatus.NAVIGATION_STATE_OFFBOARD
                               for s in probe.snapshot(probe.px4_status)), 5.0, "PX4 armed in offboard")
        # Hover: 0.3 s of sim time answered with m g / 4 per rotor.
        wait_until(lambda: probe.answered[-1] >= 300_000_000, 30.0, "0.3 s of hover")
        probe.answer_thrust_n = -MG4
        t_switch = probe.answered[-1]
        wait_until(lambda: probe.answered[-1] >= t_switch + 100_000_000, 30.0, "0.1 s of inverted thrust")
        probe.answer_thrust_n = None  # the controller goes silent: a stale command stream
        status = wait_until(lambda: [s for s in probe.snapshot(probe.status) if s.failsafe], 10.0, "the failsafe")
        assert "no valid motor command" in status[0].reason, status[0].reason
        wait_until(lambda: len(probe.snapshot(probe.rotor)) and ns(probe.snapshot(probe.rotor)[-1].header.stamp)
                   > ns(status[0].header.stamp) + 50_000_000, 10.0, "the plant past the failsafe")

        motors = probe.snapshot(probe.motors)
        forwarded = [m for m in motors if not is_nan_output(m)]
        for m in motors:  # never a non-finite or out-of-range value: all four finite in [-1, 1], or all NaN
            u = motors_ours(m)
            assert (np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0)) or np.all(np.isnan(u)), u
            assert m.reversible_flags == 0b1111 and np.all(np.isnan(np.asarray(m.control)[4:]))
        sent = dict(probe.sent)  # every forwarded output answers a command the probe sent, with its value
        hover = [m for m in forwarded if sent[m.timestamp_sample * 1000] > 0]
        inverted = [m for m in forwarded if sent[m.timestamp_sample * 1000] < 0]
        assert len(hover) >= 10 and len(inverted) >= 5, (len(hover), len(inverted))
        assert all(list(motors_ours(m)) == [f32(U_HOVER)] * 4 for m in hover)
        assert all(list(motors_ours(m)) == [f32(U_INVERTED)] * 4 for m in inverted)
        t_inv = min(t for t, f in sent.items() if f < 0)
        # At the plant: the stand-in's commanded rotor speeds (control * omega_max).
        rotor = probe.snapshot(probe.rotor)
        by_t = {ns(r.header.stamp): np.array(r.commanded_rad_s) for r in rotor}
        hover_cmd = [v for t, v in by_t.items() if 50_000_000 <= t < t_inv]
        inv_cmd = [v for t, v in by_t.items() if t_inv + 20_000_000 <= t <= t_inv + 90_000_000]
        assert hover_cmd and inv_cmd
        np.testing.assert_allclose(hover_cmd, 549.6, atol=0.05)
        np.testing.assert_allclose(inv_cmd, -596.15, atol=0.05)
        heights = [o.pose.pose.position.z for o in probe.snapshot(probe.odom) if ns(o.header.stamp) < t_inv]
        assert max(abs(z - 2.0) for z in heights) < 0.01, "the hover command did not hover"

        # Failsafe latency on the bridge's own stamps (sim time): the last forwarded command answered t_last;
        # the first NaN after it is stamped when the bridge tripped, at the first sample past 100 ms.
        t_last_us = forwarded[-1].timestamp_sample
        nan_after = [m for m in motors if is_nan_output(m) and m.timestamp > t_last_us]
        assert nan_after, "no NaN after the last forwarded command"
        latency_s = (nan_after[0].timestamp - t_last_us) / 1e6
        seen = sorted(ns(o.header.stamp) for o in probe.snapshot(probe.odom))
        first_due = min(t for t in seen if t - t_last_us * 1000 > COMMAND_TIMEOUT_S * 1e9 + 1)
        bound_s = max(first_due / 1e9 - t_last_us / 1e6, COMMAND_TIMEOUT_S + DT_S) + DT_S
        print(f"failsafe: NaN {1000 * latency_s:.1f} ms (sim) after the last command's sample; bound "
              f"{1000 * bound_s:.1f} ms")
        assert COMMAND_TIMEOUT_S - DT_S - 1e-6 < latency_s <= bound_s + 1e-6, latency_s
        assert not [m for m in motors if m.timestamp > nan_after[0].timestamp and not is_nan_output(m)]
        after = [v for t, v in by_t.items() if t > nan_after[0].timestamp * 1000 + DT_S * 1e9]
        assert after and all(np.all(v == 0.0) for v in after), "PX4 did not stop the motors on NaN"

        # Shutdown while PX4 cannot answer (the stand-in stopped): one disarm sample from a process about to exit
        # is lost when the autopilot's reader lags; the bridge repeats it until PX4 acknowledges, then exits.
        def disarms():
            return [c for c in probe.snapshot(probe.commands)
                    if c.command == VehicleCommand.VEHICLE_CMD_COMPONENT_ARM_DISARM and c.param1 == 0.0]

        before = len(disarms())
        os.kill(standin.pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        try:
            bridge.send_signal(signal.SIGINT)
            wait_until(lambda: len(disarms()) >= before + 2, 5.0, "the bridge repeating the unacknowledged disarm")
        finally:
            os.kill(standin.pid, signal.SIGCONT)
            stopped_s = time.monotonic() - t_stop
        assert bridge.wait(10.0) == 0
        wait_until(lambda: probe.snapshot(probe.px4_status)[-1].arming_state == VehicleStatus.ARMING_STATE_DISARMED,
                   10.0, "PX4 disarmed by the bridge's shutdown")
        sends = disarms()[before:]
        confirmations = [c.confirmation for c in sends]  # MAVLink: 0 first, then the retransmissions counted
        assert confirmations[0] == 0 and confirmations == sorted(set(confirmations)), confirmations
        done = re.search(r"shutdown: disarm ACCEPTED after (\d+) send\(s\), (\d+) ms", bridge.output())
        assert done and int(done.group(1)) >= max(2, len(sends)), (f"stand-in stopped {stopped_s:.2f} s\n"
                                                                    + bridge.output()[-600:])
        print(f"shutdown: the disarm acknowledged after {done.group(1)} sends, {done.group(2)} ms")
    finally:
        bridge.stop()
        standin.stop()
