"""Property-based fuzz tests of sim_node's subscribers (motor_cmd, impulse), over real DDS.

Shared set-up, properties and fault vocabulary: fuzz_support.py. Here: bad commands and impulses are rejected
with a reason and never reach the plant; every rotor command and speed stays finite and within omega_max, every
external wrench finite and bounded; a future-stamped command locks nothing out.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time as TimeMsg
from fuzz_support import (
    ANSWER_TIMEOUT_S,
    FUTURE,
    FUZZ,
    HOVER,
    NS,
    OMEGA_MAX,
    STAMP_FAULTS,
    THROTTLE_S,
    Fault,
    LogCursor,
    assert_no_python_warning,
    faults,
    qos,
    stamp,
)
from geometry_msgs.msg import WrenchStamped
from hypothesis import example, given, settings
from hypothesis import strategies as st
from rosgraph_msgs.msg import Clock

from btc_common.odometry import stamp_to_ns
from btc_msgs.msg import Impulse, MotorCommands, RotorState

pytestmark = pytest.mark.integration

MAX_IMPULSE_FORCE_N = 1000.0  # btc_dynamics_sim.sim_inputs.MAX_IMPULSE_FORCE_N
CMD_FAULTS = {"nan", "inf", "beyond_omega_max", "huge", "reverse_beyond"} | set(STAMP_FAULTS)
IMPULSE_FAULTS = {"nan_force", "inf_point", "huge_force", "off_airframe", "zero_duration", "negative_duration",
                  "nan_duration", "start_past", "start_zero", "start_future_huge"}
IMPULSE_VALID = {"start_past", "start_zero", "start_future_huge"}  # valid impulses, odd start stamps


class SimHarness:
    def __init__(self, ros, proc):
        self.ros, self.proc, self.log = ros, proc, LogCursor(proc)
        n = ros.node
        self.pub_cmd = n.create_publisher(MotorCommands, "/btc/motor_cmd", qos(100))
        self.pub_impulse = n.create_publisher(Impulse, "/btc/impulse", qos(10))
        self.rotor: list[RotorState] = []
        self.wrench: list[WrenchStamped] = []
        self.clock: list[int] = []
        n.create_subscription(RotorState, "/btc/rotor_state", self.rotor.append, qos())
        n.create_subscription(WrenchStamped, "/btc/ext_wrench", self.wrench.append, qos())
        n.create_subscription(Clock, "/clock", lambda m: self.clock.append(stamp_to_ns(m.clock)), qos(100))
        self.last_cmd_ns = 0
        self.faults_processed = -math.inf
        self.example = 0

    def next_step(self) -> int:
        """Sim time of the next state the sim publishes (waits for it: the sim owns the clock)."""
        n = len(self.clock)
        self.ros.spin_until(lambda: len(self.clock) > n or not self.proc.alive(), ANSWER_TIMEOUT_S, "/clock")
        assert self.proc.alive(), self.proc.output()[-3000:]
        return self.clock[-1]

    def command(self, w, t_ns: int | None = None) -> MotorCommands:
        c = MotorCommands()
        t = self.clock[-1] if t_ns is None else t_ns
        c.header.stamp = stamp(t) if t >= 0 else TimeMsg(sec=t // NS, nanosec=t % NS)
        c.header.frame_id = "base_link"
        c.rotor_speed_rad_s = [float(x) for x in w]
        return c

    def until_commanded(self, w: np.ndarray, what: str) -> None:
        """Send the valid command ``w`` every sim step until the sim's rotor_state reports it accepted."""
        deadline = time.monotonic() + ANSWER_TIMEOUT_S
        while not (self.rotor and np.allclose(self.rotor[-1].commanded_rad_s, w, rtol=0, atol=1e-9)):
            assert time.monotonic() < deadline, f"sim_node never accepted {what} {w.tolist()}: " + \
                f"commanded {list(self.rotor[-1].commanded_rad_s)}\n" + self.proc.output()[-2000:]
            t = self.next_step()
            self.pub_cmd.publish(self.command(w, t))
            self.last_cmd_ns = t


def impulse_msg(kind: str, now_ns: int) -> Impulse:
    m = Impulse()
    m.force_world_n.x, m.point_body_m.x, m.duration_s = 1.0, 0.05, 0.02
    m.start = stamp(0)
    if kind == "nan_force":
        m.force_world_n.y = math.nan
    elif kind == "inf_point":
        m.point_body_m.z = math.inf
    elif kind == "huge_force":
        m.force_world_n.z = 1e6
    elif kind == "off_airframe":
        m.point_body_m.x = 2.0
    elif kind == "zero_duration":
        m.duration_s = 0.0
    elif kind == "negative_duration":
        m.duration_s = -1.0
    elif kind == "nan_duration":
        m.duration_s = math.nan
    elif kind == "start_past":
        m.start = stamp(max(0, now_ns - NS))
    elif kind == "start_future_huge":
        m.start = stamp(now_ns + 1_000_000 * NS)
    return m


