"""controller_node's stale-odometry confirmation (node_common.DeferredCall) with either executor, over real DDS.

The stale path is confirmed after the pending subscriptions: a guard condition under the SingleThreadedExecutor,
a task under the EventsExecutor (which refuses guard conditions: the node would exit on its first stale tick).
The test drives the node like a lockstep sim (tick k: /clock + odometry, wait for the answer stamped t_k), then
keeps the clock running without odometry: FAILSAFE 'stale' must come within the node's own timeout.
"""

from __future__ import annotations

import pytest
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from btc_common.node_common import control_qos, status_qos
from btc_common.odometry import s_to_stamp, stamp_to_s
from btc_controller.params import load_controller_params
from btc_msgs.msg import ControllerState, RiskEstimate

pytestmark = pytest.mark.integration

SUP = load_controller_params().supervisor
DT = 0.01
WAIT_S = 20.0  # deadline for one answer on a loaded machine (not a timing assertion)


def odom(t: float) -> Odometry:
    o = Odometry()
    o.header.stamp = s_to_stamp(t)
    o.header.frame_id, o.child_frame_id = "map", "base_link"
    o.pose.pose.position.z = 2.0
    o.pose.pose.orientation.w = 1.0
    return o


@pytest.mark.parametrize("executor", ["single", "events"])
def test_stale_odometry_is_confirmed_and_answered_with_failsafe(ros, launch_node, executor):
    ctrl = launch_node("btc_controller", "controller_node", parameters={"use_sim_time": True, "executor": executor})
    pub_clock = ros.node.create_publisher(Clock, "/clock", status_qos())
    pub_odom = ros.node.create_publisher(Odometry, "/btc/odom", control_qos())
    pub_risk = ros.node.create_publisher(RiskEstimate, "/btc/risk", control_qos())
    states = ros.collect(ControllerState, "/btc/controller_state", 1000)
    for pub in (pub_clock, pub_odom, pub_risk):
        ros.wait_for_subscriber(pub, 30.0)
    ros.wait_for_publishers("/btc/motor_cmd", "/btc/controller_state")

    def answered(t: float) -> bool:
        assert ctrl.alive(), ctrl.output()[-3000:]
        return any(abs(stamp_to_s(s.header.stamp) - t) < 1e-6 for s in states)

    k = 0
    for _ in range(30):  # healthy ticks, each answered before the next
        k += 1
        t = round(k * DT, 9)
        pub_clock.publish(Clock(clock=s_to_stamp(t)))
        pub_odom.publish(odom(t))
        r = RiskEstimate()
        r.header.stamp = s_to_stamp(t)
        r.probability = 0.05
        pub_risk.publish(r)
        ros.spin_until(lambda t=t: answered(t), WAIT_S, f"the answer to t = {t:.2f}")
    t_stop = t
    for _ in range(200):  # the clock alone, at the stream's pace, until FAILSAFE
        stale = [s for s in states if stamp_to_s(s.header.stamp) > t_stop + 1e-9 and s.mode == ControllerState.FAILSAFE]
        if stale:
            break
        k += 1
        pub_clock.publish(Clock(clock=s_to_stamp(round(k * DT, 9))))
        ros.spin_for(DT)
    assert stale, f"no FAILSAFE after odometry stopped; last {[s.mode_cause for s in states[-3:]]}\n{ctrl.output()}"
    assert "stale" in stale[0].mode_cause, stale[0].mode_cause
    assert stamp_to_s(stale[0].header.stamp) - t_stop <= SUP.odom_timeout_s + 3 * DT  # the node's own timeout
    assert ctrl.alive(), ctrl.output()[-3000:]
    assert "Guard conditions not supported" not in ctrl.output()
