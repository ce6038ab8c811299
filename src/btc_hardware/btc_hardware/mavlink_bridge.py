"""mavlink_bridge: motor_cmd -> MAVLink 2 motor outputs, flight-controller telemetry -> ROS.

Thin ROS shell around btc_hardware's cores: ``mavlink_commands`` (conversion, validation),
``mavlink_frames`` (NED/FRD <-> ENU/FLU), ``bridge_safety`` (the arming / failsafe state machine),
``mavlink_signing`` and ``params``. One pymavlink connection (UDP, TCP or serial), polled
non-blocking from a timer on the executor thread, so sending and receiving never race on pymavlink's
state (sequence numbers, signing timestamps) and nothing blocks the executor.

- Out: HEARTBEAT (onboard controller) at heartbeat_rate_hz; every valid command while armed as
  SET_ACTUATOR_CONTROL_TARGET (controls[0..3]) or COMMAND_LONG MAV_CMD_DO_SET_ACTUATOR; the disarmed
  value while disarmed or in failsafe.
- In: the vehicle HEARTBEAT (link up/down); ATTITUDE_QUATERNION + HIGHRES_IMU / SCALED_IMU -> imu;
  LOCAL_POSITION_NED or ODOMETRY -> fc_odom; all converted from NED/FRD to ENU/FLU.
- ~/arm, ~/disarm (std_srvs/Trigger); bridge_status (btc_msgs/BridgeStatus).
- Names are relative to the node's namespace (``btc`` in the default graph: imu is /btc/imu), the
  command_topic parameter included (default motor_cmd).
- MAVLink 2 signing with a key read from signing.key_file; the signing timestamps (local, and the last accepted
  one of every incoming stream) persisted in signing.state_file, so a recording replayed after a restart is
  still a replay.
- UDP: the bridge reads the socket itself, one datagram at a time, so every message is known with its sender
  address; it sends to one address only (udpout: the destination; udpin: the source of the accepted vehicle
  heartbeats, see mavlink_signing.UdpPeer), never to every sender as pymavlink's udpin does.

Safety timing uses the monotonic wall clock (a paused or replayed sim clock must never hold motors on);
message stamps use the node clock (use_sim_time honoured).
"""

from __future__ import annotations

import errno
import math
import os
import socket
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
from btc_common.odometry import stamp_to_ns
from btc_common.params_io import ParameterError
from btc_hardware.bridge_safety import BridgeSafety
from btc_hardware.mavlink_commands import OUTPUT_SET_ACTUATOR_CONTROL_TARGET, convert_command, disarmed_output
from btc_hardware.mavlink_frames import (
    all_finite,
    quaternion_ned_frd_to_enu_flu,
    scaled_imu_to_si,
    vector_frd_to_flu,
    vector_ned_to_enu,
    world_velocity_to_body,
)
from btc_hardware.mavlink_signing import (
    SignatureCheck,
    SigningState,
    UdpPeer,
    default_state_file,
    load_signing_key,
    load_signing_state,
    parse_address,
    save_signing_state,
)
from btc_hardware.params import MavlinkBridgeParams
from btc_msgs.msg import BridgeStatus, MotorCommands

# pymavlink picks the wire protocol when mavutil is imported: MAVLink 2 is needed for signing.
os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")
from pymavlink import mavutil  # noqa: E402

PACKAGE = "btc_hardware"
NODE_KEY = "mavlink_bridge"
MAX_MESSAGES_PER_POLL = 200  # bounded work per timer tick; the rest waits for the next tick
UDP_MAX_DATAGRAM = 65535
LOG_THROTTLE_S = 1.0


