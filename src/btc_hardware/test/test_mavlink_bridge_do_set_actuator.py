"""mavlink_bridge sending COMMAND_LONG MAV_CMD_DO_SET_ACTUATOR from thrust commands (through the inverse thrust
curve), with ODOMETRY in, against a real pymavlink vehicle process on loopback UDP, commands over real DDS.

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

from mavlink_bridge_support import COMMAND_TIMEOUT_S, FAILSAFE_MARGIN_S, quat_of, vec_of  # noqa: E402
from mavlink_helpers import BridgeProbe, MavlinkPeer, motor_command, start_bridge, wait_until  # noqa: E402

from btc_common.rotations import quat_to_rot  # noqa: E402
from btc_common.vehicle import load_vehicle_params  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]

MAV_CMD_DO_SET_ACTUATOR = 187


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
