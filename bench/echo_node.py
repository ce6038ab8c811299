#!/usr/bin/env python3
"""The bare rclpy echo of bench_graph's latency pair: odometry in, its header out, nothing else.

    python bench/echo_node.py [--executor single|events] --ros-args -r __ns:=/btc

Subscribes ``odom`` (nav_msgs/Odometry) and publishes the message's std_msgs/Header on ``odom_echo``,
both with the control QoS (keep-last 1, reliable), in one process spinning one executor: what one DDS hop
through a Python node costs without any controller work. Compared with controller_node on the same
odometry stream (bench_graph.py).
"""

from __future__ import annotations

import sys


def main() -> int:
    argv = sys.argv[1:]
    kind = "single"
    if argv[:1] == ["--executor"]:
        kind, argv = argv[1], argv[2:]
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from std_msgs.msg import Header

    from btc_common.node_common import control_qos

    rclpy.init(args=[sys.argv[0], *argv])
    node = rclpy.create_node("odom_echo")
    pub = node.create_publisher(Header, "odom_echo", control_qos())
    node.create_subscription(Odometry, "odom", lambda m: pub.publish(m.header), control_qos())
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        if kind == "events":  # its spin() busy-loops without dispatching (bench/node_runner.py): spin_once
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
