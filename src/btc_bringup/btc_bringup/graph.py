"""The node graph description (config/graph.yaml): which executables, params files, overrides, remaps.

One YAML describes the whole graph; the launcher (here) and the standard launch file (launch/, for a real Jazzy
install) are both built from it. No rclpy import. Every node runs in the graph's ``namespace`` (default ``btc``)
with relative topic names, so a second vehicle is the same graph under another namespace
(:meth:`GraphSpec.with_namespace`); ``ready_topics`` resolve the same way (``/clock`` stays global).
``one_process: true`` runs the nodes that name a ``plugin`` in one ``graph_container`` process
(btc_bringup.container), each keeping its name, namespace, params files, overrides and remaps.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from btc_common.params_io import ParameterError

from .processes import normalize_namespace, resolve_executable, resolve_topic, ros_args

DEFAULT_NAMESPACE = "btc"


@dataclass(frozen=True)
class NodeSpec:
    name: str
    package: str
    executable: str
    params_files: tuple[str, ...] = ()  # 'pkg:relative/path' in the package share dir, or a path
    parameters: dict[str, Any] = field(default_factory=dict)
    remaps: dict[str, str] = field(default_factory=dict)
    ready_topics: tuple[str, ...] = ()  # topics the node publishes; it is up once they are discovered
    required: bool = True  # a required node that exits ends the whole graph
    namespace: str = "/" + DEFAULT_NAMESPACE  # the graph's namespace, absolute
    # Scheduling niceness (-20..19) the process starts with, through coreutils `nice` (the launch file uses
    # the same as the Node's prefix). Negative values need CAP_SYS_NICE; without it `nice` says so in the
    # node's log and the node runs at 0. Flight-critical nodes sit above background work on a busy computer.
    nice: int = 0
    # The node class, 'module:Class' (its constructor takes rclpy Node keyword arguments): what the one-process
    # graph (graph_container) builds. '' = the node only runs as its own executable.
    plugin: str = ""

    def resolved_params_files(self) -> list[Path]:
        return [resolve_share_path(f) for f in self.params_files]

    def resolve(self, topic: str) -> str:
        """Fully qualified name of ``topic`` as this node sees it: expanded in its namespace, then remapped."""
        remaps = {resolve_topic(a, self.namespace, self.name): resolve_topic(b, self.namespace, self.name)
                  for a, b in self.remaps.items() if not a.startswith("__")}
        name = resolve_topic(topic, self.namespace, self.name)
        return remaps.get(name, name)

    def resolved_ready_topics(self) -> tuple[str, ...]:
        return tuple(self.resolve(t) for t in self.ready_topics)

    def ros_arguments(self, overrides_dir: str | Path) -> list[str]:
        """The node's ``--ros-args`` block: name, namespace, params files, overrides (a file in overrides_dir)."""
        return ros_args(self.name, self.resolved_params_files(), self.parameters, self.remaps, overrides_dir,
                        namespace=self.namespace)

    def argv(self, overrides_dir: str | Path) -> list[str]:
        exe = resolve_executable(self.package, self.executable)
        prefix = ["nice", "-n", str(self.nice)] if self.nice else []
        return [*prefix, str(exe), *self.ros_arguments(overrides_dir)]


