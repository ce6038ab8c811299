"""What the mavlink_bridge integration tests share: the command timeout under test and the readers of the peer's log.

The tests: test_mavlink_bridge_default.py (SET_ACTUATOR_CONTROL_TARGET, heartbeat, telemetry),
test_mavlink_bridge_do_set_actuator.py (COMMAND_LONG MAV_CMD_DO_SET_ACTUATOR, thrust commands, ODOMETRY in),
test_mavlink_bridge_signing.py (MAVLink 2 signing, the vehicle peer, the key parameter).
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))  # the mavlink_* helpers next to this file

from mavlink_helpers import MavlinkPeer  # noqa: E402

# command_timeout_s of the bridges under test. A test publisher starved for longer than the timeout trips the
# (correct) failsafe mid-stream; 0.25 s leaves it room on a loaded machine. The latency at the package default
# (0.1 s) is measured by bench/bench_mavlink.py.
COMMAND_TIMEOUT_S = 0.25
FAILSAFE_MARGIN_S = 1.0  # failsafe latency bound: command_timeout_s + this (CPU load delays the bridge's timer)


def quat_of(msg_q) -> np.ndarray:
    return np.array([msg_q.w, msg_q.x, msg_q.y, msg_q.z])


def vec_of(msg_v) -> np.ndarray:
    return np.array([msg_v.x, msg_v.y, msg_v.z])


def actuator_targets(peer: MavlinkPeer, since: float = -math.inf) -> list[dict]:
    return peer.from_bridge("SET_ACTUATOR_CONTROL_TARGET", since)


def is_disarmed(r: dict) -> bool:
    return all(math.isnan(c) for c in r["fields"]["controls"][:4])


def forwarded_outputs(peer: MavlinkPeer) -> list[dict]:
    return [r for r in actuator_targets(peer) if not is_disarmed(r)]
