"""Test-session setup and fixtures shared by every test.

DDS isolation: each pytest run gets its own ROS_DOMAIN_ID (random unless the caller set one) and
localhost-only discovery, exported before rclpy is imported so child processes inherit both.
"""

from __future__ import annotations

import os
import random
import time
from collections.abc import Callable

import pytest

os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(1, 100)))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
os.environ.setdefault("PYTHONUNBUFFERED", "1")
os.environ.setdefault("MPLBACKEND", "Agg")


def pytest_report_header(config):
    return f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"


# ---------------------------------------------------------------- topic-level fixtures
# Imported lazily so that pure-core unit tests never need a ROS graph.


def _ros_probe():
    """rclpy context + a probe node and its executor (a generator: set up, yield the probe, tear down)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    rclpy.init()
    node = rclpy.create_node(f"test_probe_{int(time.monotonic() * 1e6) % 1_000_000}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    yield RosProbe(node, executor)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


@pytest.fixture
def ros():
    """rclpy context + a probe node and its executor for the test process."""
    yield from _ros_probe()


class RosProbe:
    def __init__(self, node, executor):
        self.node = node
        self.executor = executor

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float, what: str = "condition") -> None:
        end = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > end:
                raise AssertionError(f"timed out after {timeout_s:.1f} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.005)

    def collect(self, msg_type, topic: str, qos=10) -> list:
        box: list = []
        self.node.create_subscription(msg_type, topic, box.append, qos)
        return box

    def wait_for_publishers(self, *topics: str, timeout_s: float = 30.0) -> None:
        """Until every topic has a publisher on the graph, then a little more for endpoint matching."""
        for topic in topics:
            self.spin_until(lambda t=topic: self.node.count_publishers(t) > 0, timeout_s, f"a publisher on {topic}")
        self.spin_for(0.3)

    def wait_for_subscriber(self, publisher, timeout_s: float = 15.0) -> None:
        self.spin_until(lambda: publisher.get_subscription_count() > 0, timeout_s,
                        f"a subscriber on {publisher.topic_name}")


@pytest.fixture
def launch_node(tmp_path):
    """Start installed executables like `ros2 run PKG EXE --ros-args ...`; all are stopped at teardown.

    Nodes run in the graph's default namespace ``btc`` (so their relative names are /btc/...) unless
    ``namespace`` says otherwise ('' or '/' for the root).
    """
    from btc_bringup.processes import NodeProcess, resolve_executable, ros_args

    started: list = []

    def _start(package: str, executable: str, name: str | None = None, params_files=(), parameters=None,
               remaps=None, namespace: str = "btc") -> NodeProcess:
        name = name or executable
        exe = resolve_executable(package, executable)
        argv = [str(exe), *ros_args(name, params_files, parameters, remaps, tmp_path / "overrides",
                                    namespace=namespace)]
        proc = NodeProcess(name or executable, argv, tmp_path / f"{name or executable}-{len(started)}.log").start()
        started.append(proc)
        return proc

    yield _start
    for proc in reversed(started):
        proc.stop()


# ---------------------------------------------------------------- module-scoped variants
# For suites that keep one node process (and one probe) for a whole module or class, e.g. the
# property-based fuzz suite, where starting a node per example would dominate the run time.


@pytest.fixture(scope="module")
def ros_module():
    """Like ``ros``, shared by every test of a module (rclpy initialised once for the module)."""
    yield from _ros_probe()


@pytest.fixture(scope="module")
def launch_node_module(tmp_path_factory):
    """Like ``launch_node`` with module lifetime: nodes started through it are stopped after the module
    (or earlier with their own ``stop()``); logs and overrides go to a per-module temporary directory."""
    from btc_bringup.processes import NodeProcess, resolve_executable, ros_args

    tmp = tmp_path_factory.mktemp("nodes")
    started: list = []

    def _start(package: str, executable: str, name: str | None = None, params_files=(), parameters=None,
               remaps=None, namespace: str = "btc") -> NodeProcess:
        name = name or executable
        exe = resolve_executable(package, executable)
        argv = [str(exe), *ros_args(name, params_files, parameters, remaps, tmp / f"overrides-{len(started)}",
                                    namespace=namespace)]
        proc = NodeProcess(name, argv, tmp / f"{name}-{len(started)}.log").start()
        started.append(proc)
        return proc

    yield _start
    for proc in reversed(started):
        proc.stop()