@dataclass(frozen=True)
class GraphSpec:
    nodes: tuple[NodeSpec, ...]
    use_sim_time: bool
    settle_s: float = 0.0  # wall seconds after each node is up, so its subscriptions match before the next starts
    namespace: str = "/" + DEFAULT_NAMESPACE  # absolute; every node runs in it
    one_process: bool = False  # the nodes with a plugin in one graph_container process (module docstring)

    def __post_init__(self):
        object.__setattr__(self, "namespace", normalize_namespace(self.namespace))
        object.__setattr__(self, "nodes", tuple(replace(n, namespace=self.namespace) for n in self.nodes))

    def with_namespace(self, namespace: str) -> GraphSpec:
        """The same graph under another namespace ('uav2' -> every relative name under /uav2)."""
        return replace(self, namespace=namespace)

    def resolve(self, topic: str) -> str:
        """Fully qualified name of a (relative) topic of this graph: 'odom' -> '/btc/odom'."""
        return resolve_topic(topic, self.namespace)

    def node(self, name: str) -> NodeSpec:
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(f"no node '{name}' in the graph (nodes: {', '.join(n.name for n in self.nodes)})")

    def with_parameters(self, overrides: dict[str, dict[str, Any]]) -> GraphSpec:
        """Overrides per node name: {'sim_node': {'lockstep': True}}."""
        names = {n.name for n in self.nodes}
        for key in overrides:
            if key not in names:
                raise ParameterError(key, f"no such node in the graph (nodes: {', '.join(sorted(names))})")
        nodes = tuple(replace(n, parameters={**n.parameters, **overrides.get(n.name, {})}) for n in self.nodes)
        return replace(self, nodes=nodes)

    def without(self, *names: str) -> GraphSpec:
        return replace(self, nodes=tuple(n for n in self.nodes if n.name not in names))

    def with_remaps(self, remaps: dict[str, str]) -> GraphSpec:
        """Remap rules added to every node, e.g. {'/clock': 'clock'}: a vehicle with its own (lockstep) sim
        keeps its sim time to itself, /<ns>/clock, so two simulated vehicles do not share one /clock."""
        return replace(self, nodes=tuple(replace(n, remaps={**n.remaps, **remaps}) for n in self.nodes))

    def with_one_process(self, one_process: bool = True) -> GraphSpec:
        """The same graph with its plugin nodes in one process (True) or a process per node (False)."""
        return replace(self, one_process=bool(one_process))

    def with_executor(self, executor: str) -> GraphSpec:
        """Every node spins ``executor`` (single | events): its ``executor`` parameter (btc_common.node_common)."""
        return self.with_parameters({n.name: {"executor": executor} for n in self.nodes})

    def contained(self) -> tuple[NodeSpec, ...]:
        """The nodes that run in the one graph_container process (none unless one_process)."""
        return tuple(n for n in self.nodes if n.plugin) if self.one_process else ()

    def to_dict(self) -> dict[str, Any]:
        """The graph as a graph YAML document (load_graph of it gives this graph back)."""
        nodes = []
        for n in self.nodes:
            d: dict[str, Any] = {"name": n.name, "package": n.package, "executable": n.executable}
            for key, value, empty in (("plugin", n.plugin, ""), ("nice", n.nice, 0),
                                      ("params_files", list(n.params_files), []),
                                      ("parameters", dict(n.parameters), {}), ("remaps", dict(n.remaps), {}),
                                      ("ready_topics", list(n.ready_topics), []), ("required", n.required, True)):
                if value != empty:
                    d[key] = value
            nodes.append(d)
        return {"namespace": self.namespace, "use_sim_time": self.use_sim_time, "settle_s": self.settle_s,
                "one_process": self.one_process, "nodes": nodes}

    def write(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))
        return path

    def with_node(self, node: NodeSpec, first: bool = False) -> GraphSpec:
        """The graph plus ``node`` (run in the graph's namespace), started first or last."""
        return replace(self, nodes=(node, *self.nodes) if first else (*self.nodes, node))


_NODE_KEYS = {"name", "package", "executable", "params_files", "parameters", "remaps", "ready_topics", "required",
              "nice", "plugin"}
_GRAPH_KEYS = {"nodes", "use_sim_time", "settle_s", "namespace", "one_process"}


