"""sim_node: the bidirectional quadrotor plant on the ROS graph (thin shell around plant.Plant).

It owns sim time (/clock) and converts messages; sim_stepping.SimStepping judges the motor commands (bad input
never reaches the plant) and decides the steps. Real time: a wall timer advances the plant one odometry period per
tick (scaled by real_time_factor) with the held command. Lockstep: the state at t_k is published and the plant
advances to t_k+1 only after the command answering t_k arrived, re-published every lockstep_timeout_s until then
(docs/design.md, "Tick contract"). ``stamp_clock: system`` (real time only): the outputs are stamped with the
system clock, on a grid one odometry period apart from the node's start (a late timer tick publishes the states
it owes at once), and /clock is not published, so the flight nodes run on system time as beside a real vehicle
(impulse start stamps are read in that clock too). Names are relative to the node's namespace. Topics and
service: src/btc_dynamics_sim/README.md.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import MarkerArray

from btc_common.node_common import (
    control_qos,
    load_node_parameters,
    run_node,
    status_qos,
    typed_parameters,
    vehicle_parameters,
    wall_time_s,
)
from btc_common.node_logging import FastLogging
from btc_common.odometry import estimate_to_odometry, ns_to_stamp, s_to_stamp, stamp_to_ns, stamp_to_s
from btc_common.params_io import ParameterError
from btc_common.rotations import quat_to_rot
from btc_common.types import StateEstimate
from btc_common.vehicle import VehicleParams
from btc_common.wire import CLOCK, MOTOR_COMMANDS, ODOMETRY, Decoder, encode, new_message
from btc_msgs.msg import Impulse as ImpulseMsg
from btc_msgs.msg import MotorCommands, RotorState, SimStatus
from btc_msgs.srv import InjectImpulse

from .outcome import EpisodeOutcome
from .params import PACKAGE, SimNodeParams
from .plant import Plant
from .plant_state import PlantState
from .sim_markers import AirframeMarkers
from .sim_stepping import SimStepping, impulse_request


class SimNode(FastLogging, Node):
    def __init__(self, **node_options):
        """``node_options``: rclpy Node keyword arguments (cli_args, context...: btc_bringup's graph_container)."""
        super().__init__("sim_node", automatically_declare_parameters_from_overrides=True, **node_options)
        values = load_node_parameters(self, PACKAGE, "sim_node", with_vehicle=True, schema=SimNodeParams)
        self.vehicle: VehicleParams = vehicle_parameters(values)
        self.p: SimNodeParams = typed_parameters(values, SimNodeParams)
        if self.get_parameter("use_sim_time").value:
            if self.p.stamp_clock == "system":  # its clock would wait for a /clock nobody publishes
                raise ParameterError("use_sim_time", "stamp_clock system stamps with the system clock: use_sim_time "
                                     "must be false")
            self.get_logger().warn("use_sim_time is ignored: sim_node is the source of /clock")

        self.plant = Plant(self.vehicle, physics_rate_hz=self.p.physics_rate_hz, model=self.p.plant_model)
        self.dt_s = 1.0 / self.p.odom_rate_hz
        state0 = self.plant.hover_state(position_m=self.p.initial_position_m, yaw_rad=self.p.initial_yaw_rad)
        if not self.p.start_at_hover:
            state0 = PlantState.from_vector(0.0, np.concatenate([state0.to_vector()[:13], np.zeros(4)]))
        self.plant.reset(state0, t_s=0.0)
        self.stepping = SimStepping(state0.omega_rad_s, self.vehicle.omega_max_rad_s, self.p.command_timeout_s,
                                    self.p.lockstep, self.p.lockstep_start_delay_s)
        self.markers = AirframeMarkers(self.vehicle, self.p.frame_world)
        self._msgs: tuple | None = None  # rotor state, wrench: filled in place (publish_state)
        # /clock and odom go out as CDR bytes of rosbags objects filled in place, motor_cmd is read from its bytes
        # (btc_common.wire: a tenth of rclpy's message conversion); bytes that are not a command are dropped.
        self._clock_msg, self._odom_msg = new_message(CLOCK), new_message(ODOMETRY)
        self.cmd_wire = Decoder(MOTOR_COMMANDS, lambda text: self.get_logger().warn(text, throttle_duration_sec=1.0))

        cq = control_qos()
        # stamp_clock system: the outputs carry the system clock and /clock is not published. The state goes
        # out on a grid of the system clock, one odometry period apart from the node's start (as a sensor's
        # frames): stamp = stamp_offset_ns + plant time (on_realtime_tick keeps the plant on the grid).
        self.system_stamps = self.p.stamp_clock == "system"
        self.stamp_offset_ns = self.get_clock().now().nanoseconds if self.system_stamps else 0
        self.period_ns = int(round(self.dt_s * 1e9))
        self.pub_clock = None if self.system_stamps else self.create_publisher(Clock, "/clock", cq)
        self.pub_odom = self.create_publisher(Odometry, "odom", cq)
        self.pub_rotor = self.create_publisher(RotorState, "rotor_state", cq)
        self.pub_wrench = self.create_publisher(WrenchStamped, "ext_wrench", cq)
        self.pub_markers = self.create_publisher(MarkerArray, "markers", status_qos())
        self.pub_status = self.create_publisher(SimStatus, "sim_status", status_qos())
        self.create_subscription(MotorCommands, "motor_cmd", self.cmd_wire.into(self.on_motor_cmd), cq, raw=True)
        self.create_subscription(ImpulseMsg, "impulse", self.on_impulse, status_qos())
        self.create_service(InjectImpulse, "inject_impulse", self.on_inject_impulse)

        if self.p.lockstep:
            # Re-publication when an answer is overdue: restarted by every publication (publish_state), so it
            # fires lockstep_timeout_s after the last one, never while the graph keeps answering.
            self.republish_timer = self.create_timer(self.p.lockstep_timeout_s, self.on_lockstep_timeout)
            self.start_timer = self.create_timer(0.02, self.on_lockstep_start)
        else:
            self.create_timer(self.dt_s / self.p.real_time_factor, self.on_realtime_tick)
            self.publish_state()
        self.get_logger().info(
            f"plant ready: {'lockstep' if self.p.lockstep else f'real time x{self.p.real_time_factor:.2f}'}, "
            f"physics {self.p.physics_rate_hz:.0f} Hz, odom {self.p.odom_rate_hz:.0f} Hz, "
            f"hover {self.vehicle.hover_rotor_speed_rad_s:.1f} rad/s, {self.p.plant_model}")

    # The lockstep state and the command the plant flies live in self.stepping (px4_standin sets them too).
    started = property(lambda self: self.stepping.started)
    answered = property(lambda self: self.stepping.answered, lambda self, v: setattr(self.stepping, "answered", v))
    command = property(lambda self: self.stepping.command, lambda self, v: setattr(self.stepping, "command", v))

    # ---------------------------------------------------------------- input
    def on_motor_cmd(self, msg) -> None:
        """btc_msgs/MotorCommands (a rosbags object from the raw subscription, or an rclpy message)."""
        reason, advance = self.stepping.on_command(np.array(msg.rotor_speed_rad_s, dtype=float),
                                                   stamp_to_ns(msg.header.stamp), self.plant.state.t_s,
                                                   self.stamp_now_ns())
        if reason is not None:
            self.get_logger().warn(f"motor command rejected ({self.stepping.rejected}): {reason}; holding last valid",
                                   throttle_duration_sec=1.0)
        if advance:
            self.advance()

    def on_impulse(self, msg: ImpulseMsg) -> None:
        ok, why = self.schedule(msg)
        if not ok:
            self.get_logger().error(f"impulse rejected: {why}")

    def on_inject_impulse(self, request, response):
        response.accepted, response.message = self.schedule(request.impulse)
        return response

    def schedule(self, msg: ImpulseMsg) -> tuple[bool, str]:
        f, r = msg.force_world_n, msg.point_body_m
        start_s = stamp_to_s(msg.start)
        if self.system_stamps:  # a start in the stamps' clock -> plant time
            start_s = (stamp_to_ns(msg.start) - self.stamp_offset_ns) / 1e9
        impulse, text = impulse_request((f.x, f.y, f.z), (r.x, r.y, r.z), msg.duration_s, start_s,
                                        self.plant.state.t_s)
        if impulse is None:
            return False, text
        self.plant.schedule_impulse(impulse)
        self.get_logger().info(text)
        return True, text

    def plant_ns(self) -> int:
        """Plant time in integer ns."""
        return int(round(self.plant.state.t_s * 1e9))

    def stamp_now_ns(self) -> int:
        """Now in the stamps' time: plant time, or the system clock (stamp_clock system)."""
        return self.get_clock().now().nanoseconds if self.system_stamps else self.plant_ns()

    # ---------------------------------------------------------------- stepping
    def held_command(self) -> np.ndarray:
        command, timed_out = self.stepping.held_command(self.plant.state.t_s)
        if timed_out:
            self.get_logger().error(timed_out)
        return command

    def advance(self) -> None:
        self.plant.step(self.held_command(), self.dt_s)
        self.answered = False
        self.publish_state()

    def on_realtime_tick(self) -> None:
        if not self.system_stamps:
            self.advance()
            return
        # System stamps: the grid period the system clock is in now. A tick the timer delivers a period or more
        # late publishes every state it owes, at once (a sensor's frames queued behind a busy CPU): the stream
        # keeps one sample per period, late rather than missing.
        k = (self.get_clock().now().nanoseconds - self.stamp_offset_ns) // self.period_ns
        for _ in range(k - self.plant_ns() // self.period_ns):
            self.advance()

    def lockstep_listeners_ready(self) -> bool:
        return self.pub_odom.get_subscription_count() >= self.p.lockstep_min_subscribers

    def on_lockstep_start(self) -> None:
        """The first state goes out once the graph listens (subscribers, then a settling delay)."""
        if self.stepping.start_due(self.lockstep_listeners_ready(), wall_time_s()):
            self.start_timer.cancel()
            self.publish_state()

    def on_lockstep_timeout(self) -> None:
        if self.stepping.republish_due():
            self.get_logger().warn(f"lockstep: no command for t = {self.plant.state.t_s:.3f} s yet; re-publishing",
                                   throttle_duration_sec=5.0)
            self.publish_state()

    # ---------------------------------------------------------------- output
    def publish_state(self) -> None:
        """The state of the plant on every output topic. The per-tick messages are built once and filled in
        place (_msgs): constructing an Odometry or a RotorState costs more than filling it, and publishing
        converts the message at once, so reusing it is safe."""
        st = self.plant.state
        if self.system_stamps:  # integer ns on the grid: system-clock stamps do not survive float seconds
            stamp_ns = self.stamp_offset_ns + self.plant_ns()
            stamp_s = stamp_ns / 1e9
            stamp = ns_to_stamp(stamp_ns)
        else:
            stamp_ns, stamp_s = None, st.t_s
            stamp = s_to_stamp(stamp_s)
        if self._msgs is None:
            self._msgs = (RotorState(), WrenchStamped())
        rs, w = self._msgs
        if self.pub_clock is not None:
            self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = stamp.sec, stamp.nanosec
            self.pub_clock.publish(encode(self._clock_msg, CLOCK))

        est = StateEstimate(stamp_s, st.p_world_m, st.v_world_m_s, st.q_wxyz, st.w_body_rad_s, stamp_ns)
        odom = estimate_to_odometry(est, self.p.frame_world, self.p.frame_body, out=self._odom_msg)
        self.pub_odom.publish(encode(odom, ODOMETRY))
        if self.p.lockstep:
            self.republish_timer.reset()

        # Ground truth and visualisation only for whoever listens: with no matched subscription a message
        # reaches no one (the QoS is volatile: a later subscriber never gets old samples either), so it is
        # neither built nor published (a recorder, RViz or a test subscribes and gets every tick as before).
        omega = np.asarray(st.omega_rad_s, dtype=float)
        if self.pub_rotor.get_subscription_count():
            rs.header.stamp = stamp
            rs.header.frame_id = self.p.frame_body
            rs.rotor_speed_rad_s = omega.tolist()
            rs.commanded_rad_s = self.command.tolist()
            rs.thrust_n = np.asarray(self.plant.rotor_thrusts_n(omega), dtype=float).tolist()
            rs.reaction_torque_nm = np.asarray(self.plant.rotor_reaction_torques_nm(omega), dtype=float).tolist()
            self.pub_rotor.publish(rs)

        want_markers = self.p.publish_markers and self.pub_markers.get_subscription_count() > 0
        want_wrench = self.pub_wrench.get_subscription_count() > 0
        if want_markers or want_wrench:
            f_world, m_body = self.plant.ext_wrench()
            R = quat_to_rot(st.q_wxyz)
        if want_wrench:
            f_body = R.T @ np.asarray(f_world)
            w.header.stamp = stamp
            w.header.frame_id = self.p.frame_body
            force, torque = w.wrench.force, w.wrench.torque
            force.x, force.y, force.z = float(f_body[0]), float(f_body[1]), float(f_body[2])
            torque.x, torque.y, torque.z = float(m_body[0]), float(m_body[1]), float(m_body[2])
            self.pub_wrench.publish(w)
        if want_markers:
            self.pub_markers.publish(self.markers.update(stamp, st.p_world_m, st.q_wxyz, R, omega, f_world,
                                                         self.plant.active_impulse_point_body_m))
        self.publish_status(stamp)

    def publish_status(self, stamp) -> None:
        out = self.plant.outcome
        events = (out.crashed, out.loc_time_s is not None, out.ground_contact)
        if self.stepping.status_due(events, self.plant.state.t_s):
            self.pub_status.publish(sim_status_message(out, stamp, self.p.frame_world))


def sim_status_message(out: EpisodeOutcome, stamp, frame_world: str) -> SimStatus:
    """btc_msgs/SimStatus of the plant's outcome (times and speeds that did not happen are NaN)."""

    def opt(x: float | None) -> float:
        return math.nan if x is None else float(x)

    msg = SimStatus()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_world
    msg.crashed = bool(out.crashed)
    msg.crash_time_s = opt(out.crash_time_s)
    msg.crash_reason = out.crash_reason
    msg.loss_of_control = out.loc_time_s is not None
    msg.loc_time_s = opt(out.loc_time_s)
    msg.loc_reason = out.loc_reason
    msg.ground_contact = bool(out.ground_contact)
    msg.touchdown_speed_m_s = opt(out.touchdown_speed_m_s)
    msg.peak_tilt_rad = float(out.peak_tilt_rad)
    msg.max_altitude_loss_m = float(out.max_altitude_loss_m)
    return msg


def main(args=None):
    sys.exit(run_node(SimNode, args))


if __name__ == "__main__":
    main()
