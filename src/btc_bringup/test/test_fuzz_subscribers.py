"""Property-based fuzz suite over every subscriber of the graph, over real DDS (issue 12).

One class per node, each starting its installed executable once (class-scoped fixture): sim_node (motor_cmd,
impulse), controller_node (odom, risk, setpoint), risk_node (odom, controller_state), mocap_node (pose).
Each hypothesis example is a healthy stream, then a fault drawn from the bad inputs an attacker or a broken
sensor produces (NaN/inf, huge values, zero or non-unit quaternions, wrong frames, stamps in the future, in
the past, zero, negative, out of order, duplicated, a stream that stops), then a healthy tail. Properties:

- the node stays alive and keeps answering valid input after the fault (one bad sample never locks it);
- every rejected input is logged (or reported on its status topic) with a reason;
- every published motor command / rotor command is finite and within omega_max; odometry and risk are finite
  and in range; no output carries a stamp the node's clock never reached;
- controller_node: FAILSAFE within supervisor.odom_timeout_s of the last usable odometry, DEGRADED within
  supervisor.risk_timeout_s of the last usable risk (sim time), no FAILSAFE / DEGRADED for gaps shorter than
  those, NOMINAL again after a healthy tail; FAILSAFE still published when /clock stops
  (node.steady_odom_timeout_s of steady time);
- mocap_node: no odometry faster than its plausibility gates; a stopped stream reported stale within
  stale_timeout_s.

Timeouts are read from the installed parameter files, so the properties follow the documented values. Nodes
run under use_sim_time with /clock driven by the test (sim_node owns its clock): each example is deterministic
in sim time whatever the machine load. Runs are reproducible (derandomize=True, no example database) and
bounded (max_examples per class; no shrinking, which would replay examples against a node with state).

Reasons are throttled in the nodes (1 s of wall time per call site, rclpy's throttle clock is the system
clock): each example starts at least THROTTLE_S after the previous example's faults were processed, so the
first fault of every example is logged.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass

import numpy as np
import pytest
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, WrenchStamped
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from btc_common.odometry import stamp_to_ns
from btc_common.params_io import flatten, node_section, package_config_path, read_params_file
from btc_common.vehicle import load_vehicle_params
from btc_msgs.msg import ControllerState, Impulse, MotorCommands, RiskEstimate, RotorState

pytestmark = pytest.mark.integration

VP = load_vehicle_params()
OMEGA_MAX = VP.omega_max_rad_s
HOVER = VP.hover_rotor_speed_rad_s
NS = 1_000_000_000
DT_NS = 10_000_000  # every stream of the graph runs at 100 Hz
DT = DT_NS / NS
T0_NS = 100 * NS  # sim time of the first tick: far from zero, so 'zero' and 'past' stamps are distinct faults
THROTTLE_S = 1.05  # the nodes' reason throttle (1 s of wall time) and a margin
ANSWER_TIMEOUT_S = 10.0  # wall time a node may take to answer one valid sample on a loaded machine
MAX_IMPULSE_FORCE_N = 1000.0  # sim_node.MAX_IMPULSE_FORCE_N


def config(package: str, node: str) -> dict:
    """The node's documented parameters (installed config/<package>.yaml), flattened to dotted keys."""
    return flatten(node_section(read_params_file(package_config_path(package)), node))


def qos(depth: int = 1000) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def stamp(t_ns: int) -> TimeMsg:
    sec, nanosec = divmod(int(t_ns), NS)
    return TimeMsg(sec=sec, nanosec=nanosec)


FUZZ = dict(deadline=None, derandomize=True, database=None, phases=(Phase.explicit, Phase.generate),
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large], print_blob=False)


# ------------------------------------------------------------------------------------------ faults
@dataclass(frozen=True)
class Fault:
    topic: str
    kind: str
    n: int  # consecutive ticks (or messages) carrying the fault


# Stamp faults, applied to an otherwise valid message: stamp = f(tick stamp, last good stamp).
STAMP_FAULTS = {
    "future_small": lambda t, last: t + NS // 2,  # +0.5 s: far beyond any tolerance
    "future_10s": lambda t, last: t + 10 * NS,
    "future_huge": lambda t, last: t + 1_000_000 * NS,
    "past": lambda t, last: t - NS,
    "zero": lambda t, last: 0,
    "negative": lambda t, last: -5 * NS,
    "out_of_order": lambda t, last: last - 3 * DT_NS,
    "duplicate": lambda t, last: last,
}
FUTURE = {"future_small", "future_10s", "future_huge"}