def resolve_share_path(spec: str) -> Path:
    """'pkg:config/x.yaml' -> <share of pkg>/config/x.yaml; anything else is a filesystem path."""
    if ":" in spec and not spec.startswith("/"):
        pkg, rel = spec.split(":", 1)
        from ament_index_python.packages import get_package_share_directory

        path = Path(get_package_share_directory(pkg)) / rel
    else:
        path = Path(spec)
    if not path.is_file():
        raise ParameterError(spec, f"params file {path} does not exist")
    return path


def load_graph(path: str | Path) -> GraphSpec:
    doc = yaml.safe_load(Path(path).read_text())
    if not isinstance(doc, dict) or set(doc) - _GRAPH_KEYS or "nodes" not in doc:
        raise ParameterError(str(path), "graph file needs 'nodes' (and optionally 'use_sim_time', 'settle_s', "
                                        "'namespace', 'one_process') only")
    one_process = doc.get("one_process", False)
    if not isinstance(one_process, bool):
        raise ParameterError("one_process", f"must be true or false, got {one_process!r}")
    use_sim_time = bool(doc.get("use_sim_time", False))
    namespace = doc.get("namespace", DEFAULT_NAMESPACE)
    if not isinstance(namespace, str) or not _valid_namespace(namespace):
        raise ParameterError("namespace", f"'{namespace}' is not a ROS namespace (letters, digits, _ and /; "
                                          "'' or '/' for the root)")
    nodes = []
    for i, raw in enumerate(doc["nodes"]):
        where = f"nodes[{i}]"
        if not isinstance(raw, dict):
            raise ParameterError(where, "must be a mapping")
        unknown = set(raw) - _NODE_KEYS
        if unknown:
            valid = ", ".join(sorted(_NODE_KEYS))
            raise ParameterError(f"{where}.{sorted(unknown)[0]}", f"unknown key (valid: {valid})")
        for key in ("name", "package", "executable"):
            if not isinstance(raw.get(key), str) or not raw[key]:
                raise ParameterError(f"{where}.{key}", "missing or not a string")
        nice = raw.get("nice", 0)
        if isinstance(nice, bool) or not isinstance(nice, int) or not -20 <= nice <= 19:
            raise ParameterError(f"{where}.nice", f"must be an integer in [-20, 19], got {nice!r}")
        plugin = raw.get("plugin", "")
        if not isinstance(plugin, str) or (plugin and not _valid_plugin(plugin)):
            raise ParameterError(f"{where}.plugin", f"must be 'module:Class', got {plugin!r}")
        params = dict(raw.get("parameters") or {})
        if use_sim_time and raw["name"] != "sim_node":
            params.setdefault("use_sim_time", True)
        nodes.append(NodeSpec(
            name=raw["name"], package=raw["package"], executable=raw["executable"],
            params_files=tuple(raw.get("params_files") or ()), parameters=params,
            remaps=dict(raw.get("remaps") or {}), ready_topics=tuple(raw.get("ready_topics") or ()),
            required=bool(raw.get("required", True)), nice=nice, plugin=plugin))
    names = [n.name for n in nodes]
    if len(set(names)) != len(names):
        raise ParameterError(str(path), f"duplicate node names in {names}")
    settle_s = float(doc.get("settle_s", 0.0))
    if not 0.0 <= settle_s <= 10.0:
        raise ParameterError("settle_s", "must be in [0, 10] s")
    return GraphSpec(nodes=tuple(nodes), use_sim_time=use_sim_time, settle_s=settle_s, namespace=namespace,
                     one_process=one_process)


def _valid_plugin(plugin: str) -> bool:
    module, sep, cls = plugin.partition(":")
    return bool(sep) and all(p.isidentifier() for p in module.split(".")) and cls.isidentifier()


def _valid_namespace(namespace: str) -> bool:
    parts = namespace.strip("/").split("/") if namespace.strip("/") else []
    return all(p and (p[0].isalpha() or p[0] == "_") and all(c.isalnum() or c == "_" for c in p) for p in parts)


def default_graph_path() -> Path:
    return resolve_share_path("btc_bringup:config/graph.yaml")
