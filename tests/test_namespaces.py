"""Two vehicles on one DDS domain: the same graph under the namespaces uav1 and uav2.

Each vehicle is the default graph (sim_node lockstep + risk_node + controller_node, as the launcher starts
it) with its own namespace, its own sim clock (/clock remapped to <ns>/clock: two lockstep sims are two
sim times), its own initial position (a node override, so it also checks that node-keyed params files reach
a node inside a namespace) and its own setpoint. Both must hover at their own setpoints, and no topic or
service of one vehicle may be on the other's names or on the root names of a single vehicle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry

from btc_bringup.graph import default_graph_path, load_graph
from btc_bringup.launcher import Launcher
from btc_common.node_common import status_qos
from btc_common.odometry import odometry_to_estimate
from btc_msgs.msg import ControllerState, SimStatus

pytestmark = [pytest.mark.integration, pytest.mark.slow]  # two closed-loop graphs: 22 s

# Initial hover points and setpoints (map, m): different in all three axes, so a vehicle that heard the
# other's setpoint, or started from the package default (0, 0, 2), cannot pass.
VEHICLES = {
    "uav1": {"start": (0.0, 0.0, 2.0), "setpoint": (0.4, -0.3, 2.3)},
    "uav2": {"start": (3.0, 2.0, 1.5), "setpoint": (2.7, 2.4, 1.2)},
}
SETTLE_S = 5.0  # sim seconds after the setpoint took effect
HOLD_WINDOW_S = 1.0  # the last second of those must be within TOLERANCE_M of the setpoint
TOLERANCE_M = 0.01
GLOBAL_INFRASTRUCTURE = {"/rosout", "/parameter_events"}  # every rclpy node's, global by design


def vehicle_graph(ns: str, start):
    return (load_graph(default_graph_path()).with_namespace(ns).with_remaps({"/clock": "clock"})
            .with_parameters({"sim_node": {"initial_position_m": list(start)}}))


def setpoint_msg(p) -> PoseStamped:
    sp = PoseStamped()
    sp.header.frame_id = "map"
    sp.pose.position.x, sp.pose.position.y, sp.pose.position.z = p
    sp.pose.orientation.w = 1.0
    return sp


def names_of(node, name: str, ns: str) -> set[str]:
    topics = {t for t, _ in node.get_publisher_names_and_types_by_node(name, ns)}
    topics |= {t for t, _ in node.get_subscriber_names_and_types_by_node(name, ns)}
    topics |= {s for s, _ in node.get_service_names_and_types_by_node(name, ns)}
    return topics


def test_two_vehicles_hover_independently_under_their_namespaces(ros, tmp_path):
    odoms: dict[str, list[Odometry]] = {}
    states: dict[str, list[ControllerState]] = {}
    statuses: dict[str, list[SimStatus]] = {}
    launchers = []
    try:
        for ns, v in VEHICLES.items():
            graph = vehicle_graph(ns, v["start"])
            assert graph.resolve("odom") == f"/{ns}/odom"
            odoms[ns] = ros.collect(Odometry, f"/{ns}/odom", 1000)  # 10 s deep: a starved probe loses none
            states[ns] = ros.collect(ControllerState, f"/{ns}/controller_state", 1000)
            statuses[ns] = ros.collect(SimStatus, f"/{ns}/sim_status", status_qos())
            launcher = Launcher(graph, tmp_path / ns, verbose=False)
            launchers.append(launcher)
            launcher.start()

        # The initial position is a node override written by the launcher into a params file; it reaches
        # the namespaced sim only if the file is keyed by the node's fully qualified name.
        for ns, v in VEHICLES.items():
            ros.spin_until(lambda ns=ns: odoms[ns], 60.0, f"odometry of {ns}")
            first = odometry_to_estimate(odoms[ns][0])
            np.testing.assert_allclose(first.p_world_m, v["start"], atol=1e-3, err_msg=ns)

        publishers = {}
        for ns, v in VEHICLES.items():
            pub = ros.node.create_publisher(PoseStamped, f"/{ns}/setpoint", status_qos())
            ros.wait_for_subscriber(pub, 30.0)
            pub.publish(setpoint_msg(v["setpoint"]))
            publishers[ns] = pub

        def setpoint_since(ns: str) -> float | None:
            """Sim time from which the controller of ``ns`` tracks its own setpoint (None before)."""
            target = VEHICLES[ns]["setpoint"]
            for st in states[ns]:
                ref = (st.position_ref_m.x, st.position_ref_m.y, st.position_ref_m.z)
                if math.dist(ref, target) < 1e-9:
                    return st.header.stamp.sec + 1e-9 * st.header.stamp.nanosec
            return None

        def hold_window(ns: str) -> list | None:
            """The estimates of the last HOLD_WINDOW_S the probe saw, once that window ends SETTLE_S or more after
            the setpoint took effect and its samples span it (None before). Judged on what the probe saw: the
            odometry writer keeps the last sample only, so a starved probe loses some; a later window of the
            same hover serves as well as the first."""
            t_sp = setpoint_since(ns)
            if t_sp is None:
                return None
            est = [odometry_to_estimate(o) for o in odoms[ns][-2 * int(HOLD_WINDOW_S * 100):]]
            t_end = est[-1].stamp_s
            hold = [e for e in est if t_end - HOLD_WINDOW_S <= e.stamp_s]
            spans = len(hold) >= 5 and hold[-1].stamp_s - hold[0].stamp_s >= 0.5 * HOLD_WINDOW_S
            return hold if t_end >= t_sp + SETTLE_S and spans else None

        def graphs_alive_and(predicate):
            for launcher in launchers:
                launcher.check_alive()  # a node that died fails the test with its log, not a time-out
            return predicate()

        holds = {}

        def held(ns: str) -> bool:
            hold = hold_window(ns)
            if hold is not None:
                holds[ns] = hold
            return hold is not None

        for ns in VEHICLES:
            ros.spin_until(lambda ns=ns: graphs_alive_and(lambda: held(ns)), 240.0,
                           f"{ns} to fly {SETTLE_S:.0f} s of sim time at its setpoint, seen across a window")

        for ns, v in VEHICLES.items():
            hold = holds[ns]
            err = max(math.dist(e.p_world_m, v["setpoint"]) for e in hold)
            assert err < TOLERANCE_M, f"{ns}: {err:.3f} m from its setpoint {v['setpoint']}"
            speed = max(float(np.linalg.norm(e.v_world_m_s)) for e in hold)
            assert speed < 0.1, f"{ns} still moving at {speed:.2f} m/s: not hovering"
            # The sim's typed outcome: no crash, no touchdown, and the altitude it reports lost is the
            # commanded descent (uav2: 1.5 m -> 1.2 m, none for uav1's climb) within the hover tolerance, and
            # the tilt stays that of a gentle repositioning.
            assert statuses[ns], f"no sim_status from {ns}"
            last = statuses[ns][-1]
            assert not (last.crashed or last.ground_contact or last.loss_of_control), last
            descent = max(0.0, v["start"][2] - v["setpoint"][2])
            assert abs(last.max_altitude_loss_m - descent) < TOLERANCE_M, (ns, last.max_altitude_loss_m, descent)
            assert last.peak_tilt_rad < math.radians(30), (ns, math.degrees(last.peak_tilt_rad))
            late = [s for s in states[ns] if s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec >= hold[0].stamp_s]
            assert late and all(s.mode == ControllerState.NOMINAL for s in late), \
                f"{ns}: modes {sorted({s.mode for s in late})} (its risk node must be heard: NOMINAL, not DEGRADED)"

        # Isolation: every name a vehicle's node uses is under its own namespace.
        for launcher in launchers:
            ns = launcher.graph.namespace
            for spec in launcher.graph.nodes:
                used = names_of(ros.node, spec.name, ns) - GLOBAL_INFRASTRUCTURE
                assert used, f"{ns}/{spec.name} not on the graph"
                stray = sorted(n for n in used if not n.startswith(ns + "/"))
                assert not stray, f"{ns}/{spec.name} uses names outside {ns}: {stray}"
        for ns in VEHICLES:
            info = ros.node.get_publishers_info_by_topic(f"/{ns}/odom")
            assert [(i.node_name, i.node_namespace) for i in info] == [("sim_node", f"/{ns}")]
        topics = {t for t, _ in ros.node.get_topic_names_and_types()}
        for root in ("/odom", "/btc/odom", "/motor_cmd", "/btc/motor_cmd", "/clock"):
            assert ros.node.count_publishers(root) == 0, f"{root} has a publisher"
        assert {"/uav1/clock", "/uav2/clock"} <= topics
    finally:
        for launcher in reversed(launchers):
            launcher.stop()
