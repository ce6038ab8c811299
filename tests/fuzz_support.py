"""Shared parts of the property-based fuzz suite over every subscriber of the graph, over real DDS.

The suite is one test module per node: test_fuzz_controller_node.py, test_fuzz_risk_node.py,
test_fuzz_mocap_node.py, test_fuzz_sim_node.py. Each starts its node's installed executable once (class-scoped
fixture): sim_node (motor_cmd, impulse), controller_node (odom, risk, setpoint), risk_node (odom,
controller_state), mocap_node (pose). This module holds what they share: the stream timing, the stamp faults,
the healthy odometry, the hypothesis settings and the log cursor.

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

from builtin_interfaces.msg import Time as TimeMsg
from hypothesis import HealthCheck, Phase
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from btc_common.params_io import flatten, node_section, package_config_path, read_params_file
from btc_common.vehicle import load_vehicle_params

VP = load_vehicle_params()
OMEGA_MAX = VP.omega_max_rad_s
HOVER = VP.hover_rotor_speed_rad_s
NS = 1_000_000_000
DT_NS = 10_000_000  # every stream of the graph runs at 100 Hz
DT = DT_NS / NS
T0_NS = 100 * NS  # sim time of the first tick: far from zero, so 'zero' and 'past' stamps are distinct faults
THROTTLE_S = 1.05  # the nodes' reason throttle (1 s of wall time) and a margin
ANSWER_TIMEOUT_S = 10.0  # wall time a node may take to answer one valid sample on a loaded machine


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


# ---------------------------------------------------------------------- healthy odometry (controller, risk)
SETPOINT = (0.0, 0.0, 2.0)  # the hover point the odometry reports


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
