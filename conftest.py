"""Test-session setup and fixtures shared by every test.

DDS isolation: each pytest run gets its own ROS_DOMAIN_ID (random unless the caller set one) and
localhost-only discovery, exported before rclpy is imported so child processes inherit both.

Test tiers: a test marked ``integration`` may initialise rclpy and start node processes; an unmarked test is
pure core (``make test-unit``) and the tier guard below fails it if it reaches for DDS anyway.
"""

from __future__ import annotations

import functools
import os
import random
import shlex
import shutil
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest

os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(1, 100)))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
os.environ.setdefault("PYTHONUNBUFFERED", "1")
os.environ.setdefault("MPLBACKEND", "Agg")


def pytest_report_header(config):
    return f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"


# ---------------------------------------------------------------- tier guard
# While a test without the ``integration`` marker runs (its set-up, including module- and class-scoped
# fixtures it triggers, its body and its teardown), initialising an rclpy context (rclpy.init, Context.init)
# or starting a node process (an executable of the workspace install, a ``ros2`` verb, any argv with
# --ros-args) raises TierError, and requesting a ROS fixture fails the test before its set-up.

ROS_FIXTURES = frozenset({"ros", "ros_module", "launch_node", "launch_node_module"})
WORKSPACE_INSTALL = (Path(__file__).parent / "ros2_ws" / "install").resolve()
_unit_test: list[str] = []  # node id of the running test while it is not marked integration


class TierError(RuntimeError):
    """A test of the pure-core tier (no ``integration`` marker) used rclpy or started a node."""


def _refuse(what: str) -> None:
    raise TierError(f"{_unit_test[-1]} {what} but is not marked integration: mark it with "
                    "pytest.mark.integration (unmarked tests are the pure-core tier of make test-unit)")


def _starts_a_node(args, shell: bool) -> bool:
    if isinstance(args, (str, bytes, os.PathLike)):
        argv = shlex.split(os.fsdecode(args)) if shell else [os.fsdecode(args)]
    else:
        argv = [os.fsdecode(a) for a in args]
    if not argv:
        return False
    if "--ros-args" in argv:
        return True
    exe = Path(shutil.which(argv[0]) or argv[0])
    return exe.name == "ros2" or any(p.is_relative_to(WORKSPACE_INSTALL) for p in (exe.absolute(), exe.resolve()))


def _install_tier_guard() -> None:
    from rclpy.context import Context

    context_init, popen_init = Context.init, subprocess.Popen.__init__

    @functools.wraps(context_init)
    def guarded_context_init(self, *args, **kwargs):
        if _unit_test:
            _refuse("initialises an rclpy context (rclpy.init)")
        return context_init(self, *args, **kwargs)

    @functools.wraps(popen_init)
    def guarded_popen_init(self, args, *rest, **kwargs):
        if _unit_test and _starts_a_node(args, kwargs.get("shell", False)):
            _refuse(f"starts the node process {args!r}")
        popen_init(self, args, *rest, **kwargs)

    Context.init = guarded_context_init
    subprocess.Popen.__init__ = guarded_popen_init


def pytest_configure(config):
    _install_tier_guard()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    unit = item.get_closest_marker("integration") is None
    if unit:
        _unit_test.append(item.nodeid)
    try:
        return (yield)
    finally:
        if unit:
            _unit_test.pop()


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    used = sorted(ROS_FIXTURES.intersection(item.fixturenames))
    if used and item.get_closest_marker("integration") is None:
        pytest.fail(f"{item.nodeid} uses the ROS fixture(s) {', '.join(used)} but is not marked integration: "
                    "mark it with pytest.mark.integration (unmarked tests are the pure-core tier of make test-unit)",
                    pytrace=False)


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
