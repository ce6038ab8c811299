"""px4_standin: a stand-in PX4 flight controller (v1.16 px4_msgs over DDS) flying the BTC plant core.

It is sim_node (the same plant, /clock, lockstep, impulses, rotor_state, sim_status; sim_node's parameters from
config/btc_dynamics_sim.yaml) speaking PX4's uXRCE-DDS topics with PX4's QoS: pub /fmu/out/vehicle_odometry
(NED / FRD, microsecond timestamps), /fmu/out/vehicle_status_v1, /fmu/out/vehicle_command_ack; sub
/fmu/in/actuator_motors, /fmu/in/offboard_control_mode, /fmu/in/vehicle_command; its ground truth on truth/odom.
:class:`Px4Emulator` (no rclpy) emulates PX4's offboard entry, arming, command acks, motor outputs and the stop on
offboard loss, and lockstep on ActuatorMotors.timestamp_sample. Independent of btc_hardware's conversions on
purpose: it is what the bridge is tested against. Behaviour in detail: src/btc_dynamics_sim/README.md.
"""

from __future__ import annotations

import sys

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from btc_common.node_common import control_qos, run_node
from btc_common.rotations import quat_to_rot, rot_to_quat
from px4_msgs.msg import (
    ActuatorMotors,
    OffboardControlMode,
    VehicleCommand,
    VehicleCommandAck,
    VehicleOdometry,
    VehicleStatus,
)

from .sim_node import SimNode

COM_OF_LOSS_T_S = 1.0  # PX4 default: offboard signal lost after 1 s
STATUS_PERIOD_S = 0.5  # VehicleStatus at least at 2 Hz (and on every change)
T_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # ENU <-> NED (its own inverse)
T_FRD_FLU = np.diag([1.0, -1.0, -1.0])  # FLU <-> FRD
US = 1_000_000


def px4_us(t_s: float) -> int:
    return int(round(t_s * US))


class Px4Emulator:
    """Arming / offboard / output logic of the stand-in (sim time t in s passed in)."""

    def __init__(self, omega_max_rad_s: float, num_rotors: int = 4):
        self.omega_max = omega_max_rad_s
        self.slots = list(range(num_rotors))
        self.armed = False
        self.armed_once = False
        self.nav_state = VehicleStatus.NAVIGATION_STATE_POSCTL
        self.last_offboard_t: float | None = None
        self.control = np.full(ActuatorMotors.NUM_CONTROLS, np.nan)
        self.reversible = 0
        self.changed = True

    def offboard_fresh(self, t: float) -> bool:
        return self.last_offboard_t is not None and t - self.last_offboard_t <= COM_OF_LOSS_T_S

    def on_offboard_mode(self, t: float, direct_actuator: bool) -> None:
        if direct_actuator:
            self.last_offboard_t = t

    def on_actuator_motors(self, control, reversible_flags: int) -> None:
        self.control = np.asarray(control, dtype=float)
        self.reversible = int(reversible_flags)

    def on_command(self, t: float, command: int, param1: float, param2: float) -> int:
        if command == VehicleCommand.VEHICLE_CMD_DO_SET_MODE:
            if int(param1) & 1 and int(param2) == 6:  # custom mode, PX4_CUSTOM_MAIN_MODE_OFFBOARD
                if not self.offboard_fresh(t):
                    return VehicleCommandAck.VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED
                self._set(nav_state=VehicleStatus.NAVIGATION_STATE_OFFBOARD)
                return VehicleCommandAck.VEHICLE_CMD_RESULT_ACCEPTED
            return VehicleCommandAck.VEHICLE_CMD_RESULT_UNSUPPORTED
        if command == VehicleCommand.VEHICLE_CMD_COMPONENT_ARM_DISARM:
            if param1 >= 0.5:
                if self.nav_state != VehicleStatus.NAVIGATION_STATE_OFFBOARD or not self.offboard_fresh(t):
                    return VehicleCommandAck.VEHICLE_CMD_RESULT_DENIED
                self._set(armed=True)
                self.armed_once = True
            else:
                self._set(armed=False)
            return VehicleCommandAck.VEHICLE_CMD_RESULT_ACCEPTED
        return VehicleCommandAck.VEHICLE_CMD_RESULT_UNSUPPORTED

    def rotor_speeds_rad_s(self, t: float) -> np.ndarray:
        """Signed rotor speed commands of the plant's rotors (0 when PX4 would not drive the motors)."""
        if not self.armed or self.nav_state != VehicleStatus.NAVIGATION_STATE_OFFBOARD or not self.offboard_fresh(t):
            return np.zeros(len(self.slots))
        u = self.control[self.slots]
        reversible = np.array([bool(self.reversible >> k & 1) for k in self.slots])
        u = np.where(np.isfinite(u) & (reversible | (u >= 0.0)), np.clip(u, -1.0, 1.0), 0.0)
        return u * self.omega_max

    def _set(self, **changes) -> None:
        for k, v in changes.items():
            if getattr(self, k) != v:
                setattr(self, k, v)
                self.changed = True


