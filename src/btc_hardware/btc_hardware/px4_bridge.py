"""px4_bridge: BTC on a PX4 flight controller through the uXRCE-DDS agent (px4_msgs of PX4 v1.16.0).

A thin ROS shell: VehicleOdometry -> ``odom`` (px4_frames), ``motor_cmd`` -> ActuatorMotors while armed, all-NaN
otherwise (px4_motors, BridgeSafety's 100 ms stale-command failsafe), OffboardControlMode heartbeats, the
``~/arm`` / ``~/disarm`` VehicleCommand handshakes and ``bridge_status``. Everything PX4 says is judged before
use: odometry against the controller's own quaternion tolerance and the stamp policy, acks and statuses by
px4_autopilot (addressee, awaited command, stamp). Shutdown (SIGINT / SIGTERM): NaN, then the disarm repeated
until acknowledged. Topics, QoS and parameters: docs/px4_bridge.md.
"""

from __future__ import annotations

import signal
import sys
import time

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future
from std_srvs.srv import Trigger

from btc_common.node_common import (
    control_qos,
    load_node_parameters,
    run_node,
    status_qos,
    typed_parameters,
    vehicle_parameters,
)
from btc_common.node_logging import FastLogging
from btc_common.odometry import ns_to_stamp, stamp_to_ns
from btc_common.stamp_policy import StampGate
from btc_hardware.mavlink_commands import convert_command
from btc_hardware.mavlink_link import LOG_THROTTLE_S
from btc_hardware.px4_autopilot import AutopilotAnswers, ShutdownDisarm
from btc_hardware.px4_bridge_messages import odometry_message, px4_in_qos, px4_out_qos
from btc_hardware.px4_frames import (
    controller_quaternion_tolerance,
    odometry_ned_frd_to_enu_flu,
    odometry_rejection_reason,
    px4_timestamp_us,
    ros_stamp_ns_from_arrival,
    ros_stamp_ns_synced,
)
from btc_hardware.px4_motors import actuator_controls, disarmed_controls, reversible_flags
from btc_hardware.px4_params import NODE_KEY, PACKAGE, Px4BridgeParams
from btc_hardware.px4_safety import (
    ACK_ACCEPTED,
    ACK_TEMPORARILY_REJECTED,
    Px4BridgeSafety,
    VehicleCommandSpec,
    ack_result_text,
    arm_command,
    arming_sequence,
)
from btc_msgs.msg import BridgeStatus, MotorCommands
from px4_msgs.msg import (
    ActuatorMotors,
    OffboardControlMode,
    VehicleCommand,
    VehicleCommandAck,
    VehicleOdometry,
    VehicleStatus,
)

NS = 1_000_000_000
RETRIES, RETRY_PERIOD_S = 5, 0.2  # a TEMPORARILY_REJECTED command is sent again; the shutdown disarm's period
SHUTDOWN_SPIN_S = 0.01  # the shutdown loop's executor wait (the ack, the next send)


