"""mavlink_bridge: motor_cmd -> MAVLink 2 motor outputs, flight-controller telemetry -> ROS.

Thin shell around btc_hardware's cores: mavlink_commands (conversion, validation), mavlink_frames (NED/FRD <->
ENU/FLU), bridge_safety (arming and failsafe), mavlink_link (the connection), bridge_signing and params. One
pymavlink connection (UDP, TCP or serial), polled non-blocking from a timer on the executor thread, so sending and
receiving never race on pymavlink's state (sequence numbers, signing timestamps) and nothing blocks the executor.
Safety timing uses the monotonic clock (a paused or replayed sim clock must never hold motors on); message stamps
use the node clock. Topics, MAVLink messages, services, signing and the UDP peer rule: docs/mavlink_bridge.md.
"""

from __future__ import annotations

import math
import time

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu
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
from btc_common.odometry import stamp_to_ns
from btc_hardware.bridge_safety import BridgeSafety
from btc_hardware.bridge_signing import BridgeSigning
from btc_hardware.mavlink_commands import OUTPUT_SET_ACTUATOR_CONTROL_TARGET, convert_command, disarmed_output
from btc_hardware.mavlink_frames import (
    all_finite,
    quaternion_ned_frd_to_enu_flu,
    scaled_imu_to_si,
    vector_frd_to_flu,
    vector_ned_to_enu,
    world_velocity_to_body,
)
from btc_hardware.mavlink_link import LOG_THROTTLE_S, MavlinkLink, mavlink
from btc_hardware.params import MavlinkBridgeParams
from btc_msgs.msg import BridgeStatus, MotorCommands

PACKAGE = "btc_hardware"
NODE_KEY = "mavlink_bridge"


