"""px4_bridge: BTC on a PX4 flight controller through the uXRCE-DDS agent (px4_msgs of PX4 v1.16.0).

Thin ROS shell around px4_frames (VehicleOdometry -> nav_msgs/Odometry, stamps), px4_motors (signed commands ->
ActuatorMotors, motor order), px4_safety (BridgeSafety + arming handshake) and mavlink_commands (the command
field and the airframe's inverse thrust curve, shared with the MAVLink bridge).

- In: ``<px4_namespace>/out/vehicle_odometry`` (best effort, as PX4 publishes it), ``out/vehicle_status_v1``
  (best effort, transient local), ``out/vehicle_command_ack``; the controller's ``motor_cmd``.
- Out: ``odom`` (map / base_link, the graph's odometry), ``<px4_namespace>/in/actuator_motors`` (every valid
  command while armed; all-NaN = disarmed otherwise), ``in/offboard_control_mode`` (direct_actuator, always, at
  offboard_rate_hz), ``in/vehicle_command``; ``bridge_status`` (btc_msgs/BridgeStatus).
- ``~/arm`` (std_srvs/Trigger): refused without fresh odometry, a live link and a fresh valid command stream;
  then the commands are forwarded and VehicleCommand DO_SET_MODE(offboard), COMPONENT_ARM_DISARM(1) are sent,
  each waiting for its VehicleCommandAck. ``~/disarm``: NaN outputs and COMPONENT_ARM_DISARM(0). Shutdown: the
  same, without waiting.
- Failsafe (the MAVLink bridge's contract): no valid command for command_timeout_s on the node clock -> all-NaN
  ActuatorMotors at once and a published status; judged at every odometry sample (before the odometry is
  republished) and at poll_rate_hz; a steady watchdog trips when the node clock stops.
"""

from __future__ import annotations

