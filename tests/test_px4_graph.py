"""The full graph flies Exp 2 through the PX4 path with the outcome of the sim graph.

PX4 graph: graph.yaml with sim_node replaced by px4_standin (the same plant core, parameters and lockstep, behind
PX4's uXRCE-DDS topics) and px4_bridge between it and the controller: odometry VehicleOdometry -> bridge ->
/btc/odom, commands /btc/motor_cmd -> bridge -> ActuatorMotors -> plant. The bridge is armed through its service
(the VehicleCommand / VehicleCommandAck handshake) before the stand-in lets time move. Both graphs fly Exp 2
(50 N at the centre of arm 1 from below, t = 5 s, 0.1 s) in lockstep to the same sim time; the bags are
summarised as the demo does (btc_bringup.analysis) and compared.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from btc_bringup.analysis import load_run, summarize
from btc_bringup.demo import graph_with_recorder, run_experiment, wait_for_recorder
from btc_bringup.graph import GraphSpec, NodeSpec, default_graph_path, load_graph
from btc_bringup.launcher import Launcher
from btc_common.odometry import s_to_stamp, stamp_to_s
from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim.experiments import EXPERIMENTS
from btc_dynamics_sim.params import load_sim_node_params
from btc_msgs.msg import Impulse as ImpulseMsg
from btc_msgs.srv import InjectImpulse

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(400)]

T_END_S = 7.0  # the hit at 5 s, the flip done by ~5.8 s, one second of inverted hover
WALL_TIMEOUT_S = 150.0


def px4_graph(graph: GraphSpec) -> GraphSpec:
    sim = graph.node("sim_node")
    standin = replace(sim, executable="px4_standin", ready_topics=("/clock", "truth/odom"))
    bridge = NodeSpec(name="px4_bridge", package="btc_hardware", executable="px4_bridge", nice=sim.nice,
                      params_files=("btc_hardware:config/btc_hardware.yaml",),
                      # Sim time: a lockstep graph on a busy machine may stand still for a while; the steady
                      # watchdog is there for a dead /clock, not for a slow one.
                      parameters={"use_sim_time": True, "clock_stall_timeout_s": 5.0}, ready_topics=("odom",))
    nodes = []
    for n in graph.nodes:
        nodes += [standin, bridge] if n.name == "sim_node" else [n]
    return replace(graph, nodes=tuple(nodes))


def call(node, client, request, what: str, timeout_s: float = 30.0):
    if not client.wait_for_service(timeout_sec=timeout_s):
        raise AssertionError(f"{what}: service {client.srv_name} did not appear")
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)
    assert future.done(), f"{what}: no answer"
    return future.result()


def fly_exp2_px4(graph: GraphSpec, out_dir: Path) -> Path:
    """run_experiment's flight, with the arming handshake first (the stand-in holds t0 until PX4 is armed)."""
    exp, bag = EXPERIMENTS["exp2"], out_dir / "exp2_px4"
    with Launcher(graph_with_recorder(graph, bag), out_dir / "logs_px4", verbose=False) as launcher:
        node = rclpy.create_node("px4_graph_test", namespace=graph.namespace)
        try:
            clock = {"t": 0.0}
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
            node.create_subscription(Clock, "/clock", lambda m: clock.__setitem__("t", stamp_to_s(m.clock)), qos)
            # The stand-in's t0 goes out once the bridge reads PX4's odometry, before the recorder (started last)
            # may listen; time moves only after arming: arm once the recorder has every output (under load a
            # run lost the first DEGRADED ticks otherwise).
            wait_for_recorder(node, [graph.resolve(t) for t in ("odom", "risk", "controller_state", "motor_cmd")])
            deadline = time.monotonic() + 60.0
            arm = node.create_client(Trigger, "px4_bridge/arm")
            while True:  # refused until the bridge has PX4's odometry and the controller's answer to t0
                r = call(node, arm, Trigger.Request(), "arming")
                if r.success or "refused" not in r.message or time.monotonic() > deadline:
                    break
                rclpy.spin_once(node, timeout_sec=0.2)
            assert r.success, r.message
            hit = exp.impulse(load_vehicle_params())
            req = InjectImpulse.Request()
            req.impulse = ImpulseMsg(duration_s=hit.duration_s, start=s_to_stamp(hit.start_s))
            req.impulse.force_world_n.x, req.impulse.force_world_n.y, req.impulse.force_world_n.z = hit.force_world_n
            req.impulse.point_body_m.x, req.impulse.point_body_m.y, req.impulse.point_body_m.z = hit.point_body_m
            assert call(node, node.create_client(InjectImpulse, "inject_impulse"), req, "impulse").accepted
            deadline = time.monotonic() + WALL_TIMEOUT_S
            while clock["t"] < T_END_S:
                rclpy.spin_once(node, timeout_sec=0.05)
                launcher.check_alive()
                assert time.monotonic() < deadline, f"sim time {clock['t']:.2f} s after {WALL_TIMEOUT_S:.0f} s wall"
        finally:
            node.destroy_node()
    launcher.check_exited_cleanly("recorder")  # it closed the bag (a loaded run once left it unfinished)
    return bag