class MavlinkBridge(FastLogging, Node):
    def __init__(self):
        super().__init__(NODE_KEY, automatically_declare_parameters_from_overrides=True)
        values = load_node_parameters(self, PACKAGE, NODE_KEY, with_vehicle=True, schema=MavlinkBridgeParams)
        self.p: MavlinkBridgeParams = typed_parameters(values, MavlinkBridgeParams)
        self.vehicle = vehicle_parameters(values)
        self.safety = BridgeSafety(self.p.safety)
        self.disarmed_value = disarmed_output(self.p.output_message)
        self.commands_sent = 0
        self.last_output = self.disarmed_value.copy()
        self.q_map_base: np.ndarray | None = None  # latest attitude, ENU/FLU
        self.w_body_rad_s = np.zeros(3)  # latest body rates of ATTITUDE_QUATERNION, FLU

        self.link = MavlinkLink(self.p, self.get_logger())
        self.mav = self.link.mav
        self.signing = BridgeSigning(self.link, self.p.signing) if self.p.signing.enabled else None

        self.status_pub = self.create_publisher(BridgeStatus, "bridge_status", status_qos())
        self.imu_pub = self.create_publisher(Imu, "imu", status_qos())
        self.odom_pub = (None if self.p.odometry_source == "none"
                         else self.create_publisher(Odometry, "fc_odom", status_qos()))
        self.create_subscription(MotorCommands, self.p.command_topic, self._on_command,
                                 control_qos(self.p.best_effort_commands))
        self.create_service(Trigger, "~/arm", self._on_arm)
        self.create_service(Trigger, "~/disarm", self._on_disarm)
        self.create_timer(1.0 / self.p.poll_rate_hz, self._on_poll)
        self.create_timer(1.0 / self.p.heartbeat_rate_hz, self._send_heartbeat)
        self.create_timer(1.0 / self.p.status_rate_hz, self._publish_status)
        if self.signing is not None:
            self.create_timer(self.p.signing.state_save_period_s, self.signing.save_if_changed)
        self._send_heartbeat()
        self.get_logger().info(
            f"MAVLink 2 bridge on {self.p.connection_url} as {self.p.system_id}/{self.p.component_id} -> "
            f"{self.p.target_system}/{self.p.target_component}, output {self.p.output_message}, "
            f"signing {'on' if self.p.signing.enabled else 'off'}; disarmed")

    # --- commands -----------------------------------------------------------------------------------
    def _on_command(self, msg: MotorCommands):
        now = time.monotonic()
        field = {"normalized": msg.normalized, "rotor_speed": msg.rotor_speed_rad_s,
                 "thrust": msg.thrust_n}[self.p.command_source]
        result = self.safety.on_command(now, stamp_to_ns(msg.header.stamp),
                                        convert_command(self.p.command_source, field, self.vehicle),
                                        self.get_clock().now().nanoseconds)
        if not result.accepted:
            if not result.reason:  # the same stamp again: ignored (btc_common.stamp_policy)
                return
            self.get_logger().warning(f"motor command rejected, not forwarded: {result.reason} "
                                      f"({self.safety.commands_rejected} rejected)",
                                      throttle_duration_sec=LOG_THROTTLE_S)
            return
        if result.forward:
            self._send_outputs(self.safety.last_command, now)
            self.commands_sent += 1
        if result.transition:
            self._on_transition(result.transition)

    def _send_outputs(self, values: np.ndarray, now: float):
        v = [float(x) for x in values]
        if self.p.output_message == OUTPUT_SET_ACTUATOR_CONTROL_TARGET:
            # controls[4..7] are no motors of ours: NaN keeps them disarmed.
            self.mav.set_actuator_control_target_send(int(now * 1e6), self.p.actuator_group, self.p.target_system,
                                                      self.p.target_component, v + [math.nan] * 4)
        else:
            self.mav.command_long_send(self.p.target_system, self.p.target_component,
                                       mavlink.MAV_CMD_DO_SET_ACTUATOR, 0, *v, math.nan, math.nan,
                                       float(self.p.actuator_set_index))
        self.last_output = np.asarray(values, dtype=float)
        self.safety.note_output_sent(now)

    # --- services -------------------------------------------------------------------------------------
    def _on_arm(self, _request, response):
        response.success, response.message = self.safety.request_arm(time.monotonic())
        if response.success:
            self._on_transition(response.message)
        else:
            self.get_logger().warning(response.message)
        return response

    def _on_disarm(self, _request, response):
        now = time.monotonic()
        response.success, response.message = self.safety.request_disarm(now)
        self._send_outputs(self.disarmed_value, now)
        self._on_transition(response.message)
        return response

    # --- periodic ------------------------------------------------------------------------------------
    def _on_poll(self):
        now = time.monotonic()
        for msg in self.link.receive(now):
            self._on_mavlink(msg, now)
        transition = self.safety.tick(now)
        if self.safety.disarmed_output_due(now):
            self._send_outputs(self.disarmed_value, now)
        if transition:
            self._on_transition(transition)

    def _send_heartbeat(self):
        if self.safety.forwarding:
            state = mavlink.MAV_STATE_ACTIVE
        elif self.safety.failsafe:
            state = mavlink.MAV_STATE_CRITICAL
        else:
            state = mavlink.MAV_STATE_STANDBY
        self.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, state)

    def _on_transition(self, reason: str):
        if self.safety.failsafe or "lost" in reason:  # rclpy: one severity per call site
            self.get_logger().warning(reason)
        else:
            self.get_logger().info(reason)
        self._publish_status()

    def _publish_status(self):
        now = time.monotonic()
        s = BridgeStatus()
        s.header.stamp = self.get_clock().now().to_msg()
        s.link_up = self.safety.link_up(now)
        s.armed = self.safety.armed
        s.failsafe = self.safety.failsafe
        s.heartbeat_age_s = float(self.safety.heartbeat_age_s(now))
        s.commands_sent = self.commands_sent
        s.commands_rejected = self.safety.commands_rejected
        s.signing_rejected = 0 if self.signing is None else self.signing.rejected
        s.last_output = [float(x) for x in self.last_output]
        s.reason = self.safety.reason
        self.status_pub.publish(s)

    # --- telemetry -----------------------------------------------------------------------------------
    def _on_mavlink(self, msg, now: float):
        handler = {
            "HEARTBEAT": self._on_heartbeat,
            "ATTITUDE_QUATERNION": self._on_attitude,
            "HIGHRES_IMU": self._on_highres_imu,
            "SCALED_IMU": self._on_scaled_imu,
            "LOCAL_POSITION_NED": self._on_local_position,
            "ODOMETRY": self._on_odometry,
        }.get(msg.get_type())
        if handler is not None:
            handler(msg, now)

    def _on_heartbeat(self, msg, now: float):
        if self.link.is_vehicle_heartbeat(msg):
            transition = self.safety.on_vehicle_heartbeat(now)
            if transition:
                self._on_transition(transition)

    def _bad_telemetry(self, msg):
        self.get_logger().warning(f"non-finite or invalid {msg.get_type()} ignored",
                                  throttle_duration_sec=LOG_THROTTLE_S)

    def _on_attitude(self, msg, _now: float):
        q = [msg.q1, msg.q2, msg.q3, msg.q4]
        rates = [msg.rollspeed, msg.pitchspeed, msg.yawspeed]
        if not all_finite(q + rates) or np.linalg.norm(q) < 0.5:
            return self._bad_telemetry(msg)
        self.q_map_base = quaternion_ned_frd_to_enu_flu(q)
        self.w_body_rad_s = vector_frd_to_flu(rates)

    def _on_highres_imu(self, msg, _now: float):
        if self.p.imu_source != "highres_imu":
            return
        acc, gyro = [msg.xacc, msg.yacc, msg.zacc], [msg.xgyro, msg.ygyro, msg.zgyro]
        if not all_finite(acc + gyro):
            return self._bad_telemetry(msg)
        self._publish_imu(vector_frd_to_flu(acc), vector_frd_to_flu(gyro))

    def _on_scaled_imu(self, msg, _now: float):
        if self.p.imu_source != "scaled_imu":
            return
        acc, gyro = scaled_imu_to_si([msg.xacc, msg.yacc, msg.zacc], [msg.xgyro, msg.ygyro, msg.zgyro])
        self._publish_imu(vector_frd_to_flu(acc), vector_frd_to_flu(gyro))

    def _publish_imu(self, acc_flu: np.ndarray, gyro_flu: np.ndarray):
        m = Imu()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = self.p.frame_body
        if self.q_map_base is None:
            m.orientation_covariance[0] = -1.0  # sensor_msgs/Imu: orientation unknown
        else:
            _set_quaternion(m.orientation, self.q_map_base)
        _set_vector(m.angular_velocity, gyro_flu)
        _set_vector(m.linear_acceleration, acc_flu)
        self.imu_pub.publish(m)

    def _on_local_position(self, msg, _now: float):
        if self.p.odometry_source != "local_position_ned" or self.q_map_base is None:
            return
        pos, vel = [msg.x, msg.y, msg.z], [msg.vx, msg.vy, msg.vz]
        if not all_finite(pos + vel):
            return self._bad_telemetry(msg)
        v_body = world_velocity_to_body(self.q_map_base, vector_ned_to_enu(vel))
        self._publish_odom(vector_ned_to_enu(pos), self.q_map_base, v_body, self.w_body_rad_s)

    def _on_odometry(self, msg, _now: float):
        if self.p.odometry_source != "odometry":
            return
        pos, q = [msg.x, msg.y, msg.z], list(msg.q)
        vel, rates = [msg.vx, msg.vy, msg.vz], [msg.rollspeed, msg.pitchspeed, msg.yawspeed]
        if (msg.frame_id != mavlink.MAV_FRAME_LOCAL_NED
                or msg.child_frame_id not in (mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_LOCAL_NED)
                or not all_finite(pos + q + vel + rates) or np.linalg.norm(q) < 0.5):
            return self._bad_telemetry(msg)
        q_map_base = quaternion_ned_frd_to_enu_flu(q)
        if msg.child_frame_id == mavlink.MAV_FRAME_BODY_FRD:
            v_body = vector_frd_to_flu(vel)
        else:  # velocity given in the local NED frame
            v_body = world_velocity_to_body(q_map_base, vector_ned_to_enu(vel))
        self._publish_odom(vector_ned_to_enu(pos), q_map_base, v_body, vector_frd_to_flu(rates))

    def _publish_odom(self, p_world, q_map_base, v_body, w_body):
        m = Odometry()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = self.p.frame_world
        m.child_frame_id = self.p.frame_body
        pos = m.pose.pose.position
        pos.x, pos.y, pos.z = (float(x) for x in p_world)
        _set_quaternion(m.pose.pose.orientation, q_map_base)
        _set_vector(m.twist.twist.linear, v_body)
        _set_vector(m.twist.twist.angular, w_body)
        self.odom_pub.publish(m)

    # --- shutdown ------------------------------------------------------------------------------------
    def destroy_node(self):
        try:  # last word to the vehicle: motors off
            self._send_outputs(self.disarmed_value, time.monotonic())
            self.link.close()
        except Exception as exc:  # shutting down anyway: report, never raise
            self.get_logger().warning(f"closing the MAVLink connection: {exc}")
        if self.signing is not None:
            self.signing.close()  # after the last signed message
        return super().destroy_node()


def _set_quaternion(dst, q_wxyz):
    dst.w, dst.x, dst.y, dst.z = (float(x) for x in q_wxyz)


def _set_vector(dst, v):
    dst.x, dst.y, dst.z = (float(x) for x in v)


def main(args=None):
    return run_node(MavlinkBridge, args)


if __name__ == "__main__":
    raise SystemExit(main())