@pytest.fixture(scope="class")
def sim(ros_module, launch_node_module):
    proc = launch_node_module("btc_dynamics_sim", "sim_node", parameters={"lockstep": False})
    h = SimHarness(ros_module, proc)
    ros_module.spin_until(lambda: h.pub_cmd.get_subscription_count() > 0 or not proc.alive(), 60.0,
                          "sim_node's motor_cmd subscription")
    ros_module.wait_for_subscriber(h.pub_impulse, 30.0)
    ros_module.wait_for_publishers("/btc/rotor_state", "/clock")
    h.until_commanded(np.full(4, HOVER), "the hover command")
    h.faults_processed = time.monotonic()  # whatever start-up logged is behind the throttle from here on
    yield h
    proc.stop()  # before the next class: its node must not hear this one


class TestSimNodeFuzz:
    @settings(max_examples=6, **FUZZ)
    @given(fault=st.one_of(faults("motor_cmd", CMD_FAULTS, 5), faults("impulse", IMPULSE_FAULTS, 2)))
    @example(fault=Fault("motor_cmd", "nan", 3))
    @example(fault=Fault("impulse", "huge_force", 1))
    @example(fault=Fault("motor_cmd", "future_huge", 1))  # one future command must not lock the plant's input
    def test_bad_commands_and_impulses_never_reach_the_plant(self, sim, fault):
        h = sim
        h.example += 1
        n_rotor, n_wrench = len(h.rotor), len(h.wrench)
        w_before = HOVER + 0.25 * (h.example % 8)
        h.until_commanded(np.full(4, w_before), "the command before the fault")
        while time.monotonic() < h.faults_processed + THROTTLE_S:  # the rejection reason is throttled (wall)
            t = h.next_step()
            h.pub_cmd.publish(h.command(np.full(4, w_before), t))
            h.last_cmd_ns = t
        h.log.mark()
        w_bad = np.full(4, HOVER - 7.0)  # valid values, for the stamp faults
        for i in range(fault.n):
            t = h.next_step()
            if fault.topic == "motor_cmd":
                values = {"nan": [math.nan, HOVER, HOVER, HOVER], "inf": [HOVER, math.inf, HOVER, HOVER],
                          "beyond_omega_max": [1.5 * OMEGA_MAX] * 4, "huge": [1e300] * 4,
                          "reverse_beyond": [-2 * OMEGA_MAX] * 4}.get(fault.kind, w_bad)
                c = h.command(values, STAMP_FAULTS[fault.kind](t, h.last_cmd_ns) if fault.kind in STAMP_FAULTS else t)
                if fault.kind == "duplicate":
                    c.rotor_speed_rad_s = [float(w_before)] * 4  # a re-publication of the last command
                h.pub_cmd.publish(c)
            else:
                h.pub_impulse.publish(impulse_msg(fault.kind, t))
            if i == 0 and fault.topic == "motor_cmd" and fault.kind != "duplicate":
                # Logged with its reason; the command input keeps only the latest sample: wait until judged.
                h.log.wait_for(r"motor command rejected.*: \S")
            if fault.topic == "impulse" and fault.kind not in IMPULSE_VALID:
                h.log.wait_for(r"impulse rejected: \S")  # every one (not throttled)
                h.log.mark()
        w_after = np.full(4, w_before + 0.125)
        h.until_commanded(w_after, "a valid command after the fault")
        h.faults_processed = time.monotonic()

        for r in h.rotor[n_rotor:]:
            for arr in (np.array(r.commanded_rad_s), np.array(r.rotor_speed_rad_s)):
                assert np.all(np.isfinite(arr)) and np.all(np.abs(arr) <= OMEGA_MAX * (1 + 1e-9)), arr
            if fault.kind in FUTURE:
                assert not np.allclose(r.commanded_rad_s, w_bad), "a future-stamped command was applied"
        for w in h.wrench[n_wrench:]:
            f = np.array([w.wrench.force.x, w.wrench.force.y, w.wrench.force.z])
            m = np.array([w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z])
            assert np.all(np.isfinite(f)) and np.all(np.isfinite(m)) and np.linalg.norm(f) <= MAX_IMPULSE_FORCE_N
        assert_no_python_warning(h.proc)

    def test_bytes_that_are_not_a_command_are_dropped_and_the_next_command_flies(self, sim):
        """motor_cmd is read as CDR bytes (btc_common.wire): truncated or random payloads are dropped with a
        warning, the plant keeps its last valid command, and the next valid command is taken."""
        from rclpy.serialization import serialize_message

        h = sim
        w_valid = np.full(4, HOVER + 1.5)
        h.until_commanded(w_valid, "a valid command")
        good = serialize_message(h.command(np.full(4, HOVER - 50.0), h.next_step()))
        for payload in (good[:30], good[:-4], bytes(range(200)), b"\x00\x01\x00\x00"):
            h.pub_cmd.publish(payload)
        h.ros.spin_until(lambda: "bytes are not a btc_msgs/msg/MotorCommands" in h.proc.output()
                         or not h.proc.alive(), ANSWER_TIMEOUT_S, "the bad payloads to be dropped")
        assert h.proc.alive(), h.proc.output()[-3000:]
        n = len(h.rotor)
        h.next_step()
        h.ros.spin_until(lambda: len(h.rotor) > n, ANSWER_TIMEOUT_S, "a rotor state after them")
        assert np.allclose(h.rotor[-1].commanded_rad_s, w_valid, rtol=0, atol=1e-9)  # none reached the plant
        h.until_commanded(np.full(4, HOVER), "the hover command after the bad payloads")
