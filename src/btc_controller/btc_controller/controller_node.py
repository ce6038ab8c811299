"""controller_node: the 100 Hz BTC backend on the ROS graph (thin shell around controller.BtcController).

It converts messages and hands them, with the node clock and the steady clock, to tick_scheduler.TickScheduler,
which decides when to tick and on what (one tick per odometry sample, rate-limited to the control rate; the
stamp policy; ``node.sync_risk``; the node-clock and steady-clock FAILSAFE watchdogs; the setpoint geofence:
docs/design.md, "Tick contract" and "Stamp policy"); the node runs the ticks and publishes their output. Stale
odometry is confirmed after the queued messages are taken (node_executors.DeferredCall). Control topics are
reliable keep-last 1 (a lost command would stall a lockstep sim). Topics and service: src/btc_controller/README.md.
"""

from __future__ import annotations

import gc
import math
import sys
import time

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node

from btc_common.node_common import control_qos, load_node_parameters, run_node, status_qos
from btc_common.node_executors import DeferredCall
from btc_common.node_logging import FastLogging
from btc_common.odometry import odometry_frame_error, odometry_to_estimate, stamp_to_ns, stamp_to_s
from btc_common.params_io import dataclass_from_dict
from btc_common.vehicle import vehicle_from_section
from btc_common.wire import CONTROLLER_STATE, MOTOR_COMMANDS, ODOMETRY, RISK_ESTIMATE, Decoder, encode, new_message
from btc_msgs.msg import ControllerState, MotorCommands, RiskEstimate
from btc_msgs.srv import CommandFlip

from .controller import BtcController, ControllerOutput, RiskSample
from .params import PACKAGE, ControllerNodeParams, ControllerParams, controller_params_from_section
from .tick_scheduler import ERROR, INFO, REJECT, WARN, Decision, SchedulerConfig, TickScheduler, risk_sample


def risk_sample_from_msg(msg) -> tuple[RiskSample | None, str]:
    """RiskEstimate -> RiskSample, or (None, why not): see tick_scheduler.risk_sample."""
    return risk_sample(stamp_to_s(msg.header.stamp), msg.probability, msg.probability_flip)


