"""Helpers of the mavlink_bridge integration tests: the vehicle peer process, the bridge process, a ROS probe.

The bridge is the installed executable resolved through the ament index exactly as ``ros2 run`` does
(``btc_bringup.processes``); the peer is ``mavlink_peer.py`` in its own process; the probe is an rclpy
node of the test process with its own context, spun in a background thread.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import rclpy
import yaml
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from btc_bringup.processes import NodeProcess, resolve_executable
from btc_common.node_common import control_qos, status_qos
from btc_common.odometry import s_to_stamp, stamp_to_s
from btc_msgs.msg import BridgeStatus, MotorCommands

PEER_SCRIPT = Path(__file__).with_name("mavlink_peer.py")
BRIDGE_SYSID, BRIDGE_COMPID = 1, 191


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(predicate: Callable[[], object], timeout_s: float, what: str, period_s: float = 0.01):
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:.1f} s waiting for {what}")
        time.sleep(period_s)


# --- the vehicle ----------------------------------------------------------------------------------------


class MavlinkPeer:
    """The pymavlink vehicle process: commands on its stdin, received messages in a JSON-lines log.

    By default it listens and the bridge sends to it (``url_for_bridge`` is ``udpout:``); with
    ``bridge_port`` it sends to a bridge that listens there (the bridge's url is ``udpin:``), so several
    peers can share one bridge.
    """

    def __init__(self, tmp_path: Path, key_file: Path | None = None, wrong_key_file: Path | None = None,
                 bridge_port: int | None = None, label: str = "peer"):
        self.bridge_port = bridge_port
        self.port = free_udp_port() if bridge_port is None else bridge_port
        self.log_path = tmp_path / f"{label}-{self.port}.jsonl"
        where = ["--listen" if bridge_port is None else "--connect", f"127.0.0.1:{self.port}"]
        argv = [sys.executable, str(PEER_SCRIPT), *where, "--log", str(self.log_path)]
        if key_file:
            argv += ["--key-file", str(key_file)]
        if wrong_key_file:
            argv += ["--wrong-key-file", str(wrong_key_file)]
        self._log_offset = 0
        self._records: list[dict] = []
        self.stderr_path = tmp_path / f"{label}-{self.port}.err"
        self._stderr = open(self.stderr_path, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr,
                                     env={**os.environ, "MAVLINK20": "1"}, start_new_session=True)
        line = self.proc.stdout.readline().decode().strip()
        if line != "READY":
            self.stop()
            raise RuntimeError(f"peer did not start: {line!r} {self.stderr_path.read_text()}")

    @property
    def url_for_bridge(self) -> str:
        return f"udpout:127.0.0.1:{self.port}" if self.bridge_port is None else f"udpin:127.0.0.1:{self.port}"

    def send(self, **cmd):
        n_acks = self.count("PEER_ACK")
        self.proc.stdin.write((json.dumps(cmd) + "\n").encode())
        self.proc.stdin.flush()
        wait_until(lambda: self.count("PEER_ACK") > n_acks, 5.0, f"peer to execute {cmd['cmd']}")

    def records(self, mtype: str | None = None, since: float = -math.inf) -> list[dict]:
        """Logged records (of type ``mtype``, received at or after ``since``); the log is read incrementally."""
        if self.log_path.exists():
            with self.log_path.open("rb") as fh:
                fh.seek(self._log_offset)
                chunk = fh.read()
            complete = chunk[:chunk.rfind(b"\n") + 1]  # a line being written waits for the next call
            self._log_offset += len(complete)
            self._records.extend(json.loads(line) for line in complete.splitlines() if line.strip())
        return [r for r in self._records if (mtype is None or r["type"] == mtype) and r["t"] >= since]

    def count(self, mtype: str) -> int:
        return len(self.records(mtype))

    def sync(self):
        """Return once the peer has drained its socket after this call: whatever reached it before is logged.

        The peer acknowledges a command before it next drains; a second command is acknowledged only after
        that drain.
        """
        self.send(cmd="ping")
        self.send(cmd="ping")

    def from_bridge(self, mtype: str | None, since: float = -math.inf) -> list[dict]:
        """Messages of the bridge's ids (``mtype`` None: of every type)."""
        return [r for r in self.records(mtype, since) if r.get("src") == [BRIDGE_SYSID, BRIDGE_COMPID]]

    def stop(self):
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write(b'{"cmd": "quit"}\n')
                self.proc.stdin.close()
                self.proc.wait(3.0)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.terminate()
                try:
                    self.proc.wait(2.0)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(2.0)
        self._stderr.close()


# --- the bridge --------------------------------------------------------------------------------------------


def start_bridge(tmp_path: Path, parameters: dict, label: str = "mavlink_bridge") -> NodeProcess:
    """Installed mavlink_bridge with a params file holding ``parameters`` (nested dicts allowed)."""
    params_file = tmp_path / f"{label}.yaml"
    # Keyed by the fully qualified name: rcl matches params-file keys against it (a bare key would not
    # reach the node in its namespace).
    params_file.write_text(yaml.safe_dump({"/btc/mavlink_bridge": {"ros__parameters": parameters}}))
    exe = resolve_executable("btc_hardware", "mavlink_bridge")
    return NodeProcess(label, [str(exe), "--ros-args", "-r", "__ns:=/btc", "--params-file", str(params_file)],
                       tmp_path / f"{label}.log").start()


# --- the ROS side --------------------------------------------------------------------------------------------


class BridgeProbe:
    """Test-side ROS node: publishes /btc/motor_cmd, records status / imu / odometry, calls arm / disarm."""

    def __init__(self, name: str):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.cmd_pub = self.node.create_publisher(MotorCommands, "/btc/motor_cmd", control_qos())
        self.status: list[BridgeStatus] = []
        self.imu: list[Imu] = []
        self.odom: list[Odometry] = []
        self.node.create_subscription(BridgeStatus, "/btc/bridge_status", self.status.append, status_qos())
        self.node.create_subscription(Imu, "/btc/imu", self.imu.append, status_qos())
        self.node.create_subscription(Odometry, "/btc/fc_odom", self.odom.append, status_qos())
        self.arm_client = self.node.create_client(Trigger, "/btc/mavlink_bridge/arm")
        self.disarm_client = self.node.create_client(Trigger, "/btc/mavlink_bridge/disarm")
        self._spinning = True
        self._spin_thread = threading.Thread(target=self._spin, daemon=True)
        self._spin_thread.start()
        self.stream: CommandStream | None = None

    def _spin(self):
        while self._spinning and self.context.ok():
            self.executor.spin_once(timeout_sec=0.01)

    def wait_for_bridge(self, timeout_s: float = 30.0, started_after_s: float | None = None):
        """Wait for the bridge's subscription, arm service and a status; with ``started_after_s`` (system time,
        the bridge's stamps) a status stamped after it: the bridge started then, not an earlier one."""
        def fresh_status():
            return self.status and (started_after_s is None
                                    or stamp_to_s(self.status[-1].header.stamp) > started_after_s)
        wait_until(lambda: self.cmd_pub.get_subscription_count() > 0 and self.arm_client.service_is_ready()
                   and fresh_status(), timeout_s, "the bridge's subscription, arm service and status")

    def call(self, client, timeout_s: float = 5.0) -> Trigger.Response:
        future = client.call_async(Trigger.Request())
        wait_until(future.done, timeout_s, f"a response of {client.srv_name}")
        return future.result()

    def arm(self) -> Trigger.Response:
        return self.call(self.arm_client)

    def disarm(self) -> Trigger.Response:
        return self.call(self.disarm_client)

    def latest_status(self, after: float | None = None) -> BridgeStatus:
        """The newest status; with ``after`` (monotonic s) wait for one published after that time."""
        if after is not None:
            n = len(self.status)
            wait_until(lambda: len(self.status) > n, 2.0, "a new bridge status")
        return self.status[-1]

    def wait_status(self, predicate: Callable[[BridgeStatus], bool], timeout_s: float, what: str) -> BridgeStatus:
        return wait_until(lambda: self.status and predicate(self.status[-1]) and self.status[-1], timeout_s, what)

    def start_stream(self, make: Callable[[int], MotorCommands], rate_hz: float = 100.0) -> CommandStream:
        self.stream = CommandStream(self.cmd_pub, make, rate_hz)
        return self.stream

    def close(self):
        if self.stream is not None:
            self.stream.stop()
        self._spinning = False
        self._spin_thread.join(2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


class CommandStream:
    """Publishes ``make(k)`` for k = 1, 2, ... at a fixed rate from its own thread; records (k, t_publish)."""

    def __init__(self, publisher, make: Callable[[int], MotorCommands], rate_hz: float):
        self.publisher = publisher
        self.make = make
        self.period_s = 1.0 / rate_hz
        self.published: list[tuple[int, float]] = []
        self._running = True
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        k, t_next = 0, time.monotonic()
        while self._running:
            k += 1
            msg = self.make(k)
            # Stamped before publish(): the bridge cannot have the message earlier than this.
            self.published.append((k, time.monotonic()))
            self.publisher.publish(msg)
            # A late tick is not made up with a back-to-back burst (keep-last-1 would drop all but one).
            t_next = max(t_next + self.period_s, time.monotonic() + 0.5 * self.period_s)
            time.sleep(max(0.0, t_next - time.monotonic()))

    @property
    def last_k(self) -> int:
        return self.published[-1][0] if self.published else 0

    def stop(self) -> float:
        """Stop publishing; returns the monotonic time of the last publication."""
        self._running = False
        self._thread.join(2.0)
        return self.published[-1][1] if self.published else math.nan


def motor_command(stamp_s: float, normalized=(0.0, 0.0, 0.0, 0.0), thrust_n=(0.0, 0.0, 0.0, 0.0),
                  rotor_speed_rad_s=(0.0, 0.0, 0.0, 0.0)) -> MotorCommands:
    m = MotorCommands()
    m.header.stamp = s_to_stamp(stamp_s)
    m.normalized = [float(x) for x in normalized]
    m.thrust_n = [float(x) for x in thrust_n]
    m.rotor_speed_rad_s = [float(x) for x in rotor_speed_rad_s]
    return m
