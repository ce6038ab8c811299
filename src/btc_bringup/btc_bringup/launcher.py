"""launch_graph: start the BTC node graph from its YAML description, as separate processes.

ros2 launch is not installable from the package index, so this small launcher does what it would: it starts each
node's installed executable (resolved like `ros2 run`) with its params files, overrides and remaps, waits until
the node publishes its ready topics, forwards SIGINT/SIGTERM, reports a node that dies and tears the graph down
with no orphans (one process group per node). `--namespace uav2` starts a second vehicle; `--one-process` (or
`one_process: true` in the YAML) runs the plugin nodes in one graph_container; `--executor single|events` sets
every node's executor. On a real Jazzy install launch/btc_graph.launch.py builds the same graph from the YAML.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import rclpy
import yaml
from rclpy.node import Node

from btc_common.params_io import ParameterError

from .graph import GraphSpec, NodeSpec, default_graph_path, load_graph
from .processes import LaunchError, NodeProcess, resolve_executable

CONTAINER = "graph_container"  # btc_bringup's executable running the one-process graph


class Launcher:
    """Context manager owning the graph's processes."""

    def __init__(self, graph: GraphSpec, log_dir: str | Path, ready_timeout_s: float = 30.0, verbose: bool = True):
        self.graph = graph
        self.log_dir = Path(log_dir)
        self.ready_timeout_s = ready_timeout_s
        self.verbose = verbose
        self.procs: dict[str, NodeProcess] = {}
        self.exit_codes: dict[str, int | None] = {}  # each node's exit status, once stopped (stop, __exit__)
        self._probe: Node | None = None
        self._own_rclpy = False

    # -------------------------------------------------------------- lifecycle
    def __enter__(self) -> Launcher:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def check_exited_cleanly(self, name: str) -> None:
        """After the stop: LaunchError unless node ``name`` exited with status 0 (a recorder that did not close
        its bag, a node that crashed on the signal), with the tail of its output."""
        rc = self.exit_codes.get(name)
        if rc != 0:
            raise LaunchError(f"{name} exited with {rc} when stopped:\n{tail(self.procs[name].output())}")

    def log(self, text: str) -> None:
        if self.verbose:
            print(f"[launch_graph] {text}", flush=True)

    def start(self, only: Sequence[str] | None = None) -> None:
        if not rclpy.ok():
            rclpy.init()
            self._own_rclpy = True
        self._probe = rclpy.create_node("btc_launcher_probe", namespace=self.graph.namespace)
        contained = [n for n in self.graph.contained() if only is None or n.name in only]
        for spec in self.graph.nodes:
            if only is not None and spec.name not in only:
                continue
            if spec in contained:
                if spec is contained[0]:
                    self.start_container(contained)
                continue
            self.start_node(spec)

    def container_argv(self, specs: Sequence[NodeSpec]) -> list[str]:
        """graph_container over this graph (written to the log dir) for ``specs``, at their highest priority."""
        path = self.graph.write(self.log_dir / f"{CONTAINER}.graph.yaml")
        nice = min(s.nice for s in specs)
        prefix = ["nice", "-n", str(nice)] if nice else []
        return [*prefix, str(resolve_executable("btc_bringup", CONTAINER)), str(path),
                "--nodes", ",".join(s.name for s in specs)]

    def start_container(self, specs: Sequence[NodeSpec]) -> NodeProcess:
        """One process for ``specs``: each of their names maps to it in procs (stopping one stops them all)."""
        argv = self.container_argv(specs)
        proc = NodeProcess(CONTAINER, argv, self.log_dir / f"{CONTAINER}.log").start()
        for spec in specs:
            self.procs[spec.name] = proc
        self.log(f"started {', '.join(s.name for s in specs)} in one process (pid {proc.pid}): {' '.join(argv)}")
        for spec in specs:
            self.wait_ready(spec, proc)
        time.sleep(self.graph.settle_s)
        return proc

    def start_node(self, spec: NodeSpec) -> NodeProcess:
        argv = spec.argv(self.log_dir)
        proc = NodeProcess(spec.name, argv, self.log_dir / f"{spec.name}.log").start()
        self.procs[spec.name] = proc
        self.log(f"started {spec.name} (pid {proc.pid}): {' '.join(argv)}")
        self.wait_ready(spec, proc)
        time.sleep(self.graph.settle_s)
        return proc

    def wait_ready(self, spec: NodeSpec, proc: NodeProcess) -> None:
        deadline = time.monotonic() + self.ready_timeout_s
        missing = set(spec.resolved_ready_topics())
        while missing:
            rc = proc.poll()
            if rc is not None:
                raise LaunchError(f"node {spec.name} exited with {rc} during start-up:\n{tail(proc.output())}")
            if time.monotonic() > deadline:
                raise LaunchError(f"node {spec.name} not up after {self.ready_timeout_s:.0f} s: "
                                  f"topics {sorted(missing)} not discovered\n{tail(proc.output())}")
            try:
                published = {t for t, _ in self._probe.get_publisher_names_and_types_by_node(spec.name,
                                                                                              spec.namespace)}
            except Exception:  # node not discovered yet (rclpy raises NodeNameNonExistentError)
                published = set()
            missing -= published
            time.sleep(0.05)
        self.log(f"{spec.namespace.rstrip('/')}/{spec.name} is up")

    def dead_nodes(self) -> dict[str, int]:
        """Required nodes that exited, with their exit codes."""
        out = {}
        for spec in self.graph.nodes:
            proc = self.procs.get(spec.name)
            if proc is not None and spec.required and proc.poll() is not None:
                out[spec.name] = proc.poll()
        return out

    def check_alive(self) -> None:
        dead = self.dead_nodes()
        if dead:
            name, rc = next(iter(dead.items()))
            raise LaunchError(f"node {name} died with exit code {rc}:\n{tail(self.procs[name].output())}")

    def stop_node(self, name: str, timeout_s: float = 5.0) -> int | None:
        proc = self.procs.get(name)
        if proc is None:
            return None
        rc = proc.stop(timeout_s)
        self.log(f"stopped {name} (exit {rc})")
        return rc

    def stop(self) -> dict[str, int | None]:
        codes = {}
        stopped: dict[int, int | None] = {}  # id(process) -> exit code: a container is stopped once
        for name in reversed(list(self.procs)):
            proc = self.procs[name]
            if id(proc) not in stopped:
                stopped[id(proc)] = self.stop_node(name)
            codes[name] = stopped[id(proc)]
        self.exit_codes.update(codes)
        if self._probe is not None:
            self._probe.destroy_node()
            self._probe = None
        if self._own_rclpy and rclpy.ok():
            rclpy.try_shutdown()
            self._own_rclpy = False
        return codes

    def spin_until_done(self, poll_s: float = 0.1) -> None:
        """Block until a required node exits (raises LaunchError) or a signal arrives."""
        while True:
            self.check_alive()
            time.sleep(poll_s)


