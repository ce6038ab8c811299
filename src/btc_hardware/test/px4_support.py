"""What the px4_bridge integration tests share: starting the installed nodes, and a probe that plays both the
BTC controller (answers every odometry with a motor command stamped like it) and a PX4 observer / publisher
(odometry, statuses, and, when ``ack_with`` is set, a VehicleCommandAck for every VehicleCommand it sees).

The probe is an rclpy node of the test process with its own context, spun in a background thread; it records
what it observed, with the stamps the nodes gave it, and nothing else.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import rclpy
import yaml
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from btc_bringup.processes import NodeProcess, resolve_executable
from btc_common.node_common import control_qos, status_qos
from btc_common.odometry import stamp_to_ns
from btc_msgs.msg import BridgeStatus, MotorCommands, RotorState
from px4_msgs.msg import ActuatorMotors, VehicleCommand, VehicleCommandAck, VehicleOdometry, VehicleStatus

PX4_OUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)  # what PX4's uXRCE-DDS client publishes with
OBSERVE_BEST_EFFORT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                                 reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
OBSERVE_RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)


def start_node(tmp_path: Path, package: str, executable: str, name: str, parameters: dict) -> NodeProcess:
    """Installed executable in /btc with a params file keyed by its fully qualified name (as rcl matches it)."""
    params_file = tmp_path / f"{name}.yaml"
    params_file.write_text(yaml.safe_dump({f"/btc/{name}": {"ros__parameters": parameters}}))
    exe = resolve_executable(package, executable)
    return NodeProcess(name, [str(exe), "--ros-args", "-r", "__ns:=/btc", "-r", f"__node:={name}",
                              "--params-file", str(params_file)], tmp_path / f"{name}.log").start()


class Px4Probe:
    def __init__(self, name: str):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.odom: list[Odometry] = []
        self.status: list[BridgeStatus] = []
        self.motors: list[ActuatorMotors] = []
        self.px4_status: list[VehicleStatus] = []
        self.rotor: list[RotorState] = []
        self.answer_thrust_n: float | None = None  # controller role: None = silent (a stale command stream)
        self.answered: list[int] = []  # stamps (ns) of the commands sent
        self.sent: dict[int, float] = {}  # stamp (ns) -> thrust per rotor (N) of every command sent
        self.commands: list[VehicleCommand] = []  # every VehicleCommand the bridge sent
        # PX4 role: VehicleCommand -> the VehicleCommandAck to publish (None: silent, the stand-in answers)
        self.ack_with = None
        n = self.node
        self.cmd_pub = n.create_publisher(MotorCommands, "/btc/motor_cmd", control_qos())
        self.px4_odom_pub = n.create_publisher(VehicleOdometry, "/fmu/out/vehicle_odometry", PX4_OUT_QOS)
        self.px4_status_pub = n.create_publisher(VehicleStatus, "/fmu/out/vehicle_status_v1", PX4_OUT_QOS)
        self.px4_ack_pub = n.create_publisher(VehicleCommandAck, "/fmu/out/vehicle_command_ack", PX4_OUT_QOS)
        n.create_subscription(VehicleCommand, "/fmu/in/vehicle_command", self._on_vehicle_command,
                              OBSERVE_BEST_EFFORT)
        n.create_subscription(Odometry, "/btc/odom", self._on_odom, OBSERVE_RELIABLE)
        n.create_subscription(BridgeStatus, "/btc/bridge_status", self._append(self.status), status_qos())
        n.create_subscription(ActuatorMotors, "/fmu/in/actuator_motors", self._append(self.motors),
                              OBSERVE_BEST_EFFORT)
        n.create_subscription(VehicleStatus, "/fmu/out/vehicle_status_v1", self._append(self.px4_status),
                              QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                                         durability=DurabilityPolicy.TRANSIENT_LOCAL))
        n.create_subscription(RotorState, "/btc/rotor_state", self._append(self.rotor), OBSERVE_RELIABLE)
        self.arm_client = n.create_client(Trigger, "/btc/px4_bridge/arm")
        self.disarm_client = n.create_client(Trigger, "/btc/px4_bridge/disarm")
        self._spinning = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _append(self, box: list):
        def cb(msg):
            with self.lock:
                box.append(msg)
        return cb

    def _on_vehicle_command(self, msg: VehicleCommand):
        with self.lock:
            self.commands.append(msg)
            ack_with = self.ack_with
        if ack_with is not None:
            self.px4_ack_pub.publish(ack_with(msg))

    def _spin(self):
        while self._spinning and self.context.ok():
            self.executor.spin_once(timeout_sec=0.01)

    def _on_odom(self, msg: Odometry):
        with self.lock:
            self.odom.append(msg)
            thrust = self.answer_thrust_n
        if thrust is not None:  # the controller's contract: the command carries the stamp of the state it answers
            cmd = MotorCommands()
            cmd.header.stamp = msg.header.stamp
            cmd.thrust_n = [float(thrust)] * 4
            self.cmd_pub.publish(cmd)
            with self.lock:
                self.answered.append(stamp_to_ns(msg.header.stamp))
                self.sent[stamp_to_ns(msg.header.stamp)] = float(thrust)

    def snapshot(self, box: list) -> list:
        with self.lock:
            return list(box)

    def call(self, client, timeout_s: float = 10.0) -> Trigger.Response:
        from mavlink_helpers import wait_until

        wait_until(client.service_is_ready, 30.0, f"the service {client.srv_name}")
        future = client.call_async(Trigger.Request())
        wait_until(future.done, timeout_s, f"a response of {client.srv_name}")
        return future.result()

    def close(self):
        self._spinning = False
        self._thread.join(2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def motors_ours(m: ActuatorMotors) -> np.ndarray:
    return np.asarray(m.control, dtype=float)[:4]


def is_nan_output(m: ActuatorMotors) -> bool:
    return bool(np.all(np.isnan(np.asarray(m.control, dtype=float))))


def f32(x: float) -> float:
    return float(np.float32(x))


def ns(stamp) -> int:
    return stamp_to_ns(stamp)


def last_stamp_s(msgs) -> float:
    return max((ns(m.header.stamp) for m in msgs), default=-math.inf) / 1e9
