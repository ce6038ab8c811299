"""sim_node and mocap_node over real DDS."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry

from btc_common.node_common import control_qos
from btc_common.odometry import s_to_stamp, stamp_to_s
from btc_common.rotations import quat_to_rot
from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim.plant import Plant
from btc_dynamics_sim.plant_state import Impulse, arm_centre_point_body_m
from btc_msgs.msg import Impulse as ImpulseMsg
from btc_msgs.msg import MotorCommands
from btc_msgs.srv import InjectImpulse

pytestmark = pytest.mark.integration

STEPS = 150
DT = 0.01


def command_sequence(hover: float) -> list[np.ndarray]:
    """Rotor commands per step: hover plus a roll/pitch/yaw wiggle; a NaN and an out-of-range one in between."""
    cmds = []
    for k in range(STEPS):
        t = k * DT
        c = hover + np.array([8.0 * math.sin(6 * t), -5.0 * math.sin(4 * t), 3.0, -3.0 * math.cos(5 * t)])
        if k == 40:
            c = np.array([np.nan, hover, hover, hover])
        if k == 80:
            c = np.array([5000.0, hover, hover, hover])
        cmds.append(c)
    return cmds


def test_lockstep_sim_reproduces_the_core_trajectory(ros, launch_node):
    vp = load_vehicle_params()
    hover = vp.hover_rotor_speed_rad_s
    cmds = command_sequence(hover)
    sim = launch_node("btc_dynamics_sim", "sim_node", parameters={"lockstep": True, "lockstep_timeout_s": 0.5})

    odoms: list[Odometry] = []
    pub = ros.node.create_publisher(MotorCommands, "/btc/motor_cmd", control_qos())
    cli = ros.node.create_client(InjectImpulse, "/btc/inject_impulse")
    assert cli.wait_for_service(timeout_sec=30.0), sim.output()
    r_body = arm_centre_point_body_m(vp, 1)
    req = InjectImpulse.Request()
    req.impulse = ImpulseMsg(duration_s=0.1, start=s_to_stamp(0.5))
    req.impulse.force_world_n.z = 10.0
    req.impulse.point_body_m.x, req.impulse.point_body_m.y, req.impulse.point_body_m.z = r_body
    fut = cli.call_async(req)
    ros.spin_until(fut.done, 10.0, "the impulse service")
    assert fut.result().accepted, fut.result().message

    bad = InjectImpulse.Request()
    bad.impulse = ImpulseMsg(duration_s=-1.0)
    fut = cli.call_async(bad)
    ros.spin_until(fut.done, 10.0, "the impulse service")
    assert not fut.result().accepted and "duration" in fut.result().message

    def on_odom(msg: Odometry):
        k = int(round(stamp_to_s(msg.header.stamp) / DT))
        if odoms and stamp_to_s(msg.header.stamp) <= stamp_to_s(odoms[-1].header.stamp):
            return  # a lockstep re-publication of a state we already answered
        odoms.append(msg)
        if k < STEPS:
            cmd = MotorCommands()
            cmd.header.stamp = msg.header.stamp
            cmd.rotor_speed_rad_s = [float(x) for x in cmds[k]]
            pub.publish(cmd)

    ros.node.create_subscription(Odometry, "/btc/odom", on_odom, control_qos())
    ros.spin_until(lambda: len(odoms) > STEPS, 60.0, f"{STEPS} lockstep steps")
    assert sim.alive(), sim.output()

    # The core with the same commands, where the sim held the last valid one for the bad two.
    plant = Plant(vp, physics_rate_hz=1000.0)
    plant.reset(plant.hover_state(position_m=(0.0, 0.0, 2.0), yaw_rad=0.0), t_s=0.0)
    plant.schedule_impulse(Impulse(force_world_n=(0.0, 0.0, 10.0), point_body_m=tuple(r_body),
                                   start_s=0.5, duration_s=0.1))
    held = np.full(4, hover)
    for k in range(STEPS + 1):
        st = plant.state
        msg = odoms[k]
        assert stamp_to_s(msg.header.stamp) == st.t_s or abs(stamp_to_s(msg.header.stamp) - st.t_s) < 1e-9
        p = msg.pose.pose.position
        o = msg.pose.pose.orientation
        np.testing.assert_allclose([p.x, p.y, p.z], st.p_world_m, atol=1e-12, err_msg=f"step {k}")
        np.testing.assert_allclose([o.w, o.x, o.y, o.z], st.q_wxyz, atol=1e-12, err_msg=f"step {k}")
        v_body = quat_to_rot(st.q_wxyz).T @ st.v_world_m_s
        lin = msg.twist.twist.linear
        ang = msg.twist.twist.angular
        np.testing.assert_allclose([lin.x, lin.y, lin.z], v_body, atol=1e-12)
        np.testing.assert_allclose([ang.x, ang.y, ang.z], st.w_body_rad_s, atol=1e-12)
        assert msg.header.frame_id == "map" and msg.child_frame_id == "base_link"
        if k < STEPS:
            c = cmds[k]
            if np.all(np.isfinite(c)) and np.all(np.abs(c) <= vp.omega_max_rad_s):
                held = c
            plant.step(held, DT)
    # The hit happened: the attitude moved away from level, by the core's own amount.
    assert abs(odoms[-1].twist.twist.angular.x) > 0.1
    assert "rejected" in sim.output()


def test_mocap_node_estimates_velocity_and_flags_drops(ros, launch_node):
    node = launch_node("btc_hardware", "mocap_node", parameters={"pose_topic": "/vrpn_mocap/btc/pose"})
    odoms: list[Odometry] = ros.collect(Odometry, "/btc/odom", 200)
    statuses: list[DiagnosticStatus] = ros.collect(DiagnosticStatus, "/btc/mocap_status", 50)
    pub = ros.node.create_publisher(PoseStamped, "/vrpn_mocap/btc/pose", 10)
    ros.wait_for_subscriber(pub, 30.0)

    # Straight line at (0.5, -0.2, 0.1) m/s with a constant yaw rate of 0.4 rad/s; frames 60-62 dropped.
    v_true = np.array([0.5, -0.2, 0.1])
    yaw_rate = 0.4
    sent = 0
    for k in range(150):
        if 60 <= k <= 62:
            continue
        t = 1.0 + 0.01 * k
        msg = PoseStamped()
        msg.header.stamp = s_to_stamp(t)
        msg.header.frame_id = "map"
        p = np.array([1.0, 2.0, 1.5]) + v_true * (t - 1.0)
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
        yaw = yaw_rate * (t - 1.0)
        msg.pose.orientation.w, msg.pose.orientation.z = math.cos(yaw / 2), math.sin(yaw / 2)
        n_before = len(odoms)
        pub.publish(msg)
        sent += 1
        # Paced by the node's answers, not by wall time: a starved node drops a best-effort stream fed at
        # 125 Hz (a loaded CI run lost 35 of 147). A frame that yields no odometry (the first, the frames
        # re-acquiring after the gap, one lost in transport) waits at most 0.5 s.
        end = time.monotonic() + 0.5
        while len(odoms) == n_before and time.monotonic() < end:
            ros.executor.spin_once(timeout_sec=0.005)
    nan = PoseStamped()
    nan.header.stamp = s_to_stamp(3.0)
    nan.header.frame_id = "map"
    nan.pose.position.x = float("nan")
    nan.pose.orientation.w = 1.0
    pub.publish(nan)
    wrong = PoseStamped()
    wrong.header.stamp = s_to_stamp(3.1)
    wrong.header.frame_id = "odom"
    wrong.pose.orientation.w = 1.0
    pub.publish(wrong)
    ros.spin_until(lambda: any("non-finite position" in s.message for s in statuses)
                   and any("frame 'odom'" in s.message for s in statuses), 10.0, "both rejections reported")
    assert node.alive(), node.output()

    # Every frame but the first (no velocity yet) becomes odometry; the mocap subscription is best effort
    # (as a sensor stream must be), so allow the transport to lose a few.
    assert len(odoms) >= sent - 10, (len(odoms), sent)
    for o in odoms:
        vals = [o.pose.pose.position.x, o.twist.twist.linear.x, o.twist.twist.angular.z]
        assert all(math.isfinite(v) for v in vals)
    late = [o for o in odoms if stamp_to_s(o.header.stamp) > 1.5]
    for o in late:
        yaw = 2 * math.atan2(o.pose.pose.orientation.z, o.pose.pose.orientation.w)
        v_body = quat_to_rot([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]).T @ v_true
        lin = o.twist.twist.linear
        np.testing.assert_allclose([lin.x, lin.y, lin.z], v_body, atol=2e-3)  # constant velocity: exact after settling
        assert abs(o.twist.twist.angular.z - yaw_rate) < 2e-3
    assert any("3 frame(s) dropped" in s.message for s in statuses), [s.message for s in statuses]
    inflated = [stamp_to_s(o.header.stamp) for o in odoms if o.pose.covariance[0] > 1e-6 * 1.5]
    assert any(abs(t - 1.63) < 1e-6 for t in inflated), inflated  # the frame after the gap is down-weighted
    assert any("frame 'odom'" in s.message for s in statuses)


def test_system_stamps_carry_the_system_clock_and_no_clock_is_published(ros, launch_node):
    # stamp_clock system: odometry stamped with the system clock when it goes out, as a vehicle's sensor would;
    # /clock has no publisher, so a flight node on system time is not woken by it.
    sim = launch_node("btc_dynamics_sim", "sim_node", parameters={"stamp_clock": "system"})
    got: list[tuple[float, float]] = []  # (stamp, system time on arrival)
    ros.node.create_subscription(Odometry, "/btc/odom", lambda m: got.append((stamp_to_s(m.header.stamp),
                                                                             time.time())), control_qos())
    ros.spin_until(lambda: len(got) >= 100, 30.0, f"100 odometry samples\n{sim.output()}")
    stamps = np.array([s for s, _ in got])
    lag = np.array([a - s for s, a in got])
    assert np.all(np.diff(stamps) > 0)
    assert np.all(lag > -0.005) and np.median(lag) < 0.05, lag  # stamped at publication, on the system clock
    assert np.median(np.diff(stamps)) == pytest.approx(DT, abs=0.003)  # the 100 Hz wall timer
    assert ros.node.get_publishers_info_by_topic("/clock") == []
    assert ros.node.count_publishers("/btc/odom") == 1
