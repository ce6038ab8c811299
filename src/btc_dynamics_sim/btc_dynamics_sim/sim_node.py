"""sim_node: the bidirectional quadrotor plant on the ROS graph (thin shell around plant.Plant).

It owns sim time (/clock), converts messages, and validates motor commands and impulses, so bad input never
reaches the plant. Real time: a wall timer advances the plant one odometry period per tick (scaled by
real_time_factor) with the latest valid command. Lockstep: the state at t_k is published and the plant advances to
t_k+1 only after the command answering t_k arrived; an invalid command still counts as the answer (the last valid
one is held), and an unanswered state is re-published every lockstep_timeout_s (docs/design.md, "Tick contract").
Names are relative to the node's namespace. Topics and service: src/btc_dynamics_sim/README.md.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from geometry_msgs.msg import Point, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from btc_common.node_common import (
    control_qos,
    load_node_parameters,
    run_node,
    status_qos,
    typed_parameters,
    vehicle_parameters,
    wall_time_s,
)
from btc_common.odometry import estimate_to_odometry, s_to_stamp, stamp_to_ns, stamp_to_s
from btc_common.rotations import quat_to_rot
from btc_common.stamp_policy import StampGate
from btc_common.types import StateEstimate
from btc_common.vehicle import VehicleParams
from btc_msgs.msg import Impulse as ImpulseMsg
from btc_msgs.msg import MotorCommands, RotorState, SimStatus
from btc_msgs.srv import InjectImpulse

from .params import PACKAGE, SimNodeParams
from .plant import EpisodeOutcome, Impulse, Plant, PlantState
from .sim_inputs import validate_impulse, validate_rotor_command

_STAMP_EPS_S = 1e-6
STATUS_PERIOD_S = 1.0  # sim seconds between sim_status messages while the outcome's events do not change


class SimNode(Node):
    def __init__(self, **node_options):
        """``node_options``: rclpy Node keyword arguments (cli_args, context...: btc_bringup's graph_container)."""
        super().__init__("sim_node", automatically_declare_parameters_from_overrides=True, **node_options)
        values = load_node_parameters(self, PACKAGE, "sim_node", with_vehicle=True, schema=SimNodeParams)
        self.vehicle: VehicleParams = vehicle_parameters(values)
        self.p: SimNodeParams = typed_parameters(values, SimNodeParams)
        if self.get_parameter("use_sim_time").value:
            self.get_logger().warn("use_sim_time is ignored: sim_node is the source of /clock")

        self.plant = Plant(self.vehicle, physics_rate_hz=self.p.physics_rate_hz, model=self.p.plant_model)
        self.dt_s = 1.0 / self.p.odom_rate_hz
        state0 = self.plant.hover_state(position_m=self.p.initial_position_m, yaw_rad=self.p.initial_yaw_rad)
        if not self.p.start_at_hover:
            state0 = PlantState.from_vector(0.0, np.concatenate([state0.to_vector()[:13], np.zeros(4)]))
        self.plant.reset(state0, t_s=0.0)
        self.command = np.array(state0.omega_rad_s, dtype=float)
        # The stamp policy of every subscriber: a command stamped ahead of the plant's clock (beyond the
        # tolerance) or older than the last accepted one is refused, so one bad stamp cannot lock the input.
        self.cmd_gate = StampGate("motor command")
        self.last_valid_cmd_time_s = 0.0  # sim time of the last accepted command
        self.rejected = 0
        self.answered = False  # lockstep: command for the current state received
        self.timed_out = False
        self.status_events: tuple | None = None  # (crashed, loss of control, ground contact) last published
        self.status_time_s = -math.inf
        self._markers: MarkerArray | None = None  # built on first use, then updated in place (markers())
        self._msgs: tuple | None = None  # clock, odometry, rotor state, wrench: filled in place (publish_state)

        cq = control_qos()
        self.pub_clock = self.create_publisher(Clock, "/clock", cq)
        self.pub_odom = self.create_publisher(Odometry, "odom", cq)
        self.pub_rotor = self.create_publisher(RotorState, "rotor_state", cq)
        self.pub_wrench = self.create_publisher(WrenchStamped, "ext_wrench", cq)
        self.pub_markers = self.create_publisher(MarkerArray, "markers", status_qos())
        self.pub_status = self.create_publisher(SimStatus, "sim_status", status_qos())
        self.create_subscription(MotorCommands, "motor_cmd", self.on_motor_cmd, cq)
        self.create_subscription(ImpulseMsg, "impulse", self.on_impulse, status_qos())
        self.create_service(InjectImpulse, "inject_impulse", self.on_inject_impulse)

        if self.p.lockstep:
            # Poll for the answer; the period only bounds re-publication, not the stepping rate.
            self.create_timer(self.p.lockstep_timeout_s, self.on_lockstep_timeout)
            self.started = False
            self.ready_since: float | None = None
            self.start_timer = self.create_timer(0.02, self.on_lockstep_start)
        else:
            self.create_timer(self.dt_s / self.p.real_time_factor, self.on_realtime_tick)
            self.publish_state()
        self.get_logger().info(
            f"plant ready: {'lockstep' if self.p.lockstep else f'real time x{self.p.real_time_factor:.2f}'}, "
            f"physics {self.p.physics_rate_hz:.0f} Hz, odom {self.p.odom_rate_hz:.0f} Hz, "
            f"hover {self.vehicle.hover_rotor_speed_rad_s:.1f} rad/s, {self.p.plant_model}")

    # ---------------------------------------------------------------- input
    def on_motor_cmd(self, msg: MotorCommands) -> None:
        stamp_s = stamp_to_s(msg.header.stamp)
        speeds = np.array(msg.rotor_speed_rad_s, dtype=float)
        reason = validate_rotor_command(speeds, self.vehicle.omega_max_rad_s)
        duplicate = False
        if reason is None:  # only a valid command may move the stamp reference
            verdict = self.cmd_gate.check(stamp_to_ns(msg.header.stamp), int(round(self.plant.state.t_s * 1e9)))
            duplicate = verdict.duplicate
            if not verdict.accepted and not duplicate:
                reason = verdict.reason
        if reason is not None:
            self.rejected += 1
            self.get_logger().warn(f"motor command rejected ({self.rejected}): {reason}; holding last valid",
                                   throttle_duration_sec=1.0)
        elif not duplicate:
            self.command = speeds
            self.last_valid_cmd_time_s = self.plant.state.t_s
        if self.p.lockstep and self.started and abs(stamp_s - self.plant.state.t_s) < _STAMP_EPS_S \
                and not self.answered:
            self.answered = True
            self.advance()

    def on_impulse(self, msg: ImpulseMsg) -> None:
        ok, why = self.schedule(msg)
        if not ok:
            self.get_logger().error(f"impulse rejected: {why}")

    def on_inject_impulse(self, request, response):
        response.accepted, response.message = self.schedule(request.impulse)
        return response

    def schedule(self, msg: ImpulseMsg) -> tuple[bool, str]:
        f = np.array([msg.force_world_n.x, msg.force_world_n.y, msg.force_world_n.z])
        r = np.array([msg.point_body_m.x, msg.point_body_m.y, msg.point_body_m.z])
        reason = validate_impulse(f, r, msg.duration_s)
        if reason:
            return False, reason
        start_s = stamp_to_s(msg.start)
        now_s = self.plant.state.t_s
        if start_s == 0.0 or start_s < now_s:
            start_s = now_s
        self.plant.schedule_impulse(Impulse(force_world_n=tuple(f), point_body_m=tuple(r),
                                            start_s=start_s, duration_s=float(msg.duration_s)))
        text = f"impulse {f.tolist()} N at {r.tolist()} m for {msg.duration_s:.3f} s from t = {start_s:.3f} s"
        self.get_logger().info(text)
        return True, text

    # ---------------------------------------------------------------- stepping
    def held_command(self) -> np.ndarray:
        if self.plant.state.t_s - self.last_valid_cmd_time_s > self.p.command_timeout_s:
            if not self.timed_out:
                self.get_logger().error(f"no valid motor command for {self.p.command_timeout_s:.2f} s: rotors to zero")
                self.timed_out = True
            return np.zeros(4)
        self.timed_out = False
        return self.command

    def advance(self) -> None:
        self.plant.step(self.held_command(), self.dt_s)
        self.answered = False
        self.publish_state()

    def on_realtime_tick(self) -> None:
        self.advance()

    def lockstep_listeners_ready(self) -> bool:
        return self.pub_odom.get_subscription_count() >= self.p.lockstep_min_subscribers

    def on_lockstep_start(self) -> None:
        """The first state goes out once the graph listens (subscribers, then a settling delay)."""
        if not self.lockstep_listeners_ready():
            return
        now = wall_time_s()
        if self.ready_since is None:
            self.ready_since = now
        if now - self.ready_since >= self.p.lockstep_start_delay_s:
            self.start_timer.cancel()
            self.started = True
            self.publish_state()

    def on_lockstep_timeout(self) -> None:
        if self.started and not self.answered:
            self.get_logger().warn(f"lockstep: no command for t = {self.plant.state.t_s:.3f} s yet; re-publishing",
                                   throttle_duration_sec=5.0)
            self.publish_state()

    # ---------------------------------------------------------------- output
    def publish_state(self) -> None:
        """The state of the plant on every output topic. The per-tick messages are built once and filled in
        place (_msgs): constructing an Odometry or a RotorState costs more than filling it, and publishing
        converts the message at once, so reusing it is safe."""
        st = self.plant.state
        stamp = s_to_stamp(st.t_s)
        if self._msgs is None:
            self._msgs = (Clock(), Odometry(), RotorState(), WrenchStamped())
        clock, odom, rs, w = self._msgs
        clock.clock = stamp
        self.pub_clock.publish(clock)

        R = quat_to_rot(st.q_wxyz)
        est = StateEstimate(st.t_s, st.p_world_m, st.v_world_m_s, st.q_wxyz, st.w_body_rad_s)
        self.pub_odom.publish(estimate_to_odometry(est, self.p.frame_world, self.p.frame_body, out=odom))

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
        if want_wrench:
            f_body = R.T @ np.asarray(f_world)
            w.header.stamp = stamp
            w.header.frame_id = self.p.frame_body
            force, torque = w.wrench.force, w.wrench.torque
            force.x, force.y, force.z = float(f_body[0]), float(f_body[1]), float(f_body[2])
            torque.x, torque.y, torque.z = float(m_body[0]), float(m_body[1]), float(m_body[2])
            self.pub_wrench.publish(w)
        if want_markers:
            self.pub_markers.publish(self.markers(stamp, R, omega, f_world))
        self.publish_status(stamp)

    def publish_status(self, stamp) -> None:
        out = self.plant.outcome
        events = (out.crashed, out.loc_time_s is not None, out.ground_contact)
        t_s = self.plant.state.t_s
        if events == self.status_events and t_s - self.status_time_s < STATUS_PERIOD_S - _STAMP_EPS_S:
            return
        self.status_events, self.status_time_s = events, t_s
        self.pub_status.publish(sim_status_message(out, stamp, self.p.frame_world))

    def markers(self, stamp, R: np.ndarray, omega: np.ndarray, f_world: np.ndarray) -> MarkerArray:
        """Airframe in the map frame: arms, rotors coloured by signed speed, body z axis, impulse arrow.

        One MarkerArray is built once and updated in place every tick (building seven markers anew cost
        ~0.3 ms a tick, more than the plant); the impulse arrow, whose fields depend on whether an impulse
        acts, is made anew. Publishing converts the message at once, so reusing it is safe.
        """
        st = self.plant.state
        p = np.asarray(st.p_world_m, dtype=float)
        rotors_world = (p + (R @ self.vehicle.rotor_positions_body_m.T).T).tolist()
        px, py, pz = p.tolist()
        if self._markers is None:
            self._markers = self._marker_template()
        arr = self._markers
        arms, cylinders, zb = arr.markers[0], arr.markers[1:5], arr.markers[5]
        for m in arr.markers[:6]:
            m.header.stamp = stamp
        for i, rw in enumerate(rotors_world):
            centre, tip = arms.points[2 * i], arms.points[2 * i + 1]
            centre.x, centre.y, centre.z = px, py, pz
            tip.x, tip.y, tip.z = rw
        qw, qx, qy, qz = (float(x) for x in st.q_wxyz)
        for i, (m, rw) in enumerate(zip(cylinders, rotors_world, strict=True)):
            pos, ori, col = m.pose.position, m.pose.orientation, m.color
            pos.x, pos.y, pos.z = rw
            ori.w, ori.x, ori.y, ori.z = qw, qx, qy, qz
            col.r, col.g, col.b, col.a = speed_rgba(omega[i] / self.vehicle.omega_max_rad_s)
        tip = p + 0.3 * R[:, 2]
        zb.points[0].x, zb.points[0].y, zb.points[0].z = px, py, pz
        zb.points[1].x, zb.points[1].y, zb.points[1].z = (float(v) for v in tip)
        fn = float(np.linalg.norm(f_world))
        if fn > 0:
            imp = self._marker(stamp, 6, Marker.ARROW)
            # Arrow ends at the application point, length 1 cm per N (capped), pointing along F.
            r_body = self.plant.active_impulse_point_body_m()
            at = p + R @ np.asarray(r_body)
            tail = at - np.asarray(f_world) / fn * min(0.01 * fn, 0.8)
            imp.points = [Point(x=tail[0], y=tail[1], z=tail[2]), Point(x=at[0], y=at[1], z=at[2])]
            imp.scale.x, imp.scale.y, imp.scale.z = 0.02, 0.04, 0.06
            imp.color = ColorRGBA(r=1.0, g=0.5, b=0.0, a=1.0)
        else:  # no impulse acts (most ticks): the one DELETE marker, restamped
            imp = self._marker_delete
            imp.header.stamp = stamp
        arr.markers[6] = imp
        return arr

    def _marker(self, stamp, mid: int, mtype: int) -> Marker:
        m = Marker()
        if stamp is not None:
            m.header.stamp = stamp
        m.header.frame_id = self.p.frame_world
        m.ns = "btc_airframe"
        m.id = mid
        m.type = mtype
        m.action = Marker.ADD
        m.pose.orientation.w = 1.0
        return m

    def _marker_template(self) -> MarkerArray:
        """The fields of the airframe markers that never change (positions, stamps and colours are per tick)."""
        arr = MarkerArray()
        arms = self._marker(None, 0, Marker.LINE_LIST)
        arms.scale.x = 0.02
        arms.color = ColorRGBA(r=0.2, g=0.2, b=0.2, a=1.0)
        arms.points = [Point() for _ in range(2 * len(self.vehicle.rotor_positions_body_m))]
        arr.markers.append(arms)
        for i in range(len(self.vehicle.rotor_positions_body_m)):
            m = self._marker(None, 1 + i, Marker.CYLINDER)
            m.scale.x = m.scale.y = self.vehicle.prop_diameter_m
            m.scale.z = 0.01
            arr.markers.append(m)
        zb = self._marker(None, 5, Marker.ARROW)
        zb.points = [Point(), Point()]
        zb.scale.x, zb.scale.y, zb.scale.z = 0.015, 0.03, 0.05
        zb.color = ColorRGBA(r=0.0, g=0.8, b=0.0, a=1.0)
        arr.markers.append(zb)
        arr.markers.append(Marker())  # the impulse arrow: set every tick
        self._marker_delete = self._marker(None, 6, Marker.ARROW)
        self._marker_delete.action = Marker.DELETE
        return arr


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


def speed_color(x: float) -> ColorRGBA:
    """Red for forward rotation, blue for reversed, white at rest; saturation by |normalized speed|."""
    r, g, b, a = speed_rgba(x)
    return ColorRGBA(r=r, g=g, b=b, a=a)


def speed_rgba(x: float) -> tuple[float, float, float, float]:
    """The (r, g, b, a) of :func:`speed_color` (min/max is np.clip of one float, NaN included)."""
    x = min(max(float(x), -1.0), 1.0)
    if x >= 0:
        return 1.0, 1.0 - x, 1.0 - x, 1.0
    return 1.0 + x, 1.0 + x, 1.0, 1.0


def main(args=None):
    sys.exit(run_node(SimNode, args))


if __name__ == "__main__":
    main()
