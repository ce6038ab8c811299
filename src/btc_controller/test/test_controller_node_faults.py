"""controller_node under input faults, over real DDS (the installed executable, sim time).

Case 1: one future-stamped /btc/odom (+10 s, +1e6 s) or /btc/risk is rejected with its reason; later valid
samples are used (the controller keeps answering, FAILSAFE still comes when odometry stops, DEGRADED when
risk stops, and a later real risk of 0.95 flips). Case 2: the lockstep sim killed under use_sim_time:
FAILSAFE is published repeatedly by the steady-clock watchdog. Case 4: setpoints outside the geofence are
rejected with the reason (a 1e300 m setpoint made the MPC fail every tick).

The test drives the node like a lockstep sim: it publishes /clock and the odometry of tick k and waits
for the controller state answering it (stamp t_k) before the next tick. Only ticks without odometry (the
clock alone) are paced at the stream's 10 ms, since nothing answers them until the watchdog fires.
"""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from btc_common.node_common import control_qos, status_qos
from btc_common.odometry import s_to_stamp, stamp_to_s
from btc_common.rotor_curve import rotor_speed_for_thrust_rad_s
from btc_common.vehicle import load_vehicle_params
from btc_controller.params import load_controller_node_params, load_controller_params
from btc_msgs.msg import ControllerState, MotorCommands, RiskEstimate

pytestmark = pytest.mark.integration

VP = load_vehicle_params()
SUP = load_controller_params().supervisor
NODE = load_controller_node_params()
DT = 0.01
WAIT_S = 20.0  # generous deadline for one answer over DDS on a loaded machine (not a timing assertion)


def assert_valid(cmds) -> None:
    assert cmds, "no motor command received"
    for c in cmds:
        w = np.array(c.rotor_speed_rad_s)
        assert np.all(np.isfinite(w)) and np.all(np.abs(w) <= VP.omega_max_rad_s), w
        assert np.all(np.isfinite(c.normalized)) and np.all(np.abs(np.array(c.normalized)) <= 1.0)


def odom(t: float, z: float = 2.0) -> Odometry:
    o = Odometry()
    o.header.stamp = s_to_stamp(t)
    o.header.frame_id, o.child_frame_id = "map", "base_link"
    o.pose.pose.position.z = z
    o.pose.pose.orientation.w = 1.0
    return o


def risk(t: float, p: float) -> RiskEstimate:
    r = RiskEstimate()
    r.header.stamp = s_to_stamp(t)
    r.probability = p
    return r


class Harness:
    """A lockstep driver for one controller_node: publish tick k, wait for the command stamped t_k."""

    def __init__(self, ros, launch_node):
        self.ros = ros
        self.ctrl = launch_node("btc_controller", "controller_node", parameters={"use_sim_time": True})
        self.pub_clock = ros.node.create_publisher(Clock, "/clock", status_qos())  # depth 10: none dropped
        self.pub_odom = ros.node.create_publisher(Odometry, "/btc/odom", control_qos())
        self.pub_risk = ros.node.create_publisher(RiskEstimate, "/btc/risk", control_qos())
        self.pub_sp = ros.node.create_publisher(PoseStamped, "/btc/setpoint", status_qos())
        self.cmds = ros.collect(MotorCommands, "/btc/motor_cmd", 1000)
        self.states = ros.collect(ControllerState, "/btc/controller_state", 1000)
        for pub in (self.pub_odom, self.pub_clock, self.pub_risk, self.pub_sp):
            ros.wait_for_subscriber(pub, 30.0)
        ros.wait_for_publishers("/btc/motor_cmd", "/btc/controller_state")
        self.k = 0

    @property
    def t(self) -> float:
        return round(DT * self.k, 9)

    def answered(self, t: float) -> bool:
        return any(abs(stamp_to_s(s.header.stamp) - t) < 1e-6 for s in self.states)

    def step(self, risk_p: float | None = 0.05, send_odom: bool = True, wait: bool = True) -> float:
        self.k += 1
        t = self.t
        self.pub_clock.publish(Clock(clock=s_to_stamp(t)))
        if send_odom:
            self.pub_odom.publish(odom(t))
        if risk_p is not None:
            self.pub_risk.publish(risk(t, risk_p))
        if send_odom and wait:
            self.ros.spin_until(lambda: self.answered(t) or not self.ctrl.alive(), WAIT_S, f"the answer to t = {t:.2f}")
            assert self.ctrl.alive(), self.ctrl.output()[-3000:]
        elif not send_odom:
            self.ros.spin_for(DT)  # the clock alone: the stream's pace
        return t

    def run(self, n: int, **kw) -> float:
        for _ in range(n):
            t = self.step(**kw)
        return t

    def states_since(self, t0: float):
        return [s for s in self.states if stamp_to_s(s.header.stamp) >= t0 - 1e-9]

    def wait_mode(self, mode: int, t0: float, what: str, **kw) -> ControllerState:
        """Keep ticking (clock on, odometry/risk as ``kw`` says) until ``mode`` is published at >= t0."""
        for _ in range(200):
            hit = [s for s in self.states_since(t0) if s.mode == mode]
            if hit:
                return hit[0]
            self.step(**kw)
        raise AssertionError(f"{what}: mode {mode} never published; last causes "
                             f"{[s.mode_cause for s in self.states[-3:]]}")


