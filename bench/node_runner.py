#!/usr/bin/env python3
"""Run one BTC node with a chosen rclpy executor (kept for old command lines; the nodes choose it themselves now).

    python bench/node_runner.py --executor events btc_controller.controller_node:ControllerNode --ros-args ...

The installed sim_node, risk_node and controller_node take the executor from their ``executor`` parameter
(btc_common.node_common.run_node; the ``/**/<node>`` section of their package YAML): this appends
``-p executor:=<kind>`` and calls run_node, exactly what ``--ros-args -p executor:=events`` on the installed
executable does. bench_graph.py sets the parameter through the graph (GraphSpec.with_executor) instead.
"""

from __future__ import annotations

import importlib
import sys


def main() -> int:
    argv = sys.argv[1:]
    kind = "single"
    if argv[:1] == ["--executor"]:
        kind, argv = argv[1], argv[2:]
    if kind not in ("single", "events"):
        raise SystemExit(f"unknown executor {kind!r} (single | events)")
    target, ros_args = argv[0], argv[1:]
    module, cls = target.split(":")
    from btc_common import node_common

    factory = getattr(importlib.import_module(module), cls)
    return node_common.run_node(factory, [sys.argv[0], *ros_args, "--ros-args", "-p", f"executor:={kind}"])


if __name__ == "__main__":
    sys.exit(main())
