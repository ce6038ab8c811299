"""The graph on the system clock, as beside a real vehicle: stamps of ~1.8e9 s pass every node exactly; and
with the flight nodes' inputs best effort.

sim_node in real time with ``stamp_clock: system`` (no /clock), risk_node and controller_node on system time
(use_sim_time false). Float seconds are ~240 ns apart at such stamps, so a node that rebuilt its output's stamp
from seconds would break the risk node's exact pairing of controller_state with odometry: no risk, DEGRADED.
"""

from __future__ import annotations

import time

import pytest
from nav_msgs.msg import Odometry

from btc_common.odometry import stamp_to_ns
from btc_msgs.msg import ControllerState, MotorCommands, RiskEstimate

pytestmark = pytest.mark.integration


def test_flight_nodes_on_the_system_clock_pair_exactly_and_fly_nominal(ros, launch_node):
    launch_node("btc_dynamics_sim", "sim_node", parameters={"stamp_clock": "system"})
    launch_node("btc_frontend", "risk_node", parameters={"use_sim_time": False})
    launch_node("btc_controller", "controller_node", parameters={"use_sim_time": False, "node.sync_risk": False})
    odoms = ros.collect(Odometry, "/btc/odom", 1000)
    states = ros.collect(ControllerState, "/btc/controller_state", 1000)
    cmds = ros.collect(MotorCommands, "/btc/motor_cmd", 1000)
    risks = ros.collect(RiskEstimate, "/btc/risk", 1000)
    ros.spin_until(lambda: len(risks) >= 50 and any(s.mode == ControllerState.NOMINAL for s in states[-20:]), 120.0,
                   "50 risk estimates and NOMINAL on the system clock")
    odom_ns = {stamp_to_ns(o.header.stamp) for o in odoms}
    assert min(odom_ns) > 1e18 and abs(min(odom_ns) / 1e9 - time.time()) < 300  # system time, not sim time
    state_ns = [stamp_to_ns(s.header.stamp) for s in states[-100:]]
    # every tick answered a sample this probe saw (the probe may have missed early ones): exact stamps
    seen = [t for t in state_ns if t >= min(odom_ns)]
    assert seen and all(t in odom_ns for t in seen)
    cmd_ns = [stamp_to_ns(c.header.stamp) for c in cmds[-50:]]
    assert all(t in odom_ns for t in cmd_ns if t >= min(odom_ns))
    # the sim's stamps are integer ns on its grid: most do not survive a round trip through float seconds
    assert sum(int(round((t / 1e9) * 1e9)) != t for t in odom_ns) > len(odom_ns) // 4
    assert all(stamp_to_ns(r.header.stamp) in odom_ns for r in risks[-50:])  # risk stamped t_k of its window
    assert states[-1].mode == ControllerState.NOMINAL and not states[-1].risk_from_rule, states[-1].mode_cause


def _reliability(ros, topic: str, subscriptions: bool) -> dict[str, str]:
    node = ros.node
    infos = (node.get_subscriptions_info_by_topic if subscriptions else node.get_publishers_info_by_topic)(topic)
    return {i.node_name: i.qos_profile.reliability.name for i in infos}


def test_best_effort_inputs_take_reliable_writers_and_fly_nominal(ros, launch_node):
    """best_effort_input on both flight nodes: their subscriptions are best effort, every writer stays reliable
    (this probe's reliable readers still match), and the risk still pairs and flies NOMINAL."""
    launch_node("btc_dynamics_sim", "sim_node", parameters={"stamp_clock": "system"})
    risk = launch_node("btc_frontend", "risk_node", parameters={"use_sim_time": False, "best_effort_input": True})
    ctrl = launch_node("btc_controller", "controller_node", parameters={"use_sim_time": False,
                                                                        "node.sync_risk": False,
                                                                        "node.best_effort_input": True})
    states = ros.collect(ControllerState, "/btc/controller_state", 1000)
    risks = ros.collect(RiskEstimate, "/btc/risk", 1000)
    ros.spin_until(lambda: len(risks) >= 50 and any(s.mode == ControllerState.NOMINAL for s in states[-20:]), 120.0,
                   "50 risk estimates and NOMINAL with best-effort inputs")
    assert states[-1].mode == ControllerState.NOMINAL and not states[-1].risk_from_rule, states[-1].mode_cause
    probe = ros.node.get_name()
    assert _reliability(ros, "/btc/odom", True) == {"risk_node": "BEST_EFFORT", "controller_node": "BEST_EFFORT"}
    assert _reliability(ros, "/btc/risk", True) == {"controller_node": "BEST_EFFORT", probe: "RELIABLE"}
    assert _reliability(ros, "/btc/controller_state", True) == {"risk_node": "BEST_EFFORT", probe: "RELIABLE"}
    for topic, writer in (("/btc/odom", "sim_node"), ("/btc/risk", "risk_node"),
                          ("/btc/controller_state", "controller_node"), ("/btc/motor_cmd", "controller_node")):
        assert _reliability(ros, topic, False) == {writer: "RELIABLE"}, topic
    # and they stop on SIGINT as any node does (exit 0, not the SIGTERM / SIGKILL that follow a hang)
    assert ctrl.stop() == 0, ctrl.output()
    assert risk.stop() == 0, risk.output()
