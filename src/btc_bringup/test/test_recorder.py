"""The recorder under sim time records a lockstep sim from its first state on.

A lockstep sim publishes its first state (t = 0) once odom has its subscribers, and /clock does not move
before the graph answers. The recorder used to discover topics on a timer of its node clock: under
use_sim_time that timer waits for /clock, so it never subscribed to odom before the graph had moved, and
the demo bags (and the replay fixture) began 0.2 s late.
"""

from __future__ import annotations

import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock

from btc_bringup.bag_io import read_bag
from btc_common.odometry import stamp_to_s


@pytest.mark.integration
def test_recorder_under_sim_time_records_the_lockstep_sims_first_state(ros, launch_node, tmp_path):
    bag = tmp_path / "bag"
    clocks = ros.collect(Clock, "/clock", 100)
    recorder = launch_node("btc_bringup", "recorder", parameters={
        "output_dir": str(bag), "use_sim_time": True, "topics": ["/clock", "odom"]})
    # Started after the recorder's first look at the graph: odom is then found only by the discovery timer.
    ros.spin_until(lambda: " topics into " in recorder.output(), 30.0, "the recorder to start")
    # The only odom subscriber is the recorder: the sim's first state waits for it. Nothing answers the
    # state, so the sim re-publishes it (t = 0) every lockstep_timeout_s.
    sim = launch_node("btc_dynamics_sim", "sim_node", parameters={
        "lockstep": True, "lockstep_min_subscribers": 1, "lockstep_timeout_s": 0.2})
    ros.spin_until(lambda: "recording /btc/odom" in recorder.output(), 30.0, "the recorder to subscribe to odom")
    ros.spin_until(lambda: len(clocks) >= 3, 30.0, "the sim's first state, published three times")
    assert recorder.stop() == 0, recorder.output()
    stamps = [stamp_to_s(deserialize_message(r.data, Odometry).header.stamp) for r in read_bag(bag, ["/btc/odom"])]
    assert stamps, "no odometry in the bag"
    assert stamps[0] == 0.0, stamps[:3]
    assert all(stamp_to_s(c.clock) == 0.0 for c in clocks), "the lockstep sim moved without an answer"
    assert sim.alive()