def vehicle_odometry_ned(t_s: float, p_enu, v_enu, q_enu_flu, w_flu) -> VehicleOdometry:
    """The plant state as PX4's EKF2 publishes it: NED position / velocity, FRD -> NED attitude, FRD rates."""
    m = VehicleOdometry()
    m.timestamp = m.timestamp_sample = px4_us(t_s)
    m.pose_frame = VehicleOdometry.POSE_FRAME_NED
    m.position = (T_NED_ENU @ np.asarray(p_enu, dtype=float)).tolist()
    r_ned_frd = T_NED_ENU @ quat_to_rot(np.asarray(q_enu_flu, dtype=float)) @ T_FRD_FLU
    m.q = rot_to_quat(r_ned_frd).tolist()
    m.velocity_frame = VehicleOdometry.VELOCITY_FRAME_NED
    m.velocity = (T_NED_ENU @ np.asarray(v_enu, dtype=float)).tolist()
    m.angular_velocity = (T_FRD_FLU @ np.asarray(w_flu, dtype=float)).tolist()
    m.position_variance = [1e-4, 4e-4, 9e-4]  # N, E, D: distinct on purpose (the bridge must swap N and E)
    m.orientation_variance = [1e-5, 1e-5, 4e-5]
    m.velocity_variance = [1e-3, 1e-3, 2e-3]
    return m