class Px4Bridge(FastLogging, Node):
    def __init__(self):
        super().__init__(NODE_KEY, automatically_declare_parameters_from_overrides=True)
        values = load_node_parameters(self, PACKAGE, NODE_KEY, with_vehicle=True, schema=Px4BridgeParams)
        self.p: Px4BridgeParams = typed_parameters(values, Px4BridgeParams)
        self.vehicle = vehicle_parameters(values)
        self.safety = Px4BridgeSafety(self.p.safety, self.p.odometry_timeout_s, self.p.clock_stall_timeout_s)
        self.odom_gate = StampGate("PX4 odometry")
        self.quaternion_tolerance = controller_quaternion_tolerance()
        self.autopilot = AutopilotAnswers(self.p.source_system, self.p.source_component, self.p.stamp_source)
        self.flags = reversible_flags(self.p.motor_order)
        self.commands_sent = 0
        self.last_output = np.full(4, np.nan)
        self.last_command_stamp_ns = 0
        self.px4_status: VehicleStatus | None = None
        self.pending: dict[int, tuple[Future, float]] = {}  # command id -> (ack future, steady deadline)
        self.sleepers: list[tuple[Future, float]] = []  # (future, steady time it completes)
        self.handshake_busy = False
        self.stopping = False  # a signal started the shutdown: later ones must not cut the disarm short

        p = self.p
        self.motors_pub = self.create_publisher(ActuatorMotors, p.topic("in/actuator_motors"), px4_in_qos())
        self.offboard_pub = self.create_publisher(OffboardControlMode, p.topic("in/offboard_control_mode"),
                                                  px4_in_qos())
        self.command_pub = self.create_publisher(VehicleCommand, p.topic("in/vehicle_command"), px4_in_qos(True))
        self.odom_pub = self.create_publisher(Odometry, p.odom_topic, control_qos())
        self.status_pub = self.create_publisher(BridgeStatus, "bridge_status", status_qos())
        self.create_subscription(VehicleOdometry, p.topic("out/vehicle_odometry"), self._on_odometry, px4_out_qos())
        self.create_subscription(VehicleStatus, p.topic(p.vehicle_status_topic), self._on_status, px4_out_qos(True))
        self.create_subscription(VehicleCommandAck, p.topic("out/vehicle_command_ack"), self._on_ack, px4_out_qos())
        self.create_subscription(MotorCommands, p.command_topic, self._on_command, control_qos(p.best_effort_commands))
        # The services await acknowledgements: in a callback group of their own, so that the subscriptions and
        # timers (default group) keep running while a request waits (one SingleThreadedExecutor, no threads).
        services = MutuallyExclusiveCallbackGroup()
        self.create_service(Trigger, "~/arm", self._on_arm, callback_group=services)
        self.create_service(Trigger, "~/disarm", self._on_disarm, callback_group=services)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / p.poll_rate_hz, self._on_poll, clock=steady)
        self.create_timer(1.0 / p.offboard_rate_hz, self._send_offboard_mode, clock=steady)
        self.create_timer(1.0 / p.status_rate_hz, self._publish_status, clock=steady)
        # rclpy's own signal handler shuts the context down before destroy_node could still tell PX4 to disarm.
        signal.signal(signal.SIGINT, self._interrupt)
        signal.signal(signal.SIGTERM, self._interrupt)
        self.get_logger().info(
            f"PX4 uXRCE-DDS bridge on {p.px4_namespace}/...: motors {list(p.motor_order)} "
            f"(reversible_flags {self.flags:#x}), command source {p.command_source}, stamps {p.stamp_source}, "
            f"quaternion tolerance {self.quaternion_tolerance:g} (the controller's); disarmed")

    def _node_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # --- motor commands -------------------------------------------------------------------------------
    def _on_command(self, msg: MotorCommands):
        now_ns = self._node_ns()
        field = {"normalized": msg.normalized, "rotor_speed": msg.rotor_speed_rad_s,
                 "thrust": msg.thrust_n}[self.p.command_source]
        stamp_ns = stamp_to_ns(msg.header.stamp)
        result = self.safety.on_command(now_ns / NS, stamp_ns, convert_command(self.p.command_source, field,
                                                                               self.vehicle), now_ns)
        if not result.accepted:
            if result.reason:  # '' = the same stamp again (stamp policy): silently ignored
                self.get_logger().warning(f"motor command rejected, not forwarded: {result.reason} "
                                          f"({self.safety.commands_rejected} rejected)",
                                          throttle_duration_sec=LOG_THROTTLE_S)
            return
        self.last_command_stamp_ns = stamp_ns
        if result.forward:
            self._publish_motors(self.safety.last_command, stamp_ns, now_ns)
            self.commands_sent += 1
        if result.transition:
            self._on_transition(result.transition)

    def _publish_motors(self, u_btc, sample_ns: int, now_ns: int):
        m = ActuatorMotors()
        m.timestamp = px4_timestamp_us(now_ns)
        m.timestamp_sample = px4_timestamp_us(sample_ns)
        m.reversible_flags = self.flags
        control = disarmed_controls() if u_btc is None else actuator_controls(u_btc, self.p.motor_order)
        m.control = [float(x) for x in control]
        self.motors_pub.publish(m)
        self.last_output = np.full(4, np.nan) if u_btc is None else np.asarray(u_btc, dtype=float)
        self.safety.note_output_sent(now_ns / NS)

    def _publish_disarmed(self, now_ns: int):
        self._publish_motors(None, now_ns, now_ns)

    # --- PX4 out ----------------------------------------------------------------------------------------
    def _on_odometry(self, msg: VehicleOdometry):
        arrival_ns = self._node_ns()
        reason = odometry_rejection_reason(msg.pose_frame, msg.velocity_frame, msg.position, msg.q, msg.velocity,
                                           msg.angular_velocity, self.quaternion_tolerance)
        if reason is not None:
            self.get_logger().warning(f"VehicleOdometry ignored: {reason}", throttle_duration_sec=LOG_THROTTLE_S)
            return
        if self.p.stamp_source == "synced":
            stamp_ns = ros_stamp_ns_synced(msg.timestamp_sample)
        else:
            stamp_ns = ros_stamp_ns_from_arrival(arrival_ns, msg.timestamp, msg.timestamp_sample)
        verdict = self.odom_gate.check(stamp_ns, arrival_ns)
        if not verdict.accepted and not verdict.duplicate:
            self.get_logger().warning(verdict.reason, throttle_duration_sec=LOG_THROTTLE_S)
            return
        if verdict.accepted:  # a repetition of the last sample (a lockstep autopilot waiting) is passed on as is
            now_s = max(arrival_ns, stamp_ns) / NS  # lockstep: /clock and the sample of a tick come in either order
            for transition in (self.safety.on_vehicle_heartbeat(now_s), self.safety.tick(now_s)):
                if transition:
                    self._on_transition(transition, int(now_s * NS))
        o = odometry_ned_frd_to_enu_flu(msg.pose_frame, msg.velocity_frame, msg.position, msg.q, msg.velocity,
                                        msg.angular_velocity, msg.position_variance, msg.orientation_variance,
                                        msg.velocity_variance)
        self.odom_pub.publish(odometry_message(o, stamp_ns, self.p.frame_world, self.p.frame_body))

    def _on_status(self, msg: VehicleStatus):
        arrival_ns = self._node_ns()
        verdict = self.autopilot.check_status(msg.timestamp, arrival_ns, msg.arming_state, msg.nav_state,
                                              self.safety.forwarding)
        if not verdict.usable:
            self.get_logger().warning(f"VehicleStatus ignored: {verdict.reason}", throttle_duration_sec=LOG_THROTTLE_S)
            return
        self.px4_status = msg
        if verdict.fresh:
            self._on_transition(self.safety.on_vehicle_heartbeat(arrival_ns / NS))
        if verdict.lost:
            self._on_transition(self.safety.trip(verdict.lost))

    def _on_ack(self, msg: VehicleCommandAck):
        command = int(msg.command)
        verdict = self.autopilot.check_ack(command, msg.result, msg.target_system, msg.target_component,
                                           msg.timestamp, self._node_ns(), self.pending)
        if verdict.reason:
            self.get_logger().warning(verdict.reason, throttle_duration_sec=LOG_THROTTLE_S)
        if not verdict.final:
            return
        future, _ = self.pending.pop(command)
        if not future.done():
            future.set_result((int(msg.result), verdict.stamp_ns))

    # --- commands to PX4 and the services ----------------------------------------------------------------
    def _send_command(self, spec: VehicleCommandSpec, confirmation: int = 0) -> Future:
        """Publish the command; the future gets (ack result, ack stamp ns), or None after ack_timeout_s."""
        c = VehicleCommand()
        c.timestamp = px4_timestamp_us(self._node_ns())
        c.command, c.param1, c.param2 = spec.command, spec.param1, spec.param2
        c.target_system, c.target_component = self.p.target_system, self.p.target_component
        c.source_system, c.source_component = self.p.source_system, self.p.source_component
        c.from_external, c.confirmation = True, min(int(confirmation), 255)
        future = Future()
        self.pending[spec.command] = (future, time.monotonic() + self.p.ack_timeout_s)
        self.command_pub.publish(c)
        return future

    async def _command_acked(self, spec: VehicleCommandSpec) -> tuple[bool, str, int | None]:
        """Send and await the ack -> (accepted, text, ack stamp ns); TEMPORARILY_REJECTED (e.g. PX4 has not seen
        the offboard stream yet) is retried every RETRY_PERIOD_S, up to RETRIES times (MAVLink semantics)."""
        for _ in range(RETRIES):
            ack = await self._send_command(spec)
            result, stamp_ns = (None, None) if ack is None else ack
            if result != ACK_TEMPORARILY_REJECTED:
                break
            await self._sleep(RETRY_PERIOD_S)
        return result == ACK_ACCEPTED, f"{spec.what}: {ack_result_text(result)}", stamp_ns

    def _sleep(self, seconds: float) -> Future:
        """A future the poll timer completes after ``seconds`` of steady time (await it: the executor runs on)."""
        future = Future()
        self.sleepers.append((future, time.monotonic() + seconds))
        return future

    async def _on_arm(self, _request, response):
        if self.handshake_busy:
            response.success, response.message = False, "arming refused: an arming or disarming request is running"
            return response
        odom_age = self.odom_gate.age_s(self._node_ns())
        ok, message = self.safety.request_arm(self._node_ns() / NS, odom_age)
        if not ok:
            response.success, response.message = False, message
            self.get_logger().warning(message)
            return response
        if message == "already armed":
            response.success, response.message = True, message
            return response
        self.handshake_busy = True
        self.autopilot.armed_at(None)
        try:  # the setpoint stream flows before PX4 switches: forward the last valid command now
            self._publish_motors(self.safety.last_command, self.last_command_stamp_ns, self._node_ns())
            steps = []
            for spec in arming_sequence():
                accepted, text, ack_stamp_ns = await self._command_acked(spec)
                steps.append(text)
                if not accepted or not self.safety.forwarding:
                    why = text if not accepted else f"{self.safety.reason} during the arming handshake"
                    self.safety.request_disarm(self._node_ns() / NS)
                    self._publish_disarmed(self._node_ns())
                    self._send_command(arm_command(False))
                    response.success, response.message = False, f"arming failed: {why}"
                    self._on_transition(response.message)
                    return response
            self.autopilot.armed_at(ack_stamp_ns)
            response.success, response.message = True, "armed: " + ", ".join(steps)
            self._on_transition(response.message)
            return response
        finally:
            self.handshake_busy = False

    async def _on_disarm(self, _request, response):
        now_ns = self._node_ns()
        _, message = self.safety.request_disarm(now_ns / NS)
        self.autopilot.armed_at(None)
        self._publish_disarmed(now_ns)
        accepted, text, _ = await self._command_acked(arm_command(False))
        response.success, response.message = accepted, f"{message}; {text}"
        self._on_transition(response.message)
        return response

    # --- periodic ------------------------------------------------------------------------------------------
    def _on_poll(self):
        node_ns, steady = self._node_ns(), time.monotonic()
        for transition in (self.safety.check_clock(node_ns, time.monotonic_ns()), self.safety.tick(node_ns / NS)):
            if transition:
                self._on_transition(transition, node_ns)
        if self.safety.disarmed_output_due(node_ns / NS):
            self._publish_disarmed(node_ns)
        for command, (future, deadline) in list(self.pending.items()):
            if steady > deadline:
                del self.pending[command]
                future.set_result(None)
        for entry in [e for e in self.sleepers if steady > e[1]]:
            self.sleepers.remove(entry)
            entry[0].set_result(None)

    def _send_offboard_mode(self):
        m = OffboardControlMode()
        m.timestamp = px4_timestamp_us(self._node_ns())
        m.direct_actuator = True
        self.offboard_pub.publish(m)

    def _on_transition(self, reason: str | None, now_ns: int | None = None):
        if not reason:
            return
        if self.safety.failsafe and not self.safety.forwarding:
            self._publish_disarmed(self._node_ns() if now_ns is None else now_ns)  # NaN at once, not at the next tick
        if self.safety.failsafe or "lost" in reason or "failed" in reason:
            self.get_logger().warning(reason)
        else:
            self.get_logger().info(reason)
        self._publish_status()

    def _publish_status(self):
        now_s = self._node_ns() / NS
        s = BridgeStatus()
        s.header.stamp = ns_to_stamp(self._node_ns())
        s.link_up = self.safety.link_up(now_s)
        s.armed = self.safety.armed
        s.failsafe = self.safety.failsafe
        s.heartbeat_age_s = float(self.safety.heartbeat_age_s(now_s))
        s.commands_sent = self.commands_sent
        s.commands_rejected = self.safety.commands_rejected
        s.last_output = [float(x) for x in self.last_output]
        s.reason = self.safety.reason
        self.status_pub.publish(s)

    def _interrupt(self, signum, _frame):
        """SIGINT / SIGTERM while the context is still valid: run_node's clean shutdown (destroy_node first).
        Once it has started, further signals are logged, not raised: the shutdown disarm is bounded anyway."""
        if self.stopping:
            self.get_logger().warning(f"signal {signum} during the shutdown disarm: finishing it first")
            return
        self.stopping = True
        raise KeyboardInterrupt(f"signal {signum}")

    def destroy_node(self):
        try:  # last word to PX4: motors off, disarm
            self.stopping = True
            now_ns = self._node_ns()
            self.safety.request_disarm(now_ns / NS)
            self.autopilot.armed_at(None)
            self._publish_disarmed(now_ns)
            if self.p.disarm_on_shutdown:
                self._disarm_until_acknowledged()
        except Exception as exc:  # shutting down anyway: report, never raise
            self.get_logger().warning(f"disarming PX4 at shutdown: {exc}")
        return super().destroy_node()

    def _disarm_until_acknowledged(self):
        """COMPONENT_ARM_DISARM(0) every RETRY_PERIOD_S until PX4 acknowledges it or shutdown_disarm_timeout_s
        passes, spinning this node alone (run_node's executor is already shut down) to receive the ack."""
        plan = ShutdownDisarm(time.monotonic(), RETRY_PERIOD_S, self.p.shutdown_disarm_timeout_s)
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self)
        future = None
        try:
            while not plan.finished(time.monotonic()) and self.context.ok():
                if future is not None and future.done() and future.result() is not None:
                    plan.acknowledged(future.result()[0], time.monotonic())
                    future = None
                    continue
                if plan.due(time.monotonic()):
                    future = self._send_command(arm_command(False), confirmation=plan.sends)
                    plan.sent(time.monotonic())
                executor.spin_once(timeout_sec=SHUTDOWN_SPIN_S)
        finally:
            executor.remove_node(self)
            executor.shutdown(timeout_sec=0)
        log = self.get_logger().info if plan.result == ACK_ACCEPTED else self.get_logger().warning
        log(f"shutdown: {plan.summary()}")


def main(args=None):
    argv = list(sys.argv if args is None else args)
    head = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if any(a in ("-h", "--help") for a in head):
        print(__doc__)
        print("usage: ros2 run btc_hardware px4_bridge [--ros-args --params-file FILE ...]  "
              "(parameters: config/btc_hardware.yaml, section px4_bridge, and vehicle.*)")
        return 0
    return run_node(Px4Bridge, args)


if __name__ == "__main__":
    raise SystemExit(main())