@pytest.mark.parametrize("ahead_s", [10.0, 1e6])
def test_a_future_stamped_odometry_is_rejected_and_later_samples_are_used(ros, launch_node, ahead_s):
    h = Harness(ros, launch_node)
    h.run(60)  # healthy hover with a live risk stream
    assert h.states[-1].mode == ControllerState.NOMINAL, h.states[-1].mode_cause
    t0 = h.t
    h.pub_odom.publish(odom(t0 + ahead_s))
    # Judged before anything else is sent: rejected with its reason (the old node took it and answered it).
    ros.spin_until(lambda: "ahead of the node clock" in h.ctrl.output() or h.answered(t0 + ahead_s), WAIT_S,
                   "the future odometry to be judged")
    t = h.run(5)  # later valid samples are answered (the old node dropped them all as out of order)
    assert h.states[-1].mode == ControllerState.NOMINAL and abs(stamp_to_s(h.states[-1].header.stamp) - t) < 1e-6
    # The future sample did not become the watchdog's reference: odometry stopping is still FAILSAFE.
    t_stop = t
    first = h.wait_mode(ControllerState.FAILSAFE, t_stop, "odometry stopped", send_odom=False)
    assert "stale" in first.mode_cause
    assert stamp_to_s(first.header.stamp) - t_stop <= SUP.odom_timeout_s + 3 * DT  # the node's own timeout
    out = h.ctrl.output()
    assert "ahead of the node clock" in out and "odometry rejected" in out
    assert all(stamp_to_s(c.header.stamp) <= h.t + 1e-6 for c in h.cmds)  # nothing answered a future stamp
    assert_valid(h.cmds)


def test_a_future_stamped_risk_still_degrades_and_a_real_high_risk_flips(ros, launch_node):
    h = Harness(ros, launch_node)
    h.run(60)
    assert h.states[-1].mode == ControllerState.NOMINAL
    t_stop = h.t  # the last valid risk
    h.pub_risk.publish(risk(t_stop + 10.0, 0.05))  # then one risk stamped 10 s ahead, and the stream stops
    # DEGRADED after the risk timeout (the old node took the future stamp as fresh: never DEGRADED).
    first = h.wait_mode(ControllerState.DEGRADED, t_stop, "risk stopped", risk_p=None)
    assert "risk stale" in first.mode_cause
    assert stamp_to_s(first.header.stamp) - t_stop <= SUP.risk_timeout_s + 3 * DT
    # A real risk of 0.95 (valid stamp) flips at once (the old node rejected it as out of order).
    t_hit = h.step(risk_p=0.95)
    flip = h.wait_mode(ControllerState.FLIP, t_hit, "risk 0.95", risk_p=0.95)
    assert "learned risk 0.95" in flip.mode_cause and flip.eta == -1
    assert "risk rejected: stamp" in h.ctrl.output()
    assert_valid(h.cmds)


def test_setpoints_outside_the_geofence_are_rejected_with_the_reason(ros, launch_node):
    h = Harness(ros, launch_node)
    h.run(20)

    def setpoint(x, y, z, stamp_s=0.0) -> PoseStamped:
        sp = PoseStamped()
        sp.header.frame_id = "map"
        sp.header.stamp = s_to_stamp(stamp_s)
        sp.pose.position.x, sp.pose.position.y, sp.pose.position.z = x, y, z
        sp.pose.orientation.w = 1.0
        return sp

    def ref():
        r = h.states[-1].position_ref_m
        return (r.x, r.y, r.z)

    lo, hi = NODE.setpoint_box_min_m, NODE.setpoint_box_max_m
    bad = [setpoint(*p) for p in ((1e300, 0.0, 2.0), (0.0, 0.0, hi[2] + 1.0), (lo[0] - 1.0, 0.0, 2.0),
                                  (0.0, 0.0, lo[2] - 0.1))]
    bad.append(setpoint(0.5, -0.5, 2.5, stamp_s=h.t + 10.0))  # inside, but stamped 10 s in the future
    for i, sp in enumerate(bad):
        # Each bad setpoint is followed by a valid marker on the same reliable, in-order topic: once the
        # marker is taken (its acceptance is logged), the bad one has been judged.
        marker = (round(0.01 * (i + 1), 3), 0.0, 2.0)
        h.pub_sp.publish(sp)
        h.pub_sp.publish(setpoint(*marker))
        ros.spin_until(lambda m=marker: f"setpoint {list(m)} m" in h.ctrl.output(), WAIT_S, f"marker {i}")
        t = h.run(2)
        assert ref() == marker and h.states[-1].mpc_ok, (sp.pose.position, ref())
        assert abs(stamp_to_s(h.states[-1].header.stamp) - t) < 1e-6
    out = h.ctrl.output()
    accepted = [line for line in out.splitlines() if "] m, yaw" in line]
    assert len(accepted) == len(bad), accepted  # only the markers: no bad setpoint was ever taken
    assert "setpoint rejected: position" in out and "outside the geofence" in out
    assert_valid(h.cmds)


