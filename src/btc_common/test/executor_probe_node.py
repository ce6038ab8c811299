"""A real node run by btc_common.node_common.run_node for test_run_node_executors.py (not a test module).

    python executor_probe_node.py --ros-args -p executor:=events -r __ns:=/t

Subscribes ``ping`` (std_msgs/Header) and answers each on ``pong`` twice: at once (frame_id 'direct') and
through a DeferredCall (frame_id 'deferred'), so both the executor's callbacks and the deferred path run.
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from std_msgs.msg import Header

from btc_common.node_common import control_qos, run_node, status_qos
from btc_common.node_executors import DeferredCall


class ProbeNode(Node):
    def __init__(self):
        super().__init__("executor_probe", automatically_declare_parameters_from_overrides=True)
        self.pub = self.create_publisher(Header, "pong", status_qos())
        self.pending: Header | None = None
        self.deferred = DeferredCall(self, self.on_deferred)
        self.create_subscription(Header, "ping", self.on_ping, control_qos())

    def on_ping(self, msg: Header) -> None:
        self.pub.publish(Header(stamp=msg.stamp, frame_id="direct"))
        self.pending = msg
        self.deferred.trigger()

    def on_deferred(self) -> None:
        if self.pending is not None:
            self.pub.publish(Header(stamp=self.pending.stamp, frame_id="deferred"))
            self.pending = None


if __name__ == "__main__":
    sys.exit(run_node(ProbeNode))