class Px4StandinNode(SimNode):
    def __init__(self):
        super().__init__()
        self.px4 = Px4Emulator(self.vehicle.omega_max_rad_s)
        # sim_node's BTC-side endpoints: odometry becomes ground truth on truth/odom, motor_cmd is not ours here.
        self.destroy_publisher(self.pub_odom)
        self.pub_odom = self.create_publisher(Odometry, "truth/odom", control_qos())
        for sub in list(self.subscriptions):
            if sub.topic_name.endswith("/motor_cmd"):
                self.destroy_subscription(sub)
        out_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        in_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                            durability=DurabilityPolicy.VOLATILE)
        self.pub_px4_odom = self.create_publisher(VehicleOdometry, "/fmu/out/vehicle_odometry", out_qos)
        self.pub_px4_status = self.create_publisher(VehicleStatus, "/fmu/out/vehicle_status_v1", out_qos)
        self.pub_px4_ack = self.create_publisher(VehicleCommandAck, "/fmu/out/vehicle_command_ack", out_qos)
        self.create_subscription(ActuatorMotors, "/fmu/in/actuator_motors", self.on_actuator_motors, in_qos)
        self.create_subscription(OffboardControlMode, "/fmu/in/offboard_control_mode", self.on_offboard_mode, in_qos)
        self.create_subscription(VehicleCommand, "/fmu/in/vehicle_command", self.on_vehicle_command, in_qos)
        self.status_sent_s = -1.0
        self.motors_sample_us = -1
        self.create_timer(STATUS_PERIOD_S, self.publish_px4_status)
        self.get_logger().info("PX4 stand-in: /fmu/in, /fmu/out (px4_msgs v1.16), disarmed, not in offboard")

    # ---------------------------------------------------------------- PX4 in
    def on_offboard_mode(self, msg: OffboardControlMode) -> None:
        self.px4.on_offboard_mode(self.plant.state.t_s, bool(msg.direct_actuator))

    def on_actuator_motors(self, msg: ActuatorMotors) -> None:
        self.px4.on_actuator_motors(msg.control, msg.reversible_flags)
        self.motors_sample_us = int(msg.timestamp_sample)
        self.answer_if_due()

    def answer_if_due(self) -> None:
        """Lockstep: the latest ActuatorMotors answers t_k if it was computed for t_k, drives our motors (not the
        all-NaN disarmed value) and PX4 is armed (a disarmed vehicle waits on its stand: time does not move)."""
        ours = self.px4.control[self.px4.slots]
        if (self.p.lockstep and self.started and not self.answered and self.px4.armed
                and np.any(np.isfinite(ours)) and self.motors_sample_us == px4_us(self.plant.state.t_s)):
            self.answered = True
            self.advance()

    def on_vehicle_command(self, msg: VehicleCommand) -> None:
        result = self.px4.on_command(self.plant.state.t_s, int(msg.command), float(msg.param1), float(msg.param2))
        ack = VehicleCommandAck()
        ack.timestamp = px4_us(self.plant.state.t_s)
        ack.command, ack.result = int(msg.command), int(result)
        ack.target_system, ack.target_component = int(msg.source_system), int(msg.source_component)
        self.pub_px4_ack.publish(ack)
        self.get_logger().info(f"VehicleCommand {msg.command} ({msg.param1:g}, {msg.param2:g}): result {result}")
        self.publish_px4_status()
        self.answer_if_due()  # armed now: the output already waiting for this state counts

    # ---------------------------------------------------------------- stepping and output
    def held_command(self) -> np.ndarray:
        self.command = self.px4.rotor_speeds_rad_s(self.plant.state.t_s)
        return self.command

    def lockstep_listeners_ready(self) -> bool:
        """PX4's odometry has its reader (the bridge; the BTC nodes behind it are not visible from here, and time
        only moves once the bridge has armed us); SimNode.on_lockstep_start adds the settling delay."""
        return self.pub_px4_odom.get_subscription_count() >= min(1, self.p.lockstep_min_subscribers)

    def on_lockstep_timeout(self) -> None:
        if self.started and not self.answered and self.px4.armed_once:
            self.advance()  # PX4's clock runs on without the companion's answer
        else:
            super().on_lockstep_timeout()

    def publish_state(self) -> None:
        super().publish_state()  # /clock, truth/odom, rotor_state, ext_wrench, markers, sim_status
        if not hasattr(self, "px4"):  # sim_node's constructor publishes once before the PX4 side exists
            return
        st = self.plant.state
        self.pub_px4_odom.publish(vehicle_odometry_ned(st.t_s, st.p_world_m, st.v_world_m_s, st.q_wxyz,
                                                       st.w_body_rad_s))
        if self.px4.changed or st.t_s - self.status_sent_s >= STATUS_PERIOD_S:
            self.publish_px4_status()

    def publish_px4_status(self) -> None:
        s = VehicleStatus()
        s.timestamp = px4_us(self.plant.state.t_s)
        s.arming_state = VehicleStatus.ARMING_STATE_ARMED if self.px4.armed else VehicleStatus.ARMING_STATE_DISARMED
        s.nav_state = s.nav_state_user_intention = self.px4.nav_state
        s.vehicle_type = VehicleStatus.VEHICLE_TYPE_ROTARY_WING
        s.system_id, s.component_id = 1, 1
        s.pre_flight_checks_pass = True
        self.pub_px4_status.publish(s)
        self.px4.changed = False
        self.status_sent_s = self.plant.state.t_s


def wants_help(argv: list[str]) -> bool:
    """-h / --help before any --ros-args block."""
    head = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    return any(a in ("-h", "--help") for a in head)


def main(args=None):
    if wants_help(list(sys.argv if args is None else args)):
        print(__doc__)
        print("usage: ros2 run btc_dynamics_sim px4_standin [--ros-args ...]  (sim_node's parameters)")
        return 0
    sys.exit(run_node(Px4StandinNode, args))


if __name__ == "__main__":
    main()
