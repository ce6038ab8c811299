"""controller_node: the 100 Hz BTC backend on the ROS graph (thin shell around controller.BtcController).

One tick per odometry sample (rate-limited to the control rate), so the command answers the newest state; the risk
it uses is the newest, stamped t_k-1 (docs/design.md, "Tick contract"). Inputs pass the stamp policy (one
StampGate per topic); odometry staleness is confirmed after the messages already queued are taken
(node_executors.DeferredCall). Two watchdogs: the node clock's (``supervisor.odom_timeout_s``) and the steady
clock's (``node.steady_odom_timeout_s``: FAILSAFE published when /clock stops); the node clock jumping back resets
the core and the gates. ``node.sync_risk`` (lockstep) waits for the risk of t_k-1. Setpoints outside the
``node.setpoint_box_*`` geofence are rejected. Topics and service: src/btc_controller/README.md.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import sys
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from btc_common.node_common import (
    DeferredCall,
    control_qos,
    load_node_parameters,
    run_node,
    status_qos,
    vehicle_parameters,
)
from btc_common.odometry import odometry_frame_error, odometry_to_estimate, s_to_stamp, stamp_to_ns, stamp_to_s
from btc_common.params_io import dataclass_from_dict
from btc_common.rotations import euler_zyx_from_quat
from btc_common.stamp_policy import NS_PER_S, ClockWatch, StampGate
from btc_msgs.msg import ControllerState, MotorCommands, RiskEstimate
from btc_msgs.srv import CommandFlip

from .controller import BtcController, ControllerOutput, RiskSample, Setpoint, StateEstimate
from .params import PACKAGE, ControllerNodeParams, ControllerParams, controller_params_from_section
from .supervisor import Mode

_EPS_S = 1e-6


def risk_sample_from_msg(msg: RiskEstimate) -> tuple[RiskSample | None, str]:
    """RiskEstimate -> RiskSample, or (None, why not): ``probability`` must be in [0, 1], ``probability_flip``
    NaN (absent: a 1-output model) or in [0, 1] (inf or out of range: the message is invalid)."""
    p, p_flip = float(msg.probability), float(msg.probability_flip)
    if not (math.isfinite(p) and 0.0 <= p <= 1.0):
        return None, f"probability {p} not in [0, 1]"
    if not (math.isnan(p_flip) or 0.0 <= p_flip <= 1.0):
        return None, f"probability_flip {p_flip} neither NaN (absent) nor in [0, 1]"
    return RiskSample(stamp_to_s(msg.header.stamp), p, p_flip), ""


class ControllerNode(Node):
    def __init__(self, **node_options):
        """``node_options``: rclpy Node keyword arguments (cli_args, context...: btc_bringup's graph_container)."""
        super().__init__("controller_node", automatically_declare_parameters_from_overrides=True, **node_options)
        values = load_node_parameters(self, PACKAGE, "controller_node", with_vehicle=True,
                                      schema={"": ControllerParams, "node": ControllerNodeParams})
        self.np: ControllerNodeParams = dataclass_from_dict(ControllerNodeParams, values["node"], prefix="node.")
        self.cp = controller_params_from_section(values)
        self.vp = vehicle_parameters(values)
        self.ctrl = BtcController(self.cp, self.vp)
        self.dt = self.cp.dt_s

        self.setpoint: Setpoint | None = None
        tol = self.np.future_tolerance_s
        self.odom_gate = StampGate("odometry", tol, max_age_s=self.cp.supervisor.odom_timeout_s)
        self.risk_gate = StampGate("risk", tol)
        self.setpoint_gate = StampGate("setpoint", tol)
        self.clock_watch = ClockWatch()
        self.rejected = 0
        self.warned_no_flip_head = False
        self.steady_failsafe_ticks = 0
        self.steady_active = False  # the steady-clock watchdog is publishing FAILSAFE
        self.restart_state()
        self._msgs: tuple | None = None  # (MotorCommands, ControllerState), filled in place by publish()

        cq = control_qos(self.np.best_effort)
        self.pub_cmd = self.create_publisher(MotorCommands, "motor_cmd", cq)
        self.pub_state = self.create_publisher(ControllerState, "controller_state", status_qos())
        self.create_subscription(Odometry, "odom", self.on_odom, cq)
        self.create_subscription(RiskEstimate, "risk", self.on_risk, cq)
        self.create_subscription(PoseStamped, "setpoint", self.on_setpoint, status_qos())
        self.create_service(CommandFlip, "command_flip", self.on_command_flip)
        if self.get_parameter("use_sim_time").value:
            # Sim time: check on every /clock message. A ROS-time timer only wakes when rcl notices the
            # clock jump, which misses ticks when sim time runs faster than real time.
            # Every clock message is checked (a burst of them, e.g. from a replay, must not collapse into one).
            self.create_subscription(Clock, "/clock", lambda m: self.on_watchdog(stamp_to_ns(m.clock)), status_qos())
        else:
            self.create_timer(self.dt, self.on_watchdog)
        self.stale_guard = DeferredCall(self, self.on_stale_confirm)  # works with either executor
        steady = RclClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.dt, self.on_steady_watchdog, clock=steady)
        if self.np.sync_risk:
            self.create_timer(0.005, self.on_sync_timeout, clock=steady)
        self.get_logger().info(
            f"controller at {self.cp.rate_hz:.0f} Hz, flipping "
            f"{'enabled' if self.cp.supervisor.flip_enabled else 'disabled'}, "
            f"risk sync {'on' if self.np.sync_risk else 'off'}")
        # The start-up objects (casadi, rclpy: a 9 ms full collection) live as long as the node: keep them
        # out of the cyclic collector, so a gen-2 collection cannot stall a tick (later garbage still goes).
        gc.collect()
        gc.freeze()

    def restart_state(self) -> None:
        """What the shell remembers of one flight (start-up, and after the node clock jumped back)."""
        self.last_estimate: StateEstimate | None = None
        self.ever_odom = False
        self.last_tick_stamp_s = -math.inf
        self.last_tick_steady_s = -math.inf
        self.stale_pending_ns: int | None = None  # node time at which the odometry was seen stale, unconfirmed
        self.stale_confirmed = False
        self.first_odom_stamp_s: float | None = None
        self.risk: RiskSample | None = None
        self.pending: StateEstimate | None = None
        self.pending_since = 0.0
        self.sync_misses = 0
        self.last_mode: Mode | None = None

    # ------------------------------------------------------------------ clock
    def now_ns(self) -> int:
        """The node clock (sim time under use_sim_time), checked for a backward jump (sim restarted)."""
        now_ns = self.get_clock().now().nanoseconds
        self.observe_clock(now_ns)
        return now_ns

    def observe_clock(self, now_ns: int) -> None:
        before = self.clock_watch.now_ns
        if self.clock_watch.update(now_ns):
            self.get_logger().warn(f"node clock jumped back from {before / NS_PER_S:.3f} s to "
                                   f"{now_ns / NS_PER_S:.3f} s (sim restarted?): controller reset, inputs forgotten")
            self.ctrl.reset()
            for gate in (self.odom_gate, self.risk_gate, self.setpoint_gate):
                gate.reset()
            had_odom = self.ever_odom
            self.restart_state()
            self.ever_odom = had_odom  # the steady watchdog keeps FAILSAFE published until odometry is back

    # ------------------------------------------------------------------ inputs
    def reject(self, what: str, reason: str) -> None:
        """Log a rejected input (throttled; ``reason`` names the input when it starts with it)."""
        self.rejected += 1
        text = reason if reason.startswith(what) else f"{what} rejected: {reason}"
        self.get_logger().warn(f"{text} ({self.rejected} inputs rejected)", throttle_duration_sec=1.0)

    def on_odom(self, msg: Odometry) -> None:
        now_ns = self.now_ns()
        frame_error = odometry_frame_error(msg, self.np.frame_world, self.np.frame_body)
        if frame_error:
            self.reject("odometry", frame_error)
            return
        verdict = self.odom_gate.check(stamp_to_ns(msg.header.stamp), now_ns)
        if not verdict:
            if verdict.reason:  # '' = the same stamp again: a lockstep re-publication of the state answered
                self.reject("odometry", verdict.reason)
            return
        stamp_s = stamp_to_s(msg.header.stamp)
        self.ever_odom = True
        self.stale_pending_ns, self.stale_confirmed = None, False
        if self.steady_active:
            self.steady_active = False
            self.get_logger().info(f"odometry back at t = {stamp_s:.3f} s after {self.steady_failsafe_ticks} "
                                   "steady-clock FAILSAFE ticks")
        if self.first_odom_stamp_s is None:
            self.first_odom_stamp_s = stamp_s
        # Twist is in base_link (REP-105); the estimate carries world velocity. NaN passes through: the
        # core's odometry check turns it into FAILSAFE.
        est: StateEstimate = odometry_to_estimate(msg)
        if stamp_s - self.last_tick_stamp_s < self.dt - _EPS_S:
            self.last_estimate = est  # faster than the control rate: keep the newest, tick on schedule
            return
        if self.pending is not None:
            self.answer_pending_without_risk("newer odometry arrived")
        if self.waiting_for_risk(stamp_s):
            self.pending, self.pending_since = est, time.monotonic()
            return
        self.tick(est)

    def waiting_for_risk(self, stamp_s: float) -> bool:
        if not self.np.sync_risk or self.sync_misses >= self.np.risk_sync_max_misses:
            return False
        if stamp_s - self.first_odom_stamp_s < self.np.risk_expected_after_s - _EPS_S:
            return False  # the risk node is still filling its window
        return self.risk is None or self.risk.stamp_s < stamp_s - self.dt - _EPS_S

    def on_risk(self, msg: RiskEstimate) -> None:
        now_ns = self.now_ns()
        sample, why = risk_sample_from_msg(msg)
        if sample is None:
            self.reject("risk", why)
            return
        verdict = self.risk_gate.check(stamp_to_ns(msg.header.stamp), now_ns)
        if not verdict:
            if verdict.reason:
                self.reject("risk", verdict.reason)
            return
        self.risk = sample
        if (self.cp.supervisor.decision == "advantage" and math.isnan(sample.probability_flip)
                and not self.warned_no_flip_head):
            self.warned_no_flip_head = True
            self.get_logger().warn(f"supervisor.decision = advantage, but the risk ({msg.model_name}) has no "
                                   "P(LOC | flip now): flipping on the paper rule (btc_controller/flip_decision.py)")
        if self.sync_misses >= self.np.risk_sync_max_misses:
            self.get_logger().info("risk stream back: synchronising again")
        self.sync_misses = 0
        if self.pending is not None and not self.waiting_for_risk(self.pending.stamp_s):
            est, self.pending = self.pending, None
            self.tick(est)

    def on_sync_timeout(self) -> None:
        if self.pending is not None and time.monotonic() - self.pending_since > self.np.risk_sync_timeout_s:
            self.answer_pending_without_risk(f"no risk after {self.np.risk_sync_timeout_s:.2f} s")

    def answer_pending_without_risk(self, why: str) -> None:
        """A tick waiting for its risk is answered with the risk we have (counted as a sync miss)."""
        self.sync_misses += 1
        self.get_logger().warn(
            f"risk for t = {self.pending.stamp_s - self.dt:.3f} s missing ({why})"
            + ("; not waiting for risk until it is back" if self.sync_misses >= self.np.risk_sync_max_misses
               else ""))
        est, self.pending = self.pending, None
        self.tick(est)

    def on_setpoint(self, msg: PoseStamped) -> None:
        now_ns = self.now_ns()
        if msg.header.frame_id != self.np.frame_world:
            self.reject("setpoint", f"frame '{msg.header.frame_id}' is not '{self.np.frame_world}'")
            return
        p = np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
        o = msg.pose.orientation
        q = np.array([o.w, o.x, o.y, o.z])
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-3):
            self.reject("setpoint", "non-finite position or non-unit orientation")
            return
        lo, hi = np.array(self.np.setpoint_box_min_m), np.array(self.np.setpoint_box_max_m)
        if np.any(p < lo) or np.any(p > hi):
            self.reject("setpoint", f"position {np.array2string(p, precision=3)} m outside the geofence "
                                    f"{lo.tolist()} .. {hi.tolist()} m")
            return
        stamp_ns = stamp_to_ns(msg.header.stamp)
        if stamp_ns != 0:  # zero = unstamped (ros2 topic pub): no order to keep
            verdict = self.setpoint_gate.check(stamp_ns, now_ns)
            if not (verdict or verdict.duplicate):  # a new setpoint with the same stamp is still a setpoint
                self.reject("setpoint", verdict.reason)
                return
        self.setpoint = Setpoint(tuple(p), euler_zyx_from_quat(q / np.linalg.norm(q))[2])
        self.get_logger().info(f"setpoint {p.round(3).tolist()} m, yaw {self.setpoint.yaw_rad:.3f} rad")

    def on_command_flip(self, request, response):
        response.accepted, response.message = self.ctrl.command_flip(int(request.target_eta))
        self.get_logger().info(f"flip to eta {request.target_eta}: {response.message}")
        return response

    def on_watchdog(self, now_ns: int | None = None) -> None:
        """Node-clock watchdog: every /clock message (sim time) or a control-rate timer (system time)."""
        clock_ns = self.now_ns()  # jumps are judged on the node clock only (one source of truth)
        now_ns = clock_ns if now_ns is None else now_ns
        if self.last_estimate is None:
            return
        now_s = now_ns / NS_PER_S
        if self.last_estimate.stamp_s > self.last_tick_stamp_s + _EPS_S and self.pending is None:
            if now_s - self.last_tick_stamp_s >= self.dt - _EPS_S:
                self.tick(self.last_estimate)  # a faster odometry stream: tick on the newest sample
            return
        # Stale: no odometry arrived for longer than the timeout (node clock, from the arrival of the last
        # accepted sample): the core answers with FAILSAFE (its own test, from the stamp, agrees: it is older).
        if self.odom_gate.age_s(now_ns) > self.cp.supervisor.odom_timeout_s + _EPS_S:
            if self.stale_confirmed:
                self.tick(self.last_estimate, now_s=now_s)
            elif self.stale_pending_ns is None:
                self.stale_pending_ns = now_ns
                self.stale_guard.trigger()  # -> on_stale_confirm, after the waiting subscriptions

    def on_stale_confirm(self) -> None:
        """Stale odometry confirmed: no odometry was taken since it was seen stale (see the module docstring)."""
        if self.stale_pending_ns is None or self.last_estimate is None:
            return  # odometry arrived meanwhile (or the flight restarted)
        now_ns, self.stale_pending_ns = self.stale_pending_ns, None
        self.stale_confirmed = True
        self.tick(self.last_estimate, now_s=now_ns / NS_PER_S)

    def on_steady_watchdog(self) -> None:
        """Steady-clock watchdog: FAILSAFE at the control rate when odometry and every tick have stopped."""
        if not self.ever_odom or self.pending is not None:
            return  # nothing to fly yet, or a tick is ours to answer (risk sync has its own time-out)
        silence = self.odom_gate.silence_s()
        if silence <= self.np.steady_odom_timeout_s or time.monotonic() - self.last_tick_steady_s < 1.5 * self.dt:
            return  # odometry arrives, or the node-clock watchdog is publishing FAILSAFE itself
        now_s = self.now_ns() / NS_PER_S
        # The core judges staleness from the stamp; the node clock has stopped with /clock, so the estimate
        # handed to it carries its steady-clock age: the FAILSAFE cause reads "odometry stale: 512 ms".
        est = None if self.last_estimate is None else dataclasses.replace(self.last_estimate,
                                                                          stamp_s=now_s - silence)
        if not self.steady_active:
            self.steady_active = True
            self.get_logger().error(f"no odometry for {silence:.2f} s of steady time and no tick published "
                                    f"(node clock at {now_s:.3f} s): FAILSAFE from the steady-clock watchdog")
        self.steady_failsafe_ticks += 1
        self.tick(est, now_s=now_s, keep=False)

    # ------------------------------------------------------------------ tick
    def tick(self, est: StateEstimate | None, now_s: float | None = None, keep: bool = True) -> None:
        now_s = est.stamp_s if now_s is None else now_s
        if keep:
            self.last_estimate = est
        self.last_tick_stamp_s = now_s
        self.last_tick_steady_s = time.monotonic()
        out = self.ctrl.step(now_s, est, self.risk, self.setpoint)
        self.publish(now_s, out)
        if out.mode != self.last_mode:
            text = f"mode {Mode(out.mode).name} at t = {now_s:.3f} s: {out.mode_cause}"
            if out.mode in (Mode.FAILSAFE, Mode.DEGRADED):  # rclpy: one severity per call site
                self.get_logger().warn(text)
            else:
                self.get_logger().info(text)
            self.last_mode = out.mode

    def destroy_node(self) -> None:
        for gate in (self.odom_gate, self.risk_gate, self.setpoint_gate):
            self.get_logger().info(f"stamp policy: {gate.summary()}")
        super().destroy_node()

    def publish(self, now_s: float, out: ControllerOutput) -> None:
        """Motor command and controller state of a tick. Both messages are built once and filled in place (a
        ControllerState costs more to construct than to fill; publishing converts it at once): every field
        is set on every tick."""
        stamp = s_to_stamp(now_s)
        if self._msgs is None:
            self._msgs = (MotorCommands(), ControllerState())
        cmd, st = self._msgs
        cmd.header.stamp = stamp
        cmd.header.frame_id = self.np.frame_body
        cmd.rotor_speed_rad_s = [float(x) for x in out.rotor_speed_rad_s]
        cmd.thrust_n = [float(x) for x in out.thrust_n]
        cmd.normalized = [float(x) for x in out.normalized]
        cmd.mode = int(out.mode)
        self.pub_cmd.publish(cmd)

        st.header.stamp = stamp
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
        self.pub_state.publish(st)


def main(args=None):
    sys.exit(run_node(ControllerNode, args))


if __name__ == "__main__":
    main()