def test_killing_the_sim_under_sim_time_gives_failsafe_published_repeatedly(ros, launch_node):
    sim = launch_node("btc_dynamics_sim", "sim_node", parameters={"lockstep": True})
    ctrl = launch_node("btc_controller", "controller_node", parameters={"use_sim_time": True})
    odoms = ros.collect(Odometry, "/btc/odom", 1000)
    cmds = ros.collect(MotorCommands, "/btc/motor_cmd", 1000)
    states = ros.collect(ControllerState, "/btc/controller_state", 1000)
    clocks = ros.collect(Clock, "/clock", 1000)
    # Every stream this test reads afterwards must have reached the probe first: a subscription matched later
    # than odometry's (discovery on a busy machine) would otherwise leave its list empty.
    ros.spin_until(lambda: clocks and states and odoms and stamp_to_s(odoms[-1].header.stamp) >= 1.0, 120.0,
                   "1 s of lockstep sim time, with /clock and controller_state received")
    sim.send_signal(signal.SIGKILL)  # /clock and odometry stop together
    ros.spin_until(lambda: not sim.alive(), 10.0, "the sim to die")
    n_before = len(states)
    t_last = max(stamp_to_s(o.header.stamp) for o in odoms)

    def failsafes():
        return [s for s in states[n_before:] if s.mode == ControllerState.FAILSAFE]

    # The documented steady-clock timeout, with a margin for DDS and a loaded machine.
    ros.spin_until(lambda: failsafes(), NODE.steady_odom_timeout_s + 3.0, "FAILSAFE after the sim was killed")
    ros.spin_until(lambda: len(failsafes()) >= 20, 10.0, "FAILSAFE published repeatedly")
    fs = failsafes()
    assert all("odometry stale" in s.mode_cause for s in fs), fs[0].mode_cause
    # Stamped with the node clock, which stopped with /clock: one stamp, between the last odometry and the last
    # /clock the test received (a SIGKILL drops whatever the sim had not yet sent, odometry or clock).
    t_clock = max(stamp_to_s(c.clock) for c in clocks)
    stamps = {round(stamp_to_s(s.header.stamp), 6) for s in fs}
    assert len(stamps) == 1 and t_last - 1e-6 <= min(stamps) <= t_clock + 1e-6, (t_last, t_clock, stamps)
    fs_cmds = [c for c in cmds if c.mode == ControllerState.FAILSAFE]
    assert len(fs_cmds) >= 10
    hover = rotor_speed_for_thrust_rad_s(np.full(4, SUP.failsafe_thrust_fraction_of_hover * VP.mass_kg
                                                 * VP.gravity_m_s2 / 4.0), VP.kf_n_s2_rad2, VP.kf_rev)
    np.testing.assert_allclose(fs_cmds[-1].rotor_speed_rad_s, hover, rtol=1e-6)
    assert_valid(cmds)
    assert ctrl.alive() and "steady-clock watchdog" in ctrl.output()
    assert math.isfinite(fs[-1].collective_thrust_n)


def test_bytes_that_are_not_a_message_are_dropped_and_the_loop_flies_on(ros, launch_node):
    """The per-tick topics are read as CDR bytes (btc_common.wire): a truncated or random payload on odom or
    risk is dropped with a warning, never answered, and the next valid samples are."""
    from rclpy.serialization import serialize_message

    h = Harness(ros, launch_node)
    h.run(60)
    assert h.states[-1].mode == ControllerState.NOMINAL
    t0 = h.t
    n_cmds = len(h.cmds)
    good = serialize_message(odom(t0 + DT))
    for payload in (good[:40], good[:-8], bytes(range(256)) * 3, b"\x00\x01\x00\x00"):
        h.pub_odom.publish(payload)
        h.pub_risk.publish(payload[:24])
    ros.spin_until(lambda: h.ctrl.output().count("dropped") >= 2 or not h.ctrl.alive(), WAIT_S,
                   "the bad payloads to be dropped")
    assert h.ctrl.alive(), h.ctrl.output()[-3000:]
    assert "bytes are not a nav_msgs/msg/Odometry" in h.ctrl.output()
    assert "bytes are not a btc_msgs/msg/RiskEstimate" in h.ctrl.output()
    assert all(stamp_to_s(c.header.stamp) <= t0 + 1e-6 for c in h.cmds[n_cmds:])  # none of them answered
    t = h.run(5)  # valid samples after them: answered, NOMINAL
    assert h.states[-1].mode == ControllerState.NOMINAL and abs(stamp_to_s(h.states[-1].header.stamp) - t) < 1e-6
    assert_valid(h.cmds)
