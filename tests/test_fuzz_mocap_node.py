"""Property-based fuzz tests of mocap_node's pose subscriber, over real DDS.

Shared set-up, properties and fault vocabulary: fuzz_support.py. Here: every rejected pose reported with a
reason on mocap_status, no odometry faster than the plausibility gates, none for a rejected pose, a stopped
stream reported stale within stale_timeout_s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from fuzz_support import (
    ANSWER_TIMEOUT_S,
    DT,
    DT_NS,
    FUZZ,
    NS,
    STAMP_FAULTS,
    T0_NS,
    Fault,
    assert_no_python_warning,
    config,
    faults,
    faulty_stamp,
    qos,
    stamp,
)
from geometry_msgs.msg import PoseStamped
from hypothesis import example, given, settings
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from btc_common.odometry import stamp_to_ns

pytestmark = pytest.mark.integration

MOCAP = config("btc_hardware", "mocap_node")
MOCAP_STALE_S = MOCAP["stale_timeout_s"]
MOCAP_MAX_SPEED = MOCAP.get("max_speed_m_s", 20.0)
MOCAP_MAX_RATE = MOCAP.get("max_angular_rate_rad_s", 100.0)
# A sustained relocation (this many consecutive mutually consistent outliers) is re-acquired by design.
MOCAP_REACQUIRE = MOCAP.get("reacquire_frames", 2)
RELOCATIONS = {"jump", "huge_position", "flip_quaternion_sign_jump"}
POSE_TOPIC = "/vrpn_mocap/btc/pose"
V_TRUE = np.array([0.5, -0.2, 0.1])  # the body's straight line, m/s
POSE_FAULTS = {"nan_position", "inf_position", "nan_quaternion", "zero_quaternion", "unnormalised_quaternion",
               "wrong_frame", "jump", "huge_position", "flip_quaternion_sign_jump"} | set(STAMP_FAULTS) | {"stop"}


def pose_msg(t_ns: int, kind: str | None = None, last_ns: int = 0) -> PoseStamped:
    m = PoseStamped()
    m.header.stamp = stamp(t_ns)
    m.header.frame_id = "map"
    p = np.array([1.0, 2.0, 1.5]) + V_TRUE * ((t_ns - T0_NS) / NS)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in p)
    m.pose.orientation.w = 1.0
    q = m.pose.orientation
    if kind in STAMP_FAULTS:
        m.header.stamp = faulty_stamp(kind, t_ns, last_ns)
    elif kind == "nan_position":
        m.pose.position.x = math.nan
    elif kind == "inf_position":
        m.pose.position.z = math.inf
    elif kind == "nan_quaternion":
        q.y = math.nan
    elif kind == "zero_quaternion":
        q.w = 0.0
    elif kind == "unnormalised_quaternion":
        q.w, q.x = 1.0, 1.0
    elif kind == "wrong_frame":
        m.header.frame_id = "odom"
    elif kind == "jump":
        m.pose.position.x += 100.0  # a one-frame 100 m jump: |v| = 2400 m/s without an outlier gate
    elif kind == "huge_position":
        m.pose.position.y = 1e9
    elif kind == "flip_quaternion_sign_jump":
        q.w, q.x = 0.0, 1.0  # 180 deg in one frame: an implied rate of 314 rad/s
    return m


class MocapHarness:
    def __init__(self, ros, proc):
        self.ros, self.proc = ros, proc
        n = ros.node
        self.pub_clock = n.create_publisher(Clock, "/clock", qos(100))
        self.pub_pose = n.create_publisher(PoseStamped, POSE_TOPIC, qos(100))
        self.odoms: list[Odometry] = []
        self.statuses: list[DiagnosticStatus] = []
        n.create_subscription(Odometry, "/btc/odom", self.odoms.append, qos())
        n.create_subscription(DiagnosticStatus, "/btc/mocap_status", self.statuses.append, qos())
        self.k = 0
        self.clock_ns: set[int] = set()
        self.good_ns: set[int] = set()
        self.last_good = 0
        self.good_since_fault = 0

    @property
    def t_ns(self) -> int:
        return T0_NS + self.k * DT_NS

    def answered(self, t: int) -> bool:
        return any(stamp_to_ns(o.header.stamp) == t for o in self.odoms[-5:])

    def tick(self, pose="good") -> int:
        self.k += 1
        t = self.t_ns
        self.clock_ns.add(t)
        self.pub_clock.publish(Clock(clock=stamp(t)))
        if pose == "good":
            self.pub_pose.publish(pose_msg(t))
            self.good_ns.add(t)
            self.last_good = t
            self.good_since_fault += 1
        else:
            self.good_since_fault = 0
            if pose is not None:
                self.pub_pose.publish(pose)
        if self.good_since_fault >= 20:  # re-acquired after any fault: every frame becomes odometry
            self.ros.spin_until(lambda: self.answered(t) or not self.proc.alive(), ANSWER_TIMEOUT_S,
                                f"mocap_node to publish odometry for t = {t / NS:.2f} s")
        else:
            self.ros.spin_for(0.005)  # the estimator is (re)acquiring: pace the 100 Hz stream
        assert self.proc.alive(), self.proc.output()[-3000:]
        return t

    def healthy(self, n: int) -> None:
        for _ in range(n):
            self.tick()
        while self.good_since_fault < 21:
            self.tick()


@pytest.fixture(scope="class")
def mocap(ros_module, launch_node_module):
    proc = launch_node_module("btc_hardware", "mocap_node", parameters={"use_sim_time": True,
                                                                         "pose_topic": POSE_TOPIC})
    h = MocapHarness(ros_module, proc)
    ros_module.spin_until(lambda: h.pub_pose.get_subscription_count() > 0 or not proc.alive(), 60.0,
                          "mocap_node's pose subscription")
    assert proc.alive(), proc.output()
    ros_module.wait_for_subscriber(h.pub_clock, 30.0)
    ros_module.wait_for_publishers("/btc/odom", "/btc/mocap_status")
    h.healthy(30)
    yield h
    proc.stop()  # before the next class: its node must not hear this one


def check_odometry(o: Odometry) -> str | None:
    p = o.pose.pose.position
    v, w = o.twist.twist.linear, o.twist.twist.angular
    q = o.pose.pose.orientation
    vals = np.array([p.x, p.y, p.z, q.w, q.x, q.y, q.z, v.x, v.y, v.z, w.x, w.y, w.z])
    if not np.all(np.isfinite(vals)):
        return f"non-finite odometry {vals.tolist()}"
    if abs(np.linalg.norm(vals[3:7]) - 1.0) > 1e-6:
        return f"non-unit quaternion {vals[3:7].tolist()}"
    if np.linalg.norm(vals[7:10]) > MOCAP_MAX_SPEED * (1 + 1e-9):
        return f"|v| = {np.linalg.norm(vals[7:10]):.1f} m/s beyond the {MOCAP_MAX_SPEED} m/s gate"
    if np.linalg.norm(vals[10:13]) > MOCAP_MAX_RATE * (1 + 1e-9):
        return f"|w| = {np.linalg.norm(vals[10:13]):.1f} rad/s beyond the {MOCAP_MAX_RATE} rad/s gate"
    return None


class TestMocapNodeFuzz:
    @settings(max_examples=10, **FUZZ)
    @given(fault=faults("pose", POSE_FAULTS, 12))
    @example(fault=Fault("pose", "jump", 1))  # found by fuzzing: a one-frame 100 m jump published 2400 m/s
    @example(fault=Fault("pose", "future_huge", 2))  # case 1: two future poses gave odometry stamped +2e6 s
    @example(fault=Fault("pose", "zero_quaternion", 1))  # case 4: reported as "v_world_m_s not finite"
    @example(fault=Fault("pose", "stop", 12))
    # Four frames of a 180 deg attitude jump (fewer than reacquire_frames): the rate gate measured against the
    # last accepted frame, whose gap grows with every rejection, let the fourth one through.
    @example(fault=Fault("pose", "flip_quaternion_sign_jump", 4))
    def test_bad_poses_are_rejected_with_a_reason_and_odometry_stays_plausible(self, mocap, fault):
        h = mocap
        h.healthy(5)
        n_odom, n_status = len(h.odoms), len(h.statuses)
        for i in range(fault.n):
            t = h.t_ns + DT_NS
            h.tick(pose=None if fault.kind == "stop" else pose_msg(t, fault.kind, h.last_good))
            if i == 0 and fault.kind != "stop":  # every rejected pose is reported with its reason (not throttled)
                h.ros.spin_until(lambda: any(s.level == DiagnosticStatus.ERROR and s.message.strip()
                                             for s in h.statuses[n_status:]), ANSWER_TIMEOUT_S,
                                 f"mocap_status reporting the '{fault.kind}' pose")
        if fault.kind == "stop" and fault.n * DT > 1.5 * MOCAP_STALE_S + 2 * DT:
            # The watchdog runs every stale_timeout_s / 2 of node time: the clock has passed the timeout by
            # more than that, so the report must come before the stream resumes.
            h.ros.spin_until(lambda: any(s.level == DiagnosticStatus.ERROR and "stale" in s.message
                                         for s in h.statuses[n_status:]), 5.0,
                             f"mocap_status reporting the stream stale after {fault.n} missing frames")
        h.healthy(25)
        assert h.answered(h.t_ns)

        bad = [(o.header.stamp.sec, why) for o in h.odoms[n_odom:] if (why := check_odometry(o))]
        assert not bad, bad[:3]
        stamps = {stamp_to_ns(o.header.stamp) for o in h.odoms[n_odom:]}
        if not (fault.kind in RELOCATIONS and fault.n >= MOCAP_REACQUIRE):
            assert stamps <= h.good_ns, f"odometry for a rejected '{fault.kind}' pose: {sorted(stamps - h.good_ns)}"
        new_status = h.statuses[n_status:]
        errors = [s for s in new_status if s.level == DiagnosticStatus.ERROR and s.message.strip()]
        if fault.kind != "stop":  # every rejected pose is reported with its reason (mocap_node's docstring)
            assert errors, f"'{fault.kind}' pose not reported on mocap_status: {[s.message for s in new_status][:5]}"
        assert_no_python_warning(h.proc)