def faulty_stamp(kind: str, t_ns: int, last_ns: int) -> TimeMsg:
    """The stamp of a stamp fault (a negative time is sec < 0, as builtin_interfaces/Time allows)."""
    v = STAMP_FAULTS[kind](t_ns, last_ns)
    return stamp(v) if v >= 0 else TimeMsg(sec=v // NS, nanosec=v % NS)
SILENT = {"duplicate", "drop"}  # not a reason-worthy input: a lockstep re-publication, a missing sample


def faults(topic: str, kinds, n_max: int):
    return st.builds(Fault, st.just(topic), st.sampled_from(sorted(kinds)), st.integers(1, n_max))


class LogCursor:
    """New output of a node process since the last mark."""

    def __init__(self, proc):
        self.proc = proc
        self.offset = 0

    def mark(self) -> None:
        self.offset = len(self.proc.output())

    def since_mark(self) -> str:
        return self.proc.output()[self.offset:]

    def wait_for(self, pattern: str, timeout_s: float = 5.0) -> str:
        """The first line since the mark matching ``pattern`` (polled: the node's log is a file)."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self.since_mark().splitlines():
                if rx.search(line):
                    return line
            if time.monotonic() > deadline:
                raise AssertionError(f"no log line matching {pattern!r} within {timeout_s:.0f} s; new output:\n"
                                     + self.since_mark()[-3000:])
            time.sleep(0.05)  # poll interval of a file being written by another process


def assert_no_python_warning(proc) -> None:
    out = proc.output()
    assert "RuntimeWarning" not in out and "Traceback" not in out, out[-3000:]


# ============================================================================ controller_node
CTRL = config("btc_controller", "controller_node")
ODOM_TIMEOUT_S = CTRL["supervisor.odom_timeout_s"]
RISK_TIMEOUT_S = CTRL["supervisor.risk_timeout_s"]
RISK_RESTORE_S = CTRL.get("supervisor.risk_restore_hold_s", 0.0)
FAILSAFE_RECOVER_S = CTRL["supervisor.failsafe_recover_hold_s"]
SETPOINT = (0.0, 0.0, 2.0)  # the hover point the odometry reports
TAIL_RISK = 0.0625  # the healthy risk stream's value (exact in float32)

ODOM_VALUE_FAULTS = {"nan_position", "inf_velocity", "nan_quaternion", "zero_quaternion", "unnormalised_quaternion",
                     "nan_rate", "wrong_frame", "wrong_child_frame"}
ODOM_FAULTS = ODOM_VALUE_FAULTS | set(STAMP_FAULTS) | {"drop", "huge_position"}
RISK_VALUE_FAULTS = {"nan", "inf", "negative_probability", "above_one", "huge"}
RISK_FAULTS = RISK_VALUE_FAULTS | set(STAMP_FAULTS) | {"drop"}
SETPOINT_FAULTS = {"nan", "inf", "huge", "outside_box", "below_floor", "wrong_frame", "zero_quaternion",
                   "unnormalised_quaternion", "future_small", "future_10s", "future_huge"}


def odom_msg(t_ns: int, kind: str | None = None, last_ns: int = 0) -> Odometry:
    o = Odometry()
    o.header.stamp = stamp(t_ns)
    o.header.frame_id, o.child_frame_id = "map", "base_link"
    o.pose.pose.position.x, o.pose.pose.position.y, o.pose.pose.position.z = SETPOINT
    o.pose.pose.orientation.w = 1.0
    q = o.pose.pose.orientation
    if kind in STAMP_FAULTS:
        o.header.stamp = faulty_stamp(kind, t_ns, last_ns)
    elif kind == "nan_position":
        o.pose.pose.position.y = math.nan
    elif kind == "inf_velocity":
        o.twist.twist.linear.x = math.inf
    elif kind == "nan_quaternion":
        q.x = math.nan
    elif kind == "zero_quaternion":
        q.w = 0.0
    elif kind == "unnormalised_quaternion":
        q.w, q.z = 2.0, 1.0
    elif kind == "nan_rate":
        o.twist.twist.angular.z = math.nan
    elif kind == "wrong_frame":
        o.header.frame_id = "odom"
    elif kind == "wrong_child_frame":
        o.child_frame_id = "base_footprint"
    elif kind == "huge_position":
        o.pose.pose.position.x = 1e9
    return o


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
    @example(fault=Fault("odom", "future_10s", 1))  # issue 12 case 1: one future odometry locked the node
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
        FAILSAFE (issue 12 case 2), within node.steady_odom_timeout_s of steady time, repeatedly."""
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


# ================================================================================== risk_node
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
    @example(fault=Fault("odom", "future_huge", 1))  # issue 12 case 1 for risk_node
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


# ================================================================================= mocap_node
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
    @example(fault=Fault("pose", "jump", 1))  # issue 12 case 4: a one-frame 100 m jump published 2400 m/s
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


# ================================================================================== sim_node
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
