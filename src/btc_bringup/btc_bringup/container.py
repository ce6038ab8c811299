"""graph_container: several nodes of the graph in ONE process (like a ROS 2 component container).

    ros2 run btc_bringup graph_container [GRAPH] [--nodes sim_node,risk_node,controller_node]
        [--set NODE.PARAM=VALUE] [--namespace NS] [--remap FROM:=TO] [--executor single|events]

Builds each node of the graph YAML (default: btc_bringup's config/graph.yaml) that names a ``plugin``
(``module:Class``) in one rclpy context and spins them in one executor (btc_common.node_common.run_nodes), each
with exactly the ``--ros-args`` its own process would get from the launcher, as node-local arguments; Fast DDS
delivers their messages inside the process. The nodes must agree on ``executor`` (``--executor`` sets it for
all). The trade-off against separate processes: docs/running.md, "Executors and the one-process graph".
"""

from __future__ import annotations

import argparse
import importlib
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from btc_common.node_common import EXIT_BAD_PARAMETERS, check_ros_command_line, run_nodes
from btc_common.node_executors import EXECUTORS
from btc_common.params_io import ParameterError

from .graph import GraphSpec, NodeSpec, default_graph_path, load_graph


def node_class(plugin: str) -> type:
    """The class of a plugin name 'module:Class' (ParameterError naming the plugin if it does not import)."""
    module, _, cls = plugin.partition(":")
    try:
        return getattr(importlib.import_module(module), cls)
    except (ImportError, AttributeError) as exc:
        raise ParameterError("plugin", f"cannot load {plugin!r}: {exc}") from exc


def node_factory(spec: NodeSpec, overrides_dir: str | Path):
    """A callable building ``spec``'s node with its own ros arguments (none of the process's global ones)."""

    def build():
        cli_args = spec.ros_arguments(overrides_dir)
        check_ros_command_line(cli_args)  # its params files and -p rules, named like the node's own process does
        return node_class(spec.plugin)(cli_args=cli_args, use_global_arguments=False)

    return build


def contained_nodes(graph: GraphSpec, names: Sequence[str] | None = None) -> list[NodeSpec]:
    """The plugin nodes of ``graph`` (those of ``names`` only, in the graph's order)."""
    plugins = [n for n in graph.nodes if n.plugin]
    if names:
        known = {n.name for n in plugins}
        for name in names:
            if name not in known:
                raise ParameterError("--nodes", f"no node {name!r} with a plugin in the graph "
                                                f"(plugin nodes: {', '.join(sorted(known)) or 'none'})")
        plugins = [n for n in plugins if n.name in names]
    if not plugins:
        raise ParameterError("--nodes", "no node of the graph names a plugin")
    return plugins


def main(argv: Sequence[str] | None = None) -> int:
    from .launcher import parse_remaps, parse_set

    argv = list(sys.argv[1:] if argv is None else argv)
    ours, ros = (argv[:argv.index("--ros-args")], argv[argv.index("--ros-args"):]) if "--ros-args" in argv \
        else (argv, [])
    ap = argparse.ArgumentParser(prog="graph_container", description=__doc__.split("\n\n")[0])
    ap.add_argument("graph", nargs="?", help="graph YAML (default: btc_bringup's config/graph.yaml)")
    ap.add_argument("--nodes", default="", help="comma-separated node names (default: every node with a plugin)")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", help="parameter override")
    ap.add_argument("--namespace", help="namespace of every node (default: the graph file's)")
    ap.add_argument("--remap", action="append", default=[], metavar="FROM:=TO", help="remap rule for every node")
    ap.add_argument("--executor", choices=EXECUTORS, help="executor of the process (sets every node's executor)")
    args = ap.parse_args(ours)
    try:
        graph = load_graph(args.graph or default_graph_path()).with_parameters(parse_set(args.set))
        if args.namespace is not None:
            graph = graph.with_namespace(args.namespace)
        graph = graph.with_remaps(parse_remaps(args.remap))
        if args.executor:
            graph = graph.with_executor(args.executor)
        specs = contained_nodes(graph, [n for n in args.nodes.split(",") if n])
    except (ParameterError, OSError) as exc:
        print(f"[FATAL] graph_container: {exc}", file=sys.stderr, flush=True)
        return EXIT_BAD_PARAMETERS
    with tempfile.TemporaryDirectory(prefix="graph_container_") as overrides_dir:
        return run_nodes([node_factory(s, overrides_dir) for s in specs], [sys.argv[0], *ros])


if __name__ == "__main__":
    sys.exit(main())