def test_exp2_through_px4_has_the_outcome_of_the_sim_graph(tmp_path):
    graph = load_graph(default_graph_path())
    exp = EXPERIMENTS["exp2"]
    hover_point = load_sim_node_params().initial_position_m
    rclpy.init()
    try:
        t0 = time.monotonic()
        sim_bag = run_experiment(exp, graph, tmp_path, T_END_S, WALL_TIMEOUT_S, verbose=False)
        t1 = time.monotonic()
        px4_bag = fly_exp2_px4(px4_graph(graph), tmp_path)
        t2 = time.monotonic()
    finally:
        rclpy.try_shutdown()
    print(f"wall: sim graph {t1 - t0:.1f} s, PX4 graph {t2 - t1:.1f} s")
    ns = graph.namespace
    # the same sim-time window in both (each run overruns T_END_S by its own shutdown time)
    sim = summarize(load_run(sim_bag, ns), "Exp 2 sim", exp.force_n, exp.start_s, hover_point, t_end_s=T_END_S)
    px4 = summarize(load_run(px4_bag, ns), "Exp 2 PX4", exp.force_n, exp.start_s, hover_point, t_end_s=T_END_S)
    print("\n".join(sim.lines() + px4.lines()))
    # The same outcome: flipped, no ground contact, the same modes from the hit on, inverted hover on reversed rotors.
    assert sim.flipped and px4.flipped
    assert not sim.ground_contact and not px4.ground_contact
    # The same flight from the hit on: NOMINAL before it, then FLIP and INVERTED. Before the hit
    # the two graphs legitimately differ: the PX4 graph waits disarmed for the arming handshake (sim time held at
    # t0, FAILSAFE from the steady-clock watchdog) and its risk window warms up later (NOMINAL at 1.50 s in the
    # sim graph, 1.5-2.2 s through PX4 in CI runs), and the recorder may join the PX4 graph after t0.
    def from_hit(modes):
        before = [m for t, m, _ in modes if t < exp.start_s]
        assert before and before[-1] == "NOMINAL" and set(before) <= {"FAILSAFE", "DEGRADED", "NOMINAL"}, modes
        return [m for t, m, _ in modes if t >= exp.start_s]  # the flip's timing: flip_time_s below

    assert from_hit(px4.modes) == from_hit(sim.modes), (px4.modes, sim.modes)
    assert [m for _, m, _ in px4.modes][-2:] == ["FLIP", "INVERTED"]
    assert abs(px4.flip_time_s - sim.flip_time_s) < 0.05, (px4.flip_time_s, sim.flip_time_s)
    assert px4.altitude_loss_m < 0.05 and abs(px4.altitude_loss_m - sim.altitude_loss_m) < 0.05
    np.testing.assert_allclose(px4.rotor_speeds_before, 549.6, atol=1.0)  # hover on forward thrust
    assert all(w < -500.0 for w in px4.rotor_speeds_after), px4.rotor_speeds_after  # inverted: reversed rotors
    np.testing.assert_allclose(px4.rotor_speeds_after, sim.rotor_speeds_after, rtol=0.03)
    assert abs(px4.final_position_error_m - sim.final_position_error_m) < 0.1
