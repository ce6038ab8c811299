"""Property-based fuzz tests of controller_node's subscribers (odom, risk, setpoint), over real DDS.

Shared set-up, properties and fault vocabulary: fuzz_support.py. Here: FAILSAFE within
supervisor.odom_timeout_s of the last usable odometry, DEGRADED within supervisor.risk_timeout_s of the last
usable risk (sim time), no FAILSAFE / DEGRADED for gaps shorter than those, NOMINAL again after a healthy tail;
FAILSAFE still published when /clock stops (node.steady_odom_timeout_s of steady time).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from fuzz_support import (
    ANSWER_TIMEOUT_S,
    DT,
    DT_NS,
    FUTURE,
    FUZZ,
    NS,
    OMEGA_MAX,
    SETPOINT,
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
from geometry_msgs.msg import PoseStamped
from hypothesis import example, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from btc_common.odometry import stamp_to_ns
from btc_msgs.msg import ControllerState, MotorCommands, RiskEstimate

pytestmark = pytest.mark.integration

CTRL = config("btc_controller", "controller_node")
ODOM_TIMEOUT_S = CTRL["supervisor.odom_timeout_s"]
RISK_TIMEOUT_S = CTRL["supervisor.risk_timeout_s"]
RISK_RESTORE_S = CTRL.get("supervisor.risk_restore_hold_s", 0.0)
FAILSAFE_RECOVER_S = CTRL["supervisor.failsafe_recover_hold_s"]
TAIL_RISK = 0.0625  # the healthy risk stream's value (exact in float32)

ODOM_VALUE_FAULTS = {"nan_position", "inf_velocity", "nan_quaternion", "zero_quaternion", "unnormalised_quaternion",
                     "nan_rate", "wrong_frame", "wrong_child_frame"}
ODOM_FAULTS = ODOM_VALUE_FAULTS | set(STAMP_FAULTS) | {"drop", "huge_position"}
RISK_VALUE_FAULTS = {"nan", "inf", "negative_probability", "above_one", "huge"}
RISK_FAULTS = RISK_VALUE_FAULTS | set(STAMP_FAULTS) | {"drop"}
SETPOINT_FAULTS = {"nan", "inf", "huge", "outside_box", "below_floor", "wrong_frame", "zero_quaternion",
                   "unnormalised_quaternion", "future_small", "future_10s", "future_huge"}


def risk_msg(t_ns: int, p: float = TAIL_RISK, kind: str | None = None, last_ns: int = 0) -> RiskEstimate:
    r = RiskEstimate()
    r.header.stamp = stamp(t_ns)
    r.header.frame_id = "map"
    r.probability = p
    r.model_name = "fuzz"
    if kind in STAMP_FAULTS:
        r.header.stamp = faulty_stamp(kind, t_ns, last_ns)
        r.probability = 0.25  # valid, and below risk_enter: only the stamp is wrong
    elif kind is not None:
        r.probability = {"nan": math.nan, "inf": math.inf, "negative_probability": -0.5, "above_one": 1.5,
                         "huge": 1e30}[kind]
    return r


def setpoint_msg(t_ns: int, kind: str | None = None) -> PoseStamped:
    sp = PoseStamped()
    sp.header.stamp = stamp(t_ns)
    sp.header.frame_id = "map"
    sp.pose.position.x, sp.pose.position.y, sp.pose.position.z = SETPOINT
    sp.pose.orientation.w = 1.0
    p, q = sp.pose.position, sp.pose.orientation
    if kind in FUTURE:
        sp.header.stamp = faulty_stamp(kind, t_ns, t_ns)
        p.x, p.y, p.z = 1.0, -1.0, 3.0  # a plausible point: only the stamp is wrong
    elif kind == "nan":
        p.z = math.nan
    elif kind == "inf":
        p.x = -math.inf
    elif kind == "huge":
        p.x = 1e300
    elif kind == "outside_box":
        p.x = 1e4
    elif kind == "below_floor":
        p.z = -5.0
    elif kind == "wrong_frame":
        sp.header.frame_id = "base_link"
        p.x = 1.0
    elif kind == "zero_quaternion":
        q.w = 0.0
    elif kind == "unnormalised_quaternion":
        q.w, q.z = 3.0, 4.0
    return sp


class ControllerHarness:
    def __init__(self, ros, proc):
        self.ros, self.proc, self.log = ros, proc, LogCursor(proc)
        n = ros.node
        self.pub_clock = n.create_publisher(Clock, "/clock", qos(100))
        self.pub_odom = n.create_publisher(Odometry, "/btc/odom", qos(100))
        self.pub_risk = n.create_publisher(RiskEstimate, "/btc/risk", qos(100))
        self.pub_setpoint = n.create_publisher(PoseStamped, "/btc/setpoint", qos(10))
        self.cmds: list[tuple[int, MotorCommands]] = []
        self.states: list[tuple[int, ControllerState]] = []
        self.invalid_cmds: list[MotorCommands] = []
        n.create_subscription(MotorCommands, "/btc/motor_cmd", self.on_cmd, qos())
        n.create_subscription(ControllerState, "/btc/controller_state",
                              lambda m: self.states.append((stamp_to_ns(m.header.stamp), m)), qos())
        self.k = 0
        self.clock_ns: set[int] = set()
        self.last_good_odom = self.last_good_risk = 0
        self.faults_processed = -math.inf

    def on_cmd(self, m: MotorCommands) -> None:
        self.cmds.append((stamp_to_ns(m.header.stamp), m))
        w, u = np.array(m.rotor_speed_rad_s), np.array(m.normalized)
        if not (np.all(np.isfinite(w)) and np.all(np.abs(w) <= OMEGA_MAX * (1 + 1e-9)) and np.all(np.isfinite(u))
                and np.all(np.abs(u) <= 1.0) and np.all(np.isfinite(m.thrust_n))):
            self.invalid_cmds.append(m)

    @property
    def t_ns(self) -> int:
        return T0_NS + self.k * DT_NS

    def tick(self, odom="good", risk="good", setpoint=None, wait=True) -> int:
        """One 100 Hz step: /clock, then odometry, risk (and a setpoint); wait for the answer to good odometry."""
        self.k += 1
        t = self.t_ns
        self.clock_ns.add(t)
        self.pub_clock.publish(Clock(clock=stamp(t)))
        if odom == "good":
            self.pub_odom.publish(odom_msg(t))
            self.last_good_odom = t
        elif odom is not None:
            self.pub_odom.publish(odom)
        if risk == "good":
            self.pub_risk.publish(risk_msg(t))
            self.last_good_risk = t
        elif risk is not None:
            self.pub_risk.publish(risk)
        if setpoint is not None:
            self.pub_setpoint.publish(setpoint)
        if wait and odom == "good":
            n0 = len(self.cmds)
            # The answer is the command for this odometry, or for the previous tick when the watchdog ticked first.
            self.ros.spin_until(lambda: any(s >= t - DT_NS for s, _ in self.cmds[n0:]) or not self.proc.alive(),
                                ANSWER_TIMEOUT_S, f"controller_node to answer odometry t = {t / NS:.2f} s")
        else:
            self.ros.spin_for(DT)  # a 100 Hz stream without a valid sample: nothing to wait for, real-time pace
        assert self.proc.alive(), self.proc.output()[-3000:]
        return t

    def mode_at_end(self) -> ControllerState:
        t = self.t_ns
        self.ros.spin_until(lambda: any(s >= t - DT_NS for s, _ in self.states), ANSWER_TIMEOUT_S,
                            "the controller state of the last tick")
        return self.states[-1][1]

    def healthy_until_nominal(self, min_ticks: int) -> None:
        """Healthy ticks: at least min_ticks, THROTTLE_S after the last faults, and until the mode is NOMINAL."""
        for _ in range(min_ticks):
            self.tick()
        while time.monotonic() < self.faults_processed + THROTTLE_S:
            self.tick()
        for _ in range(int(5.0 / DT)):
            if self.mode_at_end().mode == ControllerState.NOMINAL:
                return
            self.tick()
        raise AssertionError(f"controller_node not NOMINAL after 5 s of healthy input: {self.states[-1][1]}")


@pytest.fixture(scope="class")
def controller(ros_module, launch_node_module):
    proc = launch_node_module("btc_controller", "controller_node", parameters={"use_sim_time": True})
    h = ControllerHarness(ros_module, proc)
    ros_module.spin_until(lambda: h.pub_odom.get_subscription_count() > 0 or not proc.alive(), 60.0,
                          "controller_node's odometry subscription")
    for pub in (h.pub_clock, h.pub_risk, h.pub_setpoint):
        ros_module.wait_for_subscriber(pub, 30.0)
    ros_module.wait_for_publishers("/btc/motor_cmd", "/btc/controller_state")
    # Start-up: /clock and odometry travel on separate topics, so on a loaded machine the first odometry (t = 100 s)
    # can reach the controller before its first /clock (its clock still at 0: a sample from the future, rejected,
    # unanswered). Stream at 100 Hz until it answers one, then go on in lockstep.
    n0, deadline = len(h.cmds), time.monotonic() + 60.0
    while len(h.cmds) == n0:
        assert time.monotonic() < deadline, "controller_node answered no odometry in 60 s: " + proc.output()[-3000:]
        h.tick(wait=False)
    for _ in range(5):
        h.tick()
    h.log.mark()
    h.tick(setpoint=setpoint_msg(h.t_ns + DT_NS))
    h.log.wait_for(r"setpoint \[")  # accepted
    # Healthy flight with a live risk stream: NOMINAL once the risk has been fresh for the restore hold.
    h.healthy_until_nominal(int((RISK_RESTORE_S + 0.3) / DT))
    h.faults_processed = time.monotonic()  # whatever start-up logged is behind the throttle from here on
    yield h
    proc.stop()  # before the next class: its node must not hear this one
    assert not h.invalid_cmds, h.invalid_cmds[:3]


class TestControllerNodeFuzz:
    # Fault segments of at most 0.2 s: well inside the FAILSAFE descent, during which recovery is documented.
    @settings(max_examples=6, **FUZZ)
    @given(fault=st.one_of(faults("odom", ODOM_FAULTS, 20), faults("risk", RISK_FAULTS, 20),
                           faults("setpoint", SETPOINT_FAULTS, 3)))
    @example(fault=Fault("odom", "future_10s", 1))  # found by fuzzing: one future odometry locked the node
    @example(fault=Fault("odom", "future_huge", 1))
    @example(fault=Fault("risk", "future_10s", 1))  # ... and one future risk: no DEGRADED, no later risk used
    @example(fault=Fault("odom", "nan_position", 8))
    @example(fault=Fault("odom", "wrong_frame", 10))
    @example(fault=Fault("risk", "drop", 15))
    @example(fault=Fault("setpoint", "huge", 1))  # case 4: 1e300 m accepted
    def test_bad_input_is_rejected_and_the_modes_follow_the_timeouts(self, controller, fault):
        h = controller
        h.healthy_until_nominal(20)
        h.log.mark()
        n_cmds, n_states = len(h.cmds), len(h.states)
        t_fault0 = h.t_ns + DT_NS
        good_odom_before, good_risk_before = h.last_good_odom, h.last_good_risk
        what = {"odom": "odometry", "risk": "risk", "setpoint": "setpoint"}[fault.topic]
        reason = None if fault.kind in SILENT or fault.kind == "huge_position" else rf"{what} rejected.*: \S"
        if fault.topic == "odom" and fault.kind in ODOM_VALUE_FAULTS - {"wrong_frame", "wrong_child_frame"}:
            # Invalid values may instead reach the core, whose odometry check answers with FAILSAFE at once.
            reason += r"|mode FAILSAFE at .*: odometry .*(not finite|quaternion)"
        for i in range(fault.n):
            t = h.t_ns + DT_NS
            if fault.topic == "odom":
                h.tick(odom=None if fault.kind == "drop" else odom_msg(t, fault.kind, h.last_good_odom), wait=False)
            elif fault.topic == "risk":
                bad = None if fault.kind == "drop" else risk_msg(t, kind=fault.kind, last_ns=h.last_good_risk)
                h.tick(risk=bad)
            else:
                h.tick(setpoint=setpoint_msg(t, fault.kind))
            if i == 0 and reason:
                # The first bad sample is logged with its reason (the inputs keep only the latest sample: wait
                # until it was judged before sending the next; sim time stands still meanwhile).
                h.log.wait_for(reason)
        # Healthy tail: long enough to recover from FAILSAFE and DEGRADED (their documented hold times).
        tail = int((max(RISK_RESTORE_S, FAILSAFE_RECOVER_S) + RISK_TIMEOUT_S + 0.2) / DT)
        h.tick()
        h.faults_processed = time.monotonic()  # the node answered a tick sent after every fault
        for _ in range(tail - 1):
            h.tick()
        final = h.mode_at_end()

        cmds, states = h.cmds[n_cmds:], h.states[n_states:]
        assert not h.invalid_cmds, h.invalid_cmds[:3]
        # Outputs carry the stamps of the node's clock (odometry answered or watchdog time), never a bad stamp.
        assert {s for s, _ in cmds} <= h.clock_ns, sorted({s for s, _ in cmds} - h.clock_ns)[:5]
        assert final.mode == ControllerState.NOMINAL, (fault, final.mode, final.mode_cause)
        assert not final.risk_from_rule and final.risk == pytest.approx(TAIL_RISK), (final.risk, final.mode_cause)
        assert tuple(getattr(final.position_ref_m, a) for a in "xyz") == SETPOINT

        def first(mode: int) -> int | None:
            return min((s for s, m in states if m.mode == mode and s >= t_fault0), default=None)

        fs, dg = first(ControllerState.FAILSAFE), first(ControllerState.DEGRADED)
        if fault.topic == "odom" and fault.kind != "huge_position":
            if fault.n * DT > ODOM_TIMEOUT_S + 1.5 * DT:  # no usable odometry for longer than the timeout
                assert fs is not None, f"no FAILSAFE after {fault.n * DT:.2f} s of '{fault.kind}' odometry"
                assert fs <= good_odom_before + round((ODOM_TIMEOUT_S + 2 * DT) * NS), \
                    f"FAILSAFE {(fs - good_odom_before) / NS:.3f} s after the last usable odometry"
            elif fault.kind in STAMP_FAULTS or fault.kind == "drop":
                if fault.n * DT < ODOM_TIMEOUT_S - 1.5 * DT:  # a short gap is ridden through
                    assert fs is None, f"spurious FAILSAFE for {fault.n} '{fault.kind}' odometry: " + \
                        next(m.mode_cause for s, m in states if m.mode == ControllerState.FAILSAFE)
        if fault.topic == "risk":
            if fault.n * DT > RISK_TIMEOUT_S + 1.5 * DT:
                assert dg is not None, f"no DEGRADED after {fault.n * DT:.2f} s of '{fault.kind}' risk"
                assert dg <= good_risk_before + round((RISK_TIMEOUT_S + 2 * DT) * NS), \
                    f"DEGRADED {(dg - good_risk_before) / NS:.3f} s after the last usable risk"
            elif fault.n * DT < RISK_TIMEOUT_S - 2.5 * DT:
                assert dg is None, f"spurious DEGRADED for {fault.n} '{fault.kind}' risk"
            assert fs is None, "a risk fault must not cause FAILSAFE"
        if fault.topic == "setpoint":
            refs = {tuple(getattr(m.position_ref_m, a) for a in "xyz") for s, m in states}
            assert refs == {SETPOINT}, f"a rejected setpoint became the reference: {refs}"
            assert fs is None
        assert_no_python_warning(h.proc)

    def test_failsafe_is_published_when_the_clock_stops(self, controller):
        """A killed sim under sim time: /clock and odometry stop. The steady-clock watchdog must still publish
        FAILSAFE within node.steady_odom_timeout_s of steady time, repeatedly."""
        h = controller
        assert "node.steady_odom_timeout_s" in CTRL, "controller_node has no steady-clock watchdog parameter"
        steady_timeout = CTRL["node.steady_odom_timeout_s"]
        h.healthy_until_nominal(20)
        n0 = len(h.states)
        stopped = time.monotonic()
        # Nothing is published from now on (no /clock, no odometry, no risk).
        # Within the documented steady timeout (+ 1 s for a loaded machine's scheduling and DDS latency).
        h.ros.spin_until(lambda: any(m.mode == ControllerState.FAILSAFE for _, m in h.states[n0:]),
                         steady_timeout + 1.0, f"FAILSAFE within {steady_timeout:.1f} s after /clock stopped")
        elapsed = time.monotonic() - stopped
        assert elapsed >= steady_timeout - 0.05, f"FAILSAFE after only {elapsed:.2f} s without odometry"
        # ... and it keeps coming (the steady watchdog publishes at the control rate, not once).
        h.ros.spin_until(lambda: sum(m.mode == ControllerState.FAILSAFE for _, m in h.states[n0:]) >= 5, 5.0,
                         "FAILSAFE published repeatedly while /clock is stopped")
        fs = [m for _, m in h.states[n0:] if m.mode == ControllerState.FAILSAFE]
        assert all(stamp_to_ns(m.header.stamp) <= h.t_ns for m in fs), "FAILSAFE stamped beyond the stopped clock"
        assert not h.invalid_cmds, h.invalid_cmds[:3]
        # The clock comes back: the controller flies on.
        h.faults_processed = time.monotonic()
        h.healthy_until_nominal(20)
        assert h.proc.alive()