class ControllerNode(FastLogging, Node):
    def __init__(self, **node_options):
        """``node_options``: rclpy Node keyword arguments (cli_args, context...: btc_bringup's graph_container)."""
        super().__init__("controller_node", automatically_declare_parameters_from_overrides=True, **node_options)
        values = load_node_parameters(self, PACKAGE, "controller_node", with_vehicle=True,
                                      schema={"": ControllerParams, "node": ControllerNodeParams})
        self.np: ControllerNodeParams = dataclass_from_dict(ControllerNodeParams, values["node"], prefix="node.")
        self.cp = controller_params_from_section(values)
        self.ctrl = BtcController(self.cp, vehicle_from_section(values))
        self.sched = TickScheduler(SchedulerConfig.from_params(self.np, self.cp))
        # The per-tick messages (rosbags objects, btc_common.wire) are built once and filled in place by publish().
        self._cmd, self._state = new_message(MOTOR_COMMANDS), new_message(CONTROLLER_STATE)
        # raw subscriptions' bytes -> messages; bytes that are not one are dropped, counted, logged (per topic)
        self.odom_wire = Decoder(ODOMETRY, lambda text: self.get_logger().warn(text, throttle_duration_sec=1.0))
        self.risk_wire = Decoder(RISK_ESTIMATE, lambda text: self.get_logger().warn(text, throttle_duration_sec=1.0))

        # The per-tick topics travel as CDR bytes (raw subscriptions, bytes published): btc_common.wire.
        # The writers stay reliable (a recorder or a test that asks for reliable gets every sample); the inputs
        # are best effort when node.best_effort_input says so (a reliable writer then serves this reader
        # without acknowledgements).
        self.pub_cmd = self.create_publisher(MotorCommands, "motor_cmd", control_qos())
        self.pub_state = self.create_publisher(ControllerState, "controller_state", status_qos())
        in_qos = control_qos(best_effort=self.np.best_effort_input)
        self.create_subscription(Odometry, "odom", self.odom_wire.into(self.on_odom), in_qos, raw=True)
        self.create_subscription(RiskEstimate, "risk", self.risk_wire.into(self.on_risk), in_qos, raw=True)
        self.create_subscription(PoseStamped, "setpoint", self.on_setpoint, status_qos())
        self.create_service(CommandFlip, "command_flip", self.on_command_flip)
        if self.get_parameter("use_sim_time").value:
            # Sim time: check on every change of the node clock, i.e. on every /clock message that moves it
            # (a burst of them, e.g. from a replay, must not collapse into one; a ROS-time timer only wakes when
            # rcl notices the clock jump, which misses ticks when sim time runs faster than real time). The
            # clock's own /clock subscription (rclpy's TimeSource) calls it: /clock is read once, not twice.
            one_ns = Duration(nanoseconds=1)
            self._jump = self.get_clock().create_jump_callback(
                JumpThreshold(min_forward=one_ns, min_backward=Duration(nanoseconds=-1), on_clock_change=False),
                post_callback=lambda jump: self.on_watchdog(self.now_ns()))
        else:
            self.create_timer(self.cp.dt_s, self.on_watchdog)
        self.stale_guard = DeferredCall(self, self.on_stale_confirm)  # works with either executor
        # The steady timers wake only when they have work: the steady watchdog is restarted by every tick (it
        # fires after a control period without one), the risk-sync time-out runs only while a tick waits.
        steady = RclClock(clock_type=ClockType.STEADY_TIME)
        self.steady_timer = self.create_timer(self.cp.dt_s, self.on_steady_watchdog, clock=steady)
        self.sync_timer = None
        if self.np.sync_risk:
            self.sync_timer = self.create_timer(0.005, self.on_sync_timeout, clock=steady)
            self.sync_timer.cancel()
        self.get_logger().info(
            f"controller at {self.cp.rate_hz:.0f} Hz, flipping "
            f"{'enabled' if self.cp.supervisor.flip_enabled else 'disabled'}, "
            f"risk sync {'on' if self.np.sync_risk else 'off'}")
        # The start-up objects (casadi, rclpy: a 9 ms full collection) live as long as the node: keep them
        # out of the cyclic collector, so a gen-2 collection cannot stall a tick (later garbage still goes).
        gc.collect()
        gc.freeze()

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # ------------------------------------------------------------------ events -> scheduler
    def on_odom(self, msg) -> None:
        """nav_msgs/Odometry (a rosbags object from the raw subscription, or an rclpy message: the same fields)."""
        # Twist is in base_link (REP-105); the estimate carries world velocity. NaN passes through: the
        # core's odometry check turns it into FAILSAFE.
        self.run(self.sched.on_odom(self.now_ns(), time.monotonic_ns(), stamp_to_ns(msg.header.stamp),
                                    odometry_to_estimate(msg),
                                    odometry_frame_error(msg, self.np.frame_world, self.np.frame_body)))

    def on_risk(self, msg) -> None:
        sample, why = risk_sample_from_msg(msg)
        self.run(self.sched.on_risk(self.now_ns(), time.monotonic_ns(), stamp_to_ns(msg.header.stamp), sample, why,
                                    msg.model_name))

    def on_setpoint(self, msg: PoseStamped) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        self.run(self.sched.on_setpoint(self.now_ns(), time.monotonic_ns(), stamp_to_ns(msg.header.stamp),
                                        msg.header.frame_id, (p.x, p.y, p.z), (o.w, o.x, o.y, o.z)))

    def on_command_flip(self, request, response):
        response.accepted, response.message = self.ctrl.command_flip(int(request.target_eta))
        self.get_logger().info(f"flip to eta {request.target_eta}: {response.message}")
        return response

    def on_watchdog(self, clock_ns: int | None = None) -> None:
        """Node-clock watchdog: every /clock message (its time) or a control-rate timer (system time)."""
        self.run(self.sched.on_watchdog(self.now_ns(), time.monotonic_ns(), clock_ns))

    def on_stale_confirm(self) -> None:
        self.run(self.sched.on_stale_confirm(time.monotonic_ns()))

    def on_steady_watchdog(self) -> None:
        self.run(self.sched.on_steady_watchdog(self.now_ns(), time.monotonic_ns()))

    def on_sync_timeout(self) -> None:
        self.run(self.sched.on_sync_timeout(time.monotonic_ns()))

    # ------------------------------------------------------------------ decisions -> controller, topics, log
    def log(self, note: tuple[str, str] | None) -> None:
        if note is None:
            return
        level, text = note
        logger = self.get_logger()
        if level == REJECT:  # rclpy: one severity and one throttle per call site
            logger.warn(text, throttle_duration_sec=1.0)
        elif level == WARN:
            logger.warn(text)
        elif level == ERROR:
            logger.error(text)
        elif level == INFO:
            logger.info(text)

    def run(self, d: Decision) -> None:
        if d.reset:
            self.ctrl.reset()
        for note in d.notes:
            self.log(note)
        for tick in d.ticks:
            out = self.ctrl.step(tick.now_s, tick.estimate, tick.risk, tick.setpoint)
            self.publish(tick.stamp_ns, out)
            self.log(self.sched.mode_seen(tick.now_s, out.mode, out.mode_cause))
        if d.ticks:
            self.steady_timer.reset()  # the steady watchdog: a control period from this tick
        if d.confirm_stale:
            self.stale_guard.trigger()  # -> on_stale_confirm, after the waiting subscriptions
        if self.sync_timer is not None and (self.sched.pending is None) != self.sync_timer.is_canceled():
            if self.sched.pending is None:
                self.sync_timer.cancel()
            else:
                self.sync_timer.reset()

    def destroy_node(self) -> None:
        for line in self.sched.summaries():
            self.get_logger().info(line)
        super().destroy_node()

    def publish(self, stamp_ns: int, out: ControllerOutput) -> None:
        """Motor command and controller state of a tick, stamped ``stamp_ns`` (Tick.stamp_ns: the answered
        odometry's stamp exactly), encoded to CDR (btc_common.wire). Both messages are built once and filled in
        place: every field is set on every tick."""
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        cmd, st = self._cmd, self._state
        cmd.header.stamp.sec, cmd.header.stamp.nanosec = sec, nanosec
        cmd.header.frame_id = self.np.frame_body
        cmd.rotor_speed_rad_s[:] = out.rotor_speed_rad_s
        cmd.thrust_n[:] = out.thrust_n
        cmd.normalized[:] = out.normalized
        cmd.mode = int(out.mode)
        cmd_bytes = encode(cmd, MOTOR_COMMANDS)
        if not self.np.sync_risk:
            self.pub_cmd.publish(cmd_bytes)  # real time: the motors first

        st.header.stamp.sec, st.header.stamp.nanosec = sec, nanosec
        st.header.frame_id = self.np.frame_world
        st.mode = int(out.mode)
        st.mode_cause = out.mode_cause
        st.eta = int(out.eta)
        st.chart = int(out.chart)
        st.disturbance_x, st.disturbance_y, st.disturbance_z = (float(x) for x in out.disturbance)
        st.risk = float(out.risk_used) if math.isfinite(out.risk_used) else float("nan")
        st.risk_from_rule = bool(out.risk_from_rule)
        st.position_ref_m.x, st.position_ref_m.y, st.position_ref_m.z = (float(x) for x in out.position_ref_m)
        st.velocity_ref_m_s.x, st.velocity_ref_m_s.y, st.velocity_ref_m_s.z = (float(x) for x in out.velocity_ref_m_s)
        st.z_body_desired.x, st.z_body_desired.y, st.z_body_desired.z = (float(x) for x in out.z_body_desired)
        a = st.attitude_ref
        a.w, a.x, a.y, a.z = (float(x) for x in out.attitude_ref_wxyz)
        r = st.body_rate_ref_rad_s
        r.x, r.y, r.z = (float(x) for x in out.body_rate_ref_rad_s)
        st.accel_cmd_m_s2.x, st.accel_cmd_m_s2.y, st.accel_cmd_m_s2.z = (float(x) for x in out.accel_cmd_m_s2)
        st.collective_thrust_n = float(out.collective_thrust_n)
        st.mpc_solve_time_s = float(out.mpc_solve_time_s)
        st.step_time_s = float(out.step_time_s)
        st.mpc_ok = bool(out.mpc_ok)
        self.pub_state.publish(encode(st, CONTROLLER_STATE))
        if self.np.sync_risk:  # lockstep: the next tick waits for this state's risk, so the state went out first
            self.pub_cmd.publish(cmd_bytes)


def main(args=None):
    sys.exit(run_node(ControllerNode, args))


if __name__ == "__main__":
    main()
