#!/usr/bin/env python3
"""Run one BTC node with a chosen rclpy executor (bench only: the installed nodes always spin a
SingleThreadedExecutor through btc_common.node_common.run_node).

    python bench/node_runner.py --executor events btc_controller.controller_node:ControllerNode --ros-args ...

``--executor single`` is exactly the installed node; ``events`` swaps rclpy.experimental.EventsExecutor
into run_node (everything else, parameters and shutdown, stays run_node's) and stands in for the guard
condition it does not support (see TaskGuard). bench_graph.py starts the
graph's nodes through this to compare the two executors in lockstep and real time.
"""

from __future__ import annotations

import importlib
import sys


def main() -> int:
    argv = sys.argv[1:]
    kind = "single"
    if argv[:1] == ["--executor"]:
        kind, argv = argv[1], argv[2:]
    target, ros_args = argv[0], argv[1:]
    module, cls = target.split(":")
    from btc_common import node_common

    if kind == "events":
        from rclpy.experimental import EventsExecutor
        from rclpy.node import Node

        made = []

        class SpinOnceLoop:
            """EventsExecutor.spin() of these wheels busy-loops at 100 % CPU without running a single callback
            (and ignores SIGINT / SIGTERM: only SIGKILL stops it); spin_once() dispatches. run_node's spin()
            becomes a spin_once loop while the context is ok."""

            def __init__(self):
                self.ex = EventsExecutor()

            def __getattr__(self, name):
                return getattr(self.ex, name)

            def spin(self):
                import rclpy

                while rclpy.ok(context=self.ex.context):
                    self.ex.spin_once(timeout_sec=0.1)

        def events_executor():
            made.append(SpinOnceLoop())
            return made[-1]

        class TaskGuard:
            """EventsExecutor refuses guard conditions ("Guard conditions not supported", raised by spin():
            the node then exits and the graph gets no replies). controller_node's one guard (the stale-odometry
            confirmation, run after what is already waiting) becomes a task queued behind the pending events."""

            def __init__(self, callback):
                self.callback = callback

            def trigger(self):
                made[-1].create_task(self.callback)

            def destroy(self):
                pass

        node_common.SingleThreadedExecutor = events_executor
        Node.create_guard_condition = lambda self, callback, callback_group=None: TaskGuard(callback)
    elif kind != "single":
        raise SystemExit(f"unknown executor {kind!r} (single | events)")
    factory = getattr(importlib.import_module(module), cls)
    return node_common.run_node(factory, [sys.argv[0], *ros_args])


if __name__ == "__main__":
    sys.exit(main())