def tail(text: str, lines: int = 25) -> str:
    return "\n".join("    | " + ln for ln in text.splitlines()[-lines:])


def parse_set(values: Sequence[str]) -> dict[str, dict]:
    """['sim_node.lockstep=true'] -> {'sim_node': {'lockstep': True}} (values parsed as YAML)."""
    out: dict[str, dict] = {}
    for item in values:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise ParameterError(item, "expected NODE.PARAM=VALUE")
        key, value = item.split("=", 1)
        node, param = key.split(".", 1)
        out.setdefault(node, {})[param] = yaml.safe_load(value)
    return out


def parse_remaps(values: Sequence[str]) -> dict[str, str]:
    """['/clock:=clock'] -> {'/clock': 'clock'}."""
    out = {}
    for item in values:
        src, sep, dst = item.partition(":=")
        if not sep or not src or not dst:
            raise ParameterError(item, "expected FROM:=TO")
        out[src] = dst
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="launch_graph", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("graph", nargs="?", help="graph YAML (default: btc_bringup's config/graph.yaml)")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="override a node parameter (repeatable), e.g. --set sim_node.lockstep=true")
    ap.add_argument("--without", action="append", default=[], metavar="NODE", help="do not start NODE")
    ap.add_argument("--namespace", help="run the graph in this namespace instead of the graph file's (default btc)")
    ap.add_argument("--remap", action="append", default=[], metavar="FROM:=TO",
                    help="remap rule for every node (repeatable); a second simulated vehicle keeps its own sim "
                         "time with --namespace uav2 --remap /clock:=clock")
    ap.add_argument("--one-process", dest="one_process", action="store_true", default=None,
                    help="run the nodes with a plugin in one process (graph_container); default: the graph's "
                         "one_process")
    ap.add_argument("--separate-processes", dest="one_process", action="store_false",
                    help="one process per node, whatever the graph's one_process says")
    ap.add_argument("--executor", choices=("single", "events"),
                    help="rclpy executor of every node (its executor parameter; default: the package YAMLs')")
    ap.add_argument("--log-dir", default="log/graph", help="per-node log files (default: %(default)s)")
    ap.add_argument("--ready-timeout", type=float, default=30.0, help="seconds to wait for each node")
    args = ap.parse_args(argv)
    try:
        graph = load_graph(args.graph or default_graph_path()).with_parameters(parse_set(args.set))
        graph = graph.without(*args.without)
        if args.namespace is not None:
            graph = graph.with_namespace(args.namespace)
        graph = graph.with_remaps(parse_remaps(args.remap))
        if args.one_process is not None:
            graph = graph.with_one_process(args.one_process)
        if args.executor:
            graph = graph.with_executor(args.executor)
    except (ParameterError, OSError) as exc:
        print(f"launch_graph: {exc}", file=sys.stderr)
        return 2

    def on_signal(signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    launcher = Launcher(graph, args.log_dir, args.ready_timeout)
    try:
        with launcher:
            launcher.log("graph up; Ctrl-C to stop")
            launcher.spin_until_done()
    except KeyboardInterrupt:
        return 0
    except LaunchError as exc:
        print(f"launch_graph: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
