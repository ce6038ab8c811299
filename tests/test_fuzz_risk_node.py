"""Property-based fuzz tests of risk_node's subscribers (odom, controller_state), over real DDS.

Shared set-up, properties and fault vocabulary: fuzz_support.py. Here: every published risk is finite, a
probability, stamped at a time the clock reached and never for a rejected sample; the risk comes back after a
healthy tail.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from fuzz_support import (
    ANSWER_TIMEOUT_S,
    DT_NS,
    FUZZ,
    NS,
    SILENT,
    STAMP_FAULTS,
    T0_NS,
    THROTTLE_S,
    Fault,
    LogCursor,
    assert_no_python_warning,
    config,
    faults,
    faulty_stamp,
    odom_msg,
    qos,
    stamp,
)
from hypothesis import example, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from btc_common.odometry import stamp_to_ns
from btc_msgs.msg import ControllerState, RiskEstimate

pytestmark = pytest.mark.integration

RISK = config("btc_frontend", "risk_node")
WINDOW = 100  # samples of the shipped model's window (model config window_steps)
RISK_ODOM_FAULTS = {"nan_position", "inf_position", "nan_quaternion", "zero_quaternion", "huge_position",
                    "below_envelope", "wrong_frame"} | set(STAMP_FAULTS) | {"drop"}
RISK_STATE_FAULTS = {"nan_disturbance", "inf_disturbance", "huge_disturbance", "bad_eta"} | set(STAMP_FAULTS) \
    | {"drop"}


def risk_odom(t_ns: int, kind: str | None = None, last_ns: int = 0) -> Odometry:
    o = odom_msg(t_ns)
    # A gentle motion, so the window is not constant.
    o.pose.pose.position.x = 0.1 * math.sin(t_ns / NS)
    if kind in STAMP_FAULTS:
        o.header.stamp = faulty_stamp(kind, t_ns, last_ns)
    elif kind == "nan_quaternion":
        o.pose.pose.orientation.x = math.nan
    elif kind == "zero_quaternion":
        o.pose.pose.orientation.w = 0.0
    elif kind == "wrong_frame":
        o.header.frame_id = "odom"
    elif kind == "nan_position":
        o.pose.pose.position.z = math.nan
    elif kind == "inf_position":
        o.pose.pose.position.x = math.inf
    elif kind == "huge_position":
        o.pose.pose.position.x = 1e9
    elif kind == "below_envelope":
        o.pose.pose.position.z = -1e6
    return o


def risk_state(t_ns: int, kind: str | None = None, last_ns: int = 0) -> ControllerState:
    s = ControllerState()
    s.header.stamp = stamp(t_ns)
    s.header.frame_id = "map"
    s.disturbance_x, s.disturbance_y, s.disturbance_z = 0.2 * math.sin(t_ns / NS), -0.1, 0.05
    s.eta = 1
    if kind in STAMP_FAULTS:
        s.header.stamp = faulty_stamp(kind, t_ns, last_ns)
    elif kind == "nan_disturbance":
        s.disturbance_y = math.nan
    elif kind == "inf_disturbance":
        s.disturbance_z = -math.inf
    elif kind == "huge_disturbance":
        s.disturbance_x = 1e12
    elif kind == "bad_eta":
        s.eta = 5
    return s


class RiskHarness:
    def __init__(self, ros, proc):
        self.ros, self.proc, self.log = ros, proc, LogCursor(proc)
        n = ros.node
        self.pub_clock = n.create_publisher(Clock, "/clock", qos(100))
        self.pub_odom = n.create_publisher(Odometry, "/btc/odom", qos())
        self.pub_state = n.create_publisher(ControllerState, "/btc/controller_state", qos())
        self.risks: list[RiskEstimate] = []
        n.create_subscription(RiskEstimate, "/btc/risk", self.risks.append, qos())
        self.k = 0
        self.clock_ns: set[int] = set()
        self.good_since_fault = 0
        self.faults_processed = -math.inf
        self.last_good = 0

    @property
    def t_ns(self) -> int:
        return T0_NS + self.k * DT_NS

    def answered(self, t: int) -> bool:
        return any(stamp_to_ns(r.header.stamp) == t for r in self.risks[-5:])

    def tick(self, odom="good", state="good", wait: bool = True) -> int:
        self.k += 1
        t = self.t_ns
        self.clock_ns.add(t)
        self.pub_clock.publish(Clock(clock=stamp(t)))
        for pub, msg, good_msg in ((self.pub_odom, odom, risk_odom), (self.pub_state, state, risk_state)):
            if msg == "good":
                pub.publish(good_msg(t))
            elif msg is not None:
                pub.publish(msg)
        good = odom == "good" and state == "good"
        self.good_since_fault = self.good_since_fault + 1 if good else 0
        if good:
            self.last_good = t
        if wait and self.good_since_fault >= WINDOW + 10:  # the window is full whatever the node did with a fault
            self.ros.spin_until(lambda: self.answered(t) or not self.proc.alive(), ANSWER_TIMEOUT_S,
                                f"risk_node to answer t = {t / NS:.2f} s")
        else:
            self.ros.spin_for(0.002)  # the window is filling: nothing to wait for, pace the stream
        assert self.proc.alive(), self.proc.output()[-3000:]
        return t

    def healthy(self, min_ticks: int) -> None:
        for _ in range(min_ticks):
            self.tick()
        while self.good_since_fault < WINDOW + 11 or time.monotonic() < self.faults_processed + THROTTLE_S:
            self.tick()


@pytest.fixture(scope="class")
def risk(ros_module, launch_node_module):
    proc = launch_node_module("btc_frontend", "risk_node", parameters={"use_sim_time": True})
    h = RiskHarness(ros_module, proc)
    ros_module.spin_until(lambda: h.pub_odom.get_subscription_count() > 0 or not proc.alive(), 60.0,
                          "risk_node's odometry subscription")
    assert proc.alive(), proc.output()
    ros_module.wait_for_subscriber(h.pub_state, 30.0)
    ros_module.wait_for_subscriber(h.pub_clock, 30.0)
    ros_module.wait_for_publishers("/btc/risk")
    # Until the first risk: samples reaching a reader before it matched our writer are dropped by DDS (the
    # writer cannot see that), so only an answer shows that the window is full.
    for _ in range(20 * WINDOW):
        if h.risks:
            break
        h.tick(wait=False)
    assert h.risks, "risk_node never published a risk"
    h.good_since_fault = WINDOW + 10
    h.healthy(1)
    h.faults_processed = time.monotonic()  # whatever start-up logged is behind the throttle from here on
    yield h
    proc.stop()  # before the next class: its node must not hear this one


class TestRiskNodeFuzz:
    @settings(max_examples=6, **FUZZ)
    @given(fault=st.one_of(faults("odom", RISK_ODOM_FAULTS, 8), faults("controller_state", RISK_STATE_FAULTS, 8)))
    @example(fault=Fault("odom", "future_huge", 1))  # a future stamp, for risk_node
    @example(fault=Fault("controller_state", "future_10s", 1))
    @example(fault=Fault("odom", "huge_position", 1))  # case 4: position 1e9 gave a risk of 0.73 and an overflow
    @example(fault=Fault("controller_state", "nan_disturbance", 3))
    def test_bad_input_is_rejected_and_the_risk_comes_back(self, risk, fault):
        h = risk
        h.healthy(1)
        h.log.mark()
        n0 = len(h.risks)
        fault_ticks = []
        for i in range(fault.n):
            t = h.t_ns + DT_NS
            fault_ticks.append(t)
            if fault.topic == "odom":
                h.tick(odom=None if fault.kind == "drop" else risk_odom(t, fault.kind, h.last_good))
            else:
                h.tick(state=None if fault.kind == "drop" else risk_state(t, fault.kind, h.last_good))
            if i == 0 and fault.kind not in SILENT:
                h.log.wait_for(r"\[WARN\].*risk_node.*: \S")  # the first bad sample is logged with its reason
        h.tick()
        h.faults_processed = time.monotonic()  # processed in order: the node has handled the faults
        h.healthy(WINDOW + 11)
        assert h.answered(h.t_ns), "risk_node did not answer the healthy tail"

        new = h.risks[n0:]
        p = np.array([r.probability for r in new], dtype=float)
        assert np.all(np.isfinite(p)) and np.all((p >= 0) & (p <= 1)), p[~((p >= 0) & (p <= 1))]
        stamps = {stamp_to_ns(r.header.stamp) for r in new}
        assert stamps <= h.clock_ns, f"risk stamped where the clock never was: {sorted(stamps - h.clock_ns)[:3]}"
        if fault.kind not in SILENT and fault.kind not in ("huge_position", "below_envelope", "huge_disturbance"):
            assert not stamps & set(fault_ticks), "a risk was published for a rejected sample"
        assert_no_python_warning(h.proc)
