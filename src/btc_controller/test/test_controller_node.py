"""controller_node over real DDS: closed loop with the sim, and bad input never reaching the motors.

The scheduling rules themselves are tested without DDS in test_tick_scheduler.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from btc_common.node_common import control_qos
from btc_common.odometry import s_to_stamp, stamp_to_s
from btc_common.vehicle import load_vehicle_params
from btc_msgs.msg import ControllerState, MotorCommands, RiskEstimate

pytestmark = pytest.mark.integration

VP = load_vehicle_params()


def assert_valid(cmds: list[MotorCommands]) -> None:
    assert cmds, "no motor command received"
    for c in cmds:
        w = np.array(c.rotor_speed_rad_s)
        u = np.array(c.normalized)
        assert np.all(np.isfinite(w)) and np.all(np.abs(w) <= VP.omega_max_rad_s), w
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0), u
        assert np.all(np.isfinite(c.thrust_n)), c.thrust_n


def test_closed_loop_hover_with_sim_over_dds(ros, launch_node):
    """sim_node (lockstep) + controller_node hold hover; no risk node, so the controller reports DEGRADED."""
    launch_node("btc_dynamics_sim", "sim_node", parameters={"lockstep": True})
    launch_node("btc_controller", "controller_node", parameters={"use_sim_time": True})
    odoms = ros.collect(Odometry, "/btc/odom", 1000)
    cmds = ros.collect(MotorCommands, "/btc/motor_cmd", 1000)
    states = ros.collect(ControllerState, "/btc/controller_state", 1000)
    # The lockstep run does not wait for this probe: under load it may match the controller's publishers
    # after the sim has passed 3 s. The run goes on, so wait for what the assertions look at, all of it.
    ros.spin_until(lambda: odoms and stamp_to_s(odoms[-1].header.stamp) >= 3.0 and cmds and states, 120.0,
                   "3 s of lockstep sim time, motor commands and controller states")
    assert_valid(cmds)
    late = [o for o in odoms if stamp_to_s(o.header.stamp) > 2.0]
    err = max(math.dist((o.pose.pose.position.x, o.pose.pose.position.y, o.pose.pose.position.z), (0, 0, 2))
              for o in late)
    assert err < 0.01, err
    assert states[-1].mode == ControllerState.DEGRADED and "risk" in states[-1].mode_cause


def test_bad_odometry_and_risk_drive_the_modes_never_invalid_commands(ros, launch_node):
    ctrl = launch_node("btc_controller", "controller_node", parameters={"use_sim_time": True})
    pub_clock = ros.node.create_publisher(Clock, "/clock", control_qos())
    pub_odom = ros.node.create_publisher(Odometry, "/btc/odom", control_qos())
    pub_risk = ros.node.create_publisher(RiskEstimate, "/btc/risk", control_qos())
    cmds = ros.collect(MotorCommands, "/btc/motor_cmd", 1000)
    states = ros.collect(ControllerState, "/btc/controller_state", 1000)
    ros.wait_for_subscriber(pub_odom, 30.0)
    ros.wait_for_subscriber(pub_clock, 30.0)
    ros.wait_for_subscriber(pub_risk, 30.0)
    ros.wait_for_publishers("/btc/motor_cmd", "/btc/controller_state")

    def odom(t: float, z: float = 2.0, nan: bool = False) -> Odometry:
        o = Odometry()
        o.header.stamp = s_to_stamp(t)
        o.header.frame_id, o.child_frame_id = "map", "base_link"
        o.pose.pose.position.z = float("nan") if nan else z
        o.pose.pose.orientation.w = 1.0
        return o

    def risk(t: float, p: float) -> RiskEstimate:
        r = RiskEstimate()
        r.header.stamp = s_to_stamp(t)
        r.probability = p
        return r

    def step(k: int, **kw) -> float:
        t = 0.01 * k
        pub_clock.publish(Clock(clock=s_to_stamp(t)))
        if kw.get("send_odom", True):
            pub_odom.publish(odom(t, nan=kw.get("nan", False)))
        if kw.get("risk") is not None:
            pub_risk.publish(risk(t, kw["risk"]))
        ros.spin_for(0.01)
        return t

    def modes_since(t0: float) -> set[int]:
        return {s.mode for s in states if stamp_to_s(s.header.stamp) >= t0 - 1e-9}

    def wait_mode(mode: int, t0: float, what: str) -> None:
        """Until a state of ``mode`` stamped >= t0 arrived (the node answers in its own time, under load too)."""
        try:
            ros.spin_until(lambda: mode in modes_since(t0) or not ctrl.alive(), 10.0, what)
        except AssertionError as exc:  # say what the node did instead (mode, cause and stamp of the last states)
            seen = [(round(stamp_to_s(s.header.stamp), 3), s.mode, s.mode_cause) for s in states[-8:]]
            raise AssertionError(f"{exc}; last states {seen}; node output:\n{ctrl.output()[-3000:]}") from None

    def wait_answered(t: float) -> None:
        ros.spin_until(lambda: any(stamp_to_s(c.header.stamp) >= t - 1e-9 for c in cmds[-5:]), 10.0,
                       f"the command answering t = {t:.2f} s")

    k = 1
    for _ in range(100):  # 1 s of healthy hover with a live risk stream
        step(k, risk=0.05)
        k += 1
    wait_mode(ControllerState.NOMINAL, 0.5, "NOMINAL with a live risk stream")

    t_nan = 0.01 * k
    for _ in range(10):  # NaN odometry
        step(k, nan=True, risk=0.05)
        k += 1
    wait_mode(ControllerState.FAILSAFE, t_nan, "FAILSAFE on NaN odometry")
    assert any("not finite" in s.mode_cause for s in states if stamp_to_s(s.header.stamp) >= t_nan)

    for _ in range(100):  # healthy again: leaves FAILSAFE during the controlled descent
        step(k, risk=0.05)
        k += 1
    wait_answered(0.01 * (k - 1))
    t_stale = 0.01 * k
    for _ in range(20):  # the clock runs on, odometry stops: stale after 50 ms
        step(k, send_odom=False, risk=0.05)
        k += 1
    ros.spin_until(lambda: any(s.mode == ControllerState.FAILSAFE and "stale" in s.mode_cause for s in states
                               if stamp_to_s(s.header.stamp) >= t_stale), 10.0, "FAILSAFE on stale odometry")
    stale = [s for s in states if stamp_to_s(s.header.stamp) >= t_stale]
    assert any(s.mode == ControllerState.FAILSAFE and "stale" in s.mode_cause for s in stale), \
        [s.mode_cause for s in stale[-3:]]
    first_fs = min(stamp_to_s(s.header.stamp) for s in stale if s.mode == ControllerState.FAILSAFE)
    assert first_fs - (t_stale - 0.01) <= 0.07  # > 50 ms without odometry, caught by the next watchdog tick

    for _ in range(100):
        step(k, risk=0.05)
        k += 1
    t_norisk = 0.01 * k
    for _ in range(30):  # risk stream stops (and a NaN risk arrives): DEGRADED, still flying
        step(k, risk=float("nan") if _ == 0 else None)
        k += 1
    wait_mode(ControllerState.DEGRADED, t_norisk, "DEGRADED without a risk stream")
    assert ctrl.alive(), ctrl.output()
    assert "risk rejected" in ctrl.output()
    assert_valid(cmds)