class MavlinkBridge(Node):
    def __init__(self):
        super().__init__(NODE_KEY, automatically_declare_parameters_from_overrides=True)
        values = load_node_parameters(self, PACKAGE, NODE_KEY, with_vehicle=True, schema=MavlinkBridgeParams)
        self.p: MavlinkBridgeParams = typed_parameters(values, MavlinkBridgeParams)
        self.vehicle = vehicle_parameters(values)
        if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
            raise RuntimeError("pymavlink was imported before MAVLINK20=1 was set: MAVLink 2 unavailable")
        self.ml = mavutil.mavlink
        self.not_vehicle_types = {self.ml.MAV_TYPE_GCS, self.ml.MAV_TYPE_ONBOARD_CONTROLLER, self.ml.MAV_TYPE_GIMBAL,
                                  self.ml.MAV_TYPE_ADSB, self.ml.MAV_TYPE_CAMERA}
        self.safety = BridgeSafety(self.p.safety)
        self.disarmed_value = disarmed_output(self.p.output_message)
        self.commands_sent = 0
        self.signing_rejected = 0
        self.bad_data = 0
        self.last_output = self.disarmed_value.copy()
        self.q_map_base: np.ndarray | None = None  # latest attitude, ENU/FLU
        self.w_body_rad_s = np.zeros(3)  # latest body rates of ATTITUDE_QUATERNION, FLU

        self.foreign_dropped = 0
        self.conn = self._open_connection()
        self.mav = self.conn.mav
        self.udp_peer = self._setup_udp()
        self.signature_check: SignatureCheck | None = None
        self.state_file = ""
        if self.p.signing.enabled:
            self._setup_signing()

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
        if self.signature_check is not None:
            self.create_timer(self.p.signing.state_save_period_s, self._save_signing_state_if_changed)
        self._send_heartbeat()
        self.get_logger().info(
            f"MAVLink 2 bridge on {self.p.connection_url} as {self.p.system_id}/{self.p.component_id} -> "
            f"{self.p.target_system}/{self.p.target_component}, output {self.p.output_message}, "
            f"signing {'on' if self.p.signing.enabled else 'off'}; disarmed")

    # --- setup ------------------------------------------------------------------------------------
    def _open_connection(self):
        try:
            return mavutil.mavlink_connection(self.p.connection_url, baud=self.p.baud_rate,
                                              source_system=self.p.system_id,
                                              source_component=self.p.component_id)
        except ImportError as exc:  # serial without pyserial
            raise ParameterError("connection_url", f"cannot open: {exc} (serial links need pyserial)") from exc
        except (OSError, ValueError) as exc:
            raise ParameterError("connection_url", f"cannot open: {exc}") from exc

    def _setup_udp(self) -> UdpPeer | None:
        """UDP links: the bridge reads the socket itself and talks to one address (see UdpPeer)."""
        if not isinstance(self.conn, mavutil.mavudp):
            return None
        if not self.conn.udp_server:  # udpout: the destination, and only it
            host, port = self.conn.destination_addr
            try:
                fixed = (socket.gethostbyname(host), port)
            except OSError as exc:
                raise ParameterError("connection_url", f"cannot resolve {host}: {exc}") from exc
            return UdpPeer(self.p.link_timeout_s, fixed)
        fixed = None
        if self.p.udp_peer:
            host, port = parse_address(self.p.udp_peer)
            try:
                fixed = (socket.gethostbyname(host), port)
            except OSError as exc:
                raise ParameterError("udp_peer", f"cannot resolve {host}: {exc}") from exc
        self.conn.write = self._write_to_udp_peer  # pymavlink's would send to every sender ever heard
        return UdpPeer(self.p.link_timeout_s, fixed)

    def _write_to_udp_peer(self, buf):
        if self.udp_peer.address is None:
            return  # no vehicle yet: nobody to send to
        try:
            self.conn.port.sendto(buf, self.udp_peer.address)
        except OSError as exc:
            self.get_logger().warning(f"MAVLink send error: {exc}", throttle_duration_sec=LOG_THROTTLE_S)

    def _setup_signing(self):
        sp = self.p.signing
        key = load_signing_key(sp.key_file)
        if os.stat(sp.key_file).st_mode & 0o077:
            self.get_logger().warning("signing key file is readable by group/others: chmod 600 it")
        self.state_file = sp.state_file or default_state_file(sp.key_file)
        state = load_signing_state(self.state_file)
        if state is None:
            self.get_logger().warning(
                f"no signing state at {self.state_file}: first start (or the file was removed); replay "
                "protection across restarts begins now")
            state = SigningState()
        t_unix = time.time()
        # Unsigned and badly signed messages both reach this callback; returning False rejects them.
        self.conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=self._reject_unsigned,
                                link_id=sp.link_id, initial_timestamp=state.start_timestamp(t_unix))
        self.mav.signing.stream_timestamps = dict(state.streams)
        self.signature_check = SignatureCheck(self.mav.signing)
        self.mav.check_signature = self.signature_check  # the spec's rules, signature first (mavlink_signing)
        try:
            self._save_signing_state()  # at once: an unwritable path is an error now, not after a flight
        except OSError as exc:
            raise ParameterError("signing.state_file", f"cannot write the signing state {self.state_file}: "
                                                       f"{exc}") from exc
        self.get_logger().info(f"signing state {self.state_file}: {len(state.streams)} known stream(s)")

    def _reject_unsigned(self, _mav, msg_id: int) -> bool:
        self.signing_rejected += 1
        check = self.signature_check  # set before any message can arrive
        why = check.last_reason or "unsigned"  # pymavlink calls the check for signed messages only
        check.last_reason = ""
        self.get_logger().warning(f"rejected MAVLink message id {msg_id}: {why} ({self.signing_rejected} "
                                  f"rejected: {check.bad_signatures} wrong signature, {check.replays} replayed, "
                                  f"{check.too_old} too old)", throttle_duration_sec=LOG_THROTTLE_S)
        return False

    def _save_signing_state(self):
        s = self.mav.signing
        save_signing_state(self.state_file, SigningState(int(s.timestamp), dict(s.stream_timestamps)))
        self.signature_check.changed = False

    def _save_signing_state_if_changed(self):
        if self.signature_check.changed:
            try:
                self._save_signing_state()
            except OSError as exc:
                self.get_logger().error(f"cannot write the signing state {self.state_file}: {exc}",
                                        throttle_duration_sec=10.0)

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
                                       self.ml.MAV_CMD_DO_SET_ACTUATOR, 0, *v, math.nan, math.nan,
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
        if self.udp_peer is not None:
            self._receive_udp(now)
        else:
            self._receive_stream(now)
        transition = self.safety.tick(now)
        if self.safety.disarmed_output_due(now):
            self._send_outputs(self.disarmed_value, now)
        if transition:
            self._on_transition(transition)

    def _receive_stream(self, now: float):
        """TCP / serial: one peer by construction; pymavlink's non-blocking receive."""
        for _ in range(MAX_MESSAGES_PER_POLL):
            try:
                msg = self.conn.recv_msg()
            except (OSError, mavutil.mavlink.MAVError) as exc:
                self.get_logger().warning(f"MAVLink receive error: {exc}", throttle_duration_sec=LOG_THROTTLE_S)
                break
            if msg is None:
                break
            self._on_mavlink(msg, now)

    def _receive_udp(self, now: float):
        """One datagram at a time, so that every message is judged with the address it came from."""
        for _ in range(MAX_MESSAGES_PER_POLL):  # datagrams
            try:
                data, addr = self.conn.port.recvfrom(UDP_MAX_DATAGRAM)
            except BlockingIOError:
                return
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                    return
                if exc.errno != errno.ECONNREFUSED:  # an ICMP echo of an earlier send: nothing to read
                    self.get_logger().warning(f"MAVLink receive error: {exc}", throttle_duration_sec=LOG_THROTTLE_S)
                    return
                continue
            addr = addr[:2]
            if not self.udp_peer.admits(addr, now):
                self._drop_foreign(addr)
                continue
            try:
                msgs = self.mav.parse_buffer(data) or []
            except mavutil.mavlink.MAVError as exc:
                msgs = []
                self.get_logger().warning(f"MAVLink receive error: {exc}", throttle_duration_sec=LOG_THROTTLE_S)
            if self.mav.buf_len():  # a datagram ending inside a message: never glue it to the next sender's
                self.bad_data += 1
                self.mav.buf, self.mav.buf_index = bytearray(), 0
                self.mav.expected_length = mavutil.mavlink.HEADER_LEN_V1 + 2
            for msg in msgs:
                if self.udp_peer.is_peer(addr) or self._claims_udp_peer(msg, addr, now):
                    if self._is_vehicle_heartbeat(msg):
                        self.udp_peer.on_vehicle_heartbeat(addr, now)  # the peer's: keeps its place
                    self._on_mavlink(msg, now)
                elif msg.get_type() != "BAD_DATA":
                    self._drop_foreign(addr)

    def _claims_udp_peer(self, msg, addr, now: float) -> bool:
        """A message from an address that is not the peer: only an accepted vehicle heartbeat may take the place."""
        if not self._is_vehicle_heartbeat(msg):
            return False
        old = self.udp_peer.address
        if not self.udp_peer.on_vehicle_heartbeat(addr, now):
            return False
        how = "signed " if self.p.signing.enabled else ""
        if old is None:
            self.get_logger().info(f"UDP peer {addr[0]}:{addr[1]}: the source of the {how}vehicle heartbeat")
        else:
            self.get_logger().warning(f"UDP peer changed from {old[0]}:{old[1]} (silent for more than "
                                      f"{self.p.link_timeout_s} s) to {addr[0]}:{addr[1]}")
        return True

    def _drop_foreign(self, addr):
        self.foreign_dropped += 1
        peer = self.udp_peer.address
        self.get_logger().warning(
            f"dropped MAVLink from {addr[0]}:{addr[1]}: not the vehicle peer "
            f"{'(none yet)' if peer is None else f'{peer[0]}:{peer[1]}'} ({self.foreign_dropped} dropped)",
            throttle_duration_sec=LOG_THROTTLE_S)

    def _send_heartbeat(self):
        if self.safety.forwarding:
            state = self.ml.MAV_STATE_ACTIVE
        elif self.safety.failsafe:
            state = self.ml.MAV_STATE_CRITICAL
        else:
            state = self.ml.MAV_STATE_STANDBY
        self.mav.heartbeat_send(self.ml.MAV_TYPE_ONBOARD_CONTROLLER, self.ml.MAV_AUTOPILOT_INVALID, 0, 0, state)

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
        s.signing_rejected = self.signing_rejected
        s.last_output = [float(x) for x in self.last_output]
        s.reason = self.safety.reason
        self.status_pub.publish(s)

    # --- telemetry -----------------------------------------------------------------------------------
    def _is_vehicle_heartbeat(self, msg) -> bool:
        return msg.get_type() == "HEARTBEAT" and self._from_vehicle(msg) and msg.type not in self.not_vehicle_types

    def _from_vehicle(self, msg) -> bool:
        return msg.get_srcSystem() == self.p.target_system and (
            self.p.target_component == 0 or msg.get_srcComponent() == self.p.target_component)

    def _on_mavlink(self, msg, now: float):
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            if "signature" not in str(getattr(msg, "reason", "")):  # signature rejects are counted already
                self.bad_data += 1
                self.get_logger().warning(f"corrupt MAVLink data: {msg.reason} ({self.bad_data} so far)",
                                          throttle_duration_sec=LOG_THROTTLE_S)
            return
        if not self._from_vehicle(msg):
            return
        handler = {
            "HEARTBEAT": self._on_heartbeat,
            "ATTITUDE_QUATERNION": self._on_attitude,
            "HIGHRES_IMU": self._on_highres_imu,
            "SCALED_IMU": self._on_scaled_imu,
            "LOCAL_POSITION_NED": self._on_local_position,
            "ODOMETRY": self._on_odometry,
        }.get(mtype)
        if handler is not None:
            handler(msg, now)

    def _on_heartbeat(self, msg, now: float):
        # Any type but GCS / companion / peripherals; not pymavlink's probably_vehicle_heartbeat, which
        # also rejects MAV_AUTOPILOT_INVALID, i.e. an ESC board that is no autopilot.
        if msg.type not in self.not_vehicle_types:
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
        if (msg.frame_id != self.ml.MAV_FRAME_LOCAL_NED
                or msg.child_frame_id not in (self.ml.MAV_FRAME_BODY_FRD, self.ml.MAV_FRAME_LOCAL_NED)
                or not all_finite(pos + q + vel + rates) or np.linalg.norm(q) < 0.5):
            return self._bad_telemetry(msg)
        q_map_base = quaternion_ned_frd_to_enu_flu(q)
        if msg.child_frame_id == self.ml.MAV_FRAME_BODY_FRD:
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
            self.conn.close()
        except Exception as exc:  # shutting down anyway: report, never raise
            self.get_logger().warning(f"closing the MAVLink connection: {exc}")
        if self.signature_check is not None:
            try:  # after the last signed message: the state covers everything sent and accepted
                self._save_signing_state()
            except OSError as exc:
                self.get_logger().error(f"cannot write the signing state {self.state_file}: {exc}")
        return super().destroy_node()


def _set_quaternion(dst, q_wxyz):
    dst.w, dst.x, dst.y, dst.z = (float(x) for x in q_wxyz)


def _set_vector(dst, v):
    dst.x, dst.y, dst.z = (float(x) for x in v)


def main(args=None):
    return run_node(MavlinkBridge, args)


if __name__ == "__main__":
    raise SystemExit(main())
