"""btc_common.wire: rosbags' CDR on the per-tick topics reads and writes exactly what rclpy does."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock

from btc_common.odometry import estimate_to_odometry
from btc_common.types import StateEstimate
from btc_common.wire import (
    CLOCK,
    CONTROLLER_STATE,
    MOTOR_COMMANDS,
    ODOMETRY,
    RISK_ESTIMATE,
    Decoder,
    WireError,
    decode,
    encode,
    new_message,
)
from btc_msgs.msg import ControllerState, MotorCommands, RiskEstimate

TYPES = [(ODOMETRY, Odometry), (CLOCK, Clock), (MOTOR_COMMANDS, MotorCommands),
         (CONTROLLER_STATE, ControllerState), (RISK_ESTIMATE, RiskEstimate)]


def filled_controller_state() -> ControllerState:
    s = ControllerState()
    s.header.stamp.sec, s.header.stamp.nanosec, s.header.frame_id = 12, 340_000_000, "map"
    s.mode, s.mode_cause, s.eta, s.chart = ControllerState.FLIP, "learned risk 0.95 >= 0.8", -1, 1
    s.disturbance_x, s.disturbance_y, s.disturbance_z = 1.5, -2.25, 1e-300
    s.risk, s.risk_from_rule = float("nan"), True
    s.attitude_ref.w, s.attitude_ref.z = 0.0, 1.0
    s.collective_thrust_n, s.step_time_s, s.mpc_ok = -12.5, 2.1e-4, True
    return s


@pytest.mark.parametrize("msgtype, cls", TYPES, ids=[t for t, _ in TYPES])
def test_a_new_message_encodes_to_the_rclpy_default_but_for_the_quaternion_default(msgtype, cls):
    """Every field at 0 / '' / False; rosbags' definitions carry no .msg defaults (Quaternion w = 1), so a
    publisher sets every field (the nodes do, every tick)."""
    got = deserialize_message(encode(new_message(msgtype), msgtype), cls)
    want = cls()
    if msgtype == ODOMETRY:
        want.pose.pose.orientation.w = 0.0
    if msgtype == CONTROLLER_STATE:
        want.attitude_ref.w = 0.0
    assert got == want


def test_bytes_round_trip_through_rclpy_both_ways():
    est = StateEstimate(3.25, (1.0, -2.0, 3.5), (0.4, -0.3, 1.2), (0.9, 0.1, -0.3, 0.3), (0.5, -1.5, 2.5))
    odom = estimate_to_odometry(est, pose_covariance=np.arange(36.0))
    raw = serialize_message(odom)
    back = decode(raw, ODOMETRY)
    assert deserialize_message(encode(back, ODOMETRY), Odometry) == odom
    state = filled_controller_state()
    mine = decode(serialize_message(state), CONTROLLER_STATE)
    assert mine.mode_cause == state.mode_cause and mine.eta == -1 and math.isnan(mine.risk)
    assert deserialize_message(encode(mine, CONTROLLER_STATE), ControllerState).mode_cause == state.mode_cause
    again = deserialize_message(encode(mine, CONTROLLER_STATE), ControllerState)
    assert math.isnan(again.risk) and again.disturbance_z == 1e-300 and again.collective_thrust_n == -12.5


def test_what_rclpy_and_wire_encode_differs_only_in_padding():
    """Fast DDS leaves its alignment padding uninitialised; rosbags zeroes it: same length, same fields."""
    odom = estimate_to_odometry(StateEstimate(1.0, (0, 0, 1), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)))
    a, b = serialize_message(odom), encode(decode(serialize_message(odom), ODOMETRY), ODOMETRY)
    assert len(a) == len(b)
    assert sum(x != y for x, y in zip(a, b, strict=True)) <= 8


@pytest.mark.parametrize("payload", [b"", b"\x00\x01\x00\x00", b"\x00\x01\x00\x00" + b"\xff" * 30,
                                     bytes(range(256))], ids=["empty", "header only", "huge string", "noise"])
def test_bytes_that_are_not_the_message_raise_wire_error_and_the_decoder_counts_them(payload):
    with pytest.raises(WireError, match="not a nav_msgs/msg/Odometry"):
        decode(payload, ODOMETRY)
    said = []
    dec = Decoder(ODOMETRY, said.append)
    assert dec(payload) is None and dec.rejected == 1 and "dropped (1 so far)" in said[0]
    good = serialize_message(Odometry())
    assert dec(good) is not None and dec.rejected == 1
    assert dec(good[:-20]) is None and dec.rejected == 2


def test_into_hands_decoded_messages_on_and_drops_the_rest():
    got, said = [], []
    take = Decoder(RISK_ESTIMATE, said.append).into(got.append)
    r = RiskEstimate()
    r.probability, r.model_name = 0.25, "gru"
    take(serialize_message(r))
    take(b"\x00\x01\x00\x00")
    assert len(got) == 1 and got[0].probability == 0.25 and got[0].model_name == "gru" and len(said) == 1


def test_a_new_message_with_sequences_encodes_to_the_rclpy_default():
    """Sequences (of numbers, strings, messages) start empty, as rclpy's."""
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import MarkerArray

    for msgtype, cls in (("sensor_msgs/msg/JointState", JointState), ("visualization_msgs/msg/MarkerArray",
                                                                       MarkerArray)):
        assert deserialize_message(encode(new_message(msgtype), msgtype), cls) == cls()