import signal
import sys
import time

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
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
from btc_common.odometry import ns_to_stamp, stamp_to_ns
from btc_common.stamp_policy import StampGate
from btc_hardware.mavlink_commands import convert_command
from btc_hardware.mavlink_link import LOG_THROTTLE_S
from btc_hardware.px4_frames import (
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
    px4_status_lost_control,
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
RETRIES, RETRY_PERIOD_S = 5, 0.2  # a TEMPORARILY_REJECTED command is sent again


def px4_out_qos(transient_local: bool = False) -> QoSProfile:
    """Subscribing PX4's /fmu/out topics: PX4 publishes best effort, transient local, keep last."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE)


def px4_in_qos(reliable: bool = False) -> QoSProfile:
    """Publishing PX4's /fmu/in topics (PX4 subscribes best effort, volatile): latest wins."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10 if reliable else 1,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


class Px4Bridge(Node):
    def __init__(self):
        super().__init__(NODE_KEY, automatically_declare_parameters_from_overrides=True)
        values = load_node_parameters(self, PACKAGE, NODE_KEY, with_vehicle=True, schema=Px4BridgeParams)
        self.p: Px4BridgeParams = typed_parameters(values, Px4BridgeParams)
        self.vehicle = vehicle_parameters(values)
        self.safety = Px4BridgeSafety(self.p.safety, self.p.odometry_timeout_s, self.p.clock_stall_timeout_s)
        self.odom_gate = StampGate("PX4 odometry")
        self.flags = reversible_flags(self.p.motor_order)
        self.commands_sent = 0
        self.last_output = np.full(4, np.nan)
        self.last_command_stamp_ns = 0
        self.px4_status: VehicleStatus | None = None
        self.px4_armed_since_us: int | None = None  # PX4 time of the accepted arm ack (statuses after it count)
        self.pending: dict[int, tuple[Future, float]] = {}  # command id -> (ack future, steady deadline)
        self.sleepers: list[tuple[Future, float]] = []  # (future, steady time it completes)
        self.handshake_busy = False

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
        steady = self._steady_clock()
        self.create_timer(1.0 / p.poll_rate_hz, self._on_poll, clock=steady)
        self.create_timer(1.0 / p.offboard_rate_hz, self._send_offboard_mode, clock=steady)
        self.create_timer(1.0 / p.status_rate_hz, self._publish_status, clock=steady)
        # rclpy's own signal handler shuts the context down before destroy_node could still tell PX4 to disarm.
        signal.signal(signal.SIGINT, self._interrupt)
        signal.signal(signal.SIGTERM, self._interrupt)
        self.get_logger().info(
            f"PX4 uXRCE-DDS bridge on {p.px4_namespace}/...: motors {list(p.motor_order)} "
            f"(reversible_flags {self.flags:#x}), command source {p.command_source}, stamps {p.stamp_source}; "
            f"disarmed")

    @staticmethod
    def _steady_clock():
        from rclpy.clock import Clock, ClockType
        return Clock(clock_type=ClockType.STEADY_TIME)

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
                                           msg.angular_velocity)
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
        out = Odometry()
        out.header.stamp = ns_to_stamp(stamp_ns)
        out.header.frame_id, out.child_frame_id = self.p.frame_world, self.p.frame_body
        pose, tw = out.pose.pose, out.twist.twist
        pose.position.x, pose.position.y, pose.position.z = (float(x) for x in o.p_map_m)
        pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = (float(x) for x in
                                                                                          o.q_map_base)
        tw.linear.x, tw.linear.y, tw.linear.z = (float(x) for x in o.v_base_m_s)
        tw.angular.x, tw.angular.y, tw.angular.z = (float(x) for x in o.w_base_rad_s)
        out.pose.covariance = o.pose_covariance.ravel().tolist()
        out.twist.covariance = o.twist_covariance.ravel().tolist()
        self.odom_pub.publish(out)

    def _on_status(self, msg: VehicleStatus):
        self.px4_status = msg
        now_s = self._node_ns() / NS
        transition = self.safety.on_vehicle_heartbeat(now_s)
        if transition:
            self._on_transition(transition)
        if self.safety.forwarding and self.px4_armed_since_us is not None and msg.timestamp > self.px4_armed_since_us:
            lost = px4_status_lost_control(msg.arming_state, msg.nav_state)
            if lost:
                self._on_transition(self.safety.trip(lost))

    def _on_ack(self, msg: VehicleCommandAck):
        entry = self.pending.pop(int(msg.command), None)
        if entry is not None and not entry[0].done():
            entry[0].set_result(msg)

    # --- commands to PX4 and the services ----------------------------------------------------------------
    def _send_command(self, spec: VehicleCommandSpec) -> Future:
        c = VehicleCommand()
        c.timestamp = px4_timestamp_us(self._node_ns())
        c.command, c.param1, c.param2 = spec.command, spec.param1, spec.param2
        c.target_system, c.target_component = self.p.target_system, self.p.target_component
        c.source_system, c.source_component = self.p.source_system, self.p.source_component
        c.from_external = True
        future = Future()
        self.pending[spec.command] = (future, time.monotonic() + self.p.ack_timeout_s)
        self.command_pub.publish(c)
        return future

    async def _command_acked(self, spec: VehicleCommandSpec) -> tuple[bool, str, VehicleCommandAck | None]:
        """Send and await the ack; TEMPORARILY_REJECTED (e.g. PX4 has not seen the offboard stream yet) is
        retried every RETRY_PERIOD_S, up to RETRIES times (MAVLink command protocol semantics)."""
        for _ in range(RETRIES):
            ack = await self._send_command(spec)
            result = None if ack is None else ack.result
            if result != ACK_TEMPORARILY_REJECTED:
                break
            await self._sleep(RETRY_PERIOD_S)
        return result == ACK_ACCEPTED, f"{spec.what}: {ack_result_text(result)}", ack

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
        self.px4_armed_since_us = None
        try:  # the setpoint stream flows before PX4 switches: forward the last valid command now
            self._publish_motors(self.safety.last_command, self.last_command_stamp_ns, self._node_ns())
            steps = []
            for spec in arming_sequence():
                accepted, text, ack = await self._command_acked(spec)
                steps.append(text)
                if not accepted or not self.safety.forwarding:
                    why = text if not accepted else f"{self.safety.reason} during the arming handshake"
                    self.safety.request_disarm(self._node_ns() / NS)
                    self._publish_disarmed(self._node_ns())
                    self._send_command(arm_command(False))
                    response.success, response.message = False, f"arming failed: {why}"
                    self._on_transition(response.message)
                    return response
            self.px4_armed_since_us = int(ack.timestamp)
            response.success, response.message = True, "armed: " + ", ".join(steps)
            self._on_transition(response.message)
            return response
        finally:
            self.handshake_busy = False

    async def _on_disarm(self, _request, response):
        now_ns = self._node_ns()
        _, message = self.safety.request_disarm(now_ns / NS)
        self.px4_armed_since_us = None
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

    @staticmethod
    def _interrupt(signum, _frame):
        """SIGINT / SIGTERM while the context is still valid: run_node's clean shutdown (destroy_node first)."""
        raise KeyboardInterrupt(f"signal {signum}")

    def destroy_node(self):
        try:  # last word to PX4: motors off, disarm
            self._publish_disarmed(self._node_ns())
            if self.p.disarm_on_shutdown:
                self._send_command(arm_command(False))
                self.command_pub.wait_for_all_acked(Duration(seconds=0.3))
        except Exception as exc:  # shutting down anyway: report, never raise
            self.get_logger().warning(f"disarming PX4 at shutdown: {exc}")
        return super().destroy_node()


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
