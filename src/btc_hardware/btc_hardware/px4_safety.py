"""The px4_bridge's safety and command logic (no rclpy, no px4_msgs): BridgeSafety plus what PX4 adds.

:class:`Px4BridgeSafety` is the MAVLink bridge's state machine (the same command checks, 100 ms stale-command
failsafe, latch and arming refusals) on the node clock, plus: arming needs fresh PX4 odometry; :meth:`trip` for
failsafes the node detects (PX4 disarmed or left offboard, a failed handshake); :meth:`check_clock`, a steady-
clock watchdog for a node clock that stops (a dead /clock). The handshake's VehicleCommands (MAVLink semantics,
PX4 v1.16): DO_SET_MODE(custom, OFFBOARD), then COMPONENT_ARM_DISARM, each acknowledged ACCEPTED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from btc_common.stamp_policy import ClockWatch

from .bridge_safety import BridgeSafety, SafetyConfig

# MAVLink / PX4 numbers (px4_msgs VehicleCommand, VehicleCommandAck, VehicleStatus constants of v1.16.0).
VEHICLE_CMD_DO_SET_MODE = 176
VEHICLE_CMD_COMPONENT_ARM_DISARM = 400
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
PX4_CUSTOM_MAIN_MODE_OFFBOARD = 6
ACK_RESULTS = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
               5: "IN_PROGRESS", 6: "CANCELLED"}
ACK_ACCEPTED, ACK_TEMPORARILY_REJECTED = 0, 1
ARMING_STATE_ARMED = 2
NAVIGATION_STATE_OFFBOARD = 14


@dataclass(frozen=True)
class VehicleCommandSpec:
    """What goes into one px4_msgs/VehicleCommand (the node fills stamps and ids)."""

    what: str
    command: int
    param1: float = 0.0
    param2: float = 0.0


def offboard_mode_command() -> VehicleCommandSpec:
    """Switch to offboard: DO_SET_MODE, param1 = custom mode enabled, param2 = PX4 main mode OFFBOARD (6)."""
    return VehicleCommandSpec("switch to offboard", VEHICLE_CMD_DO_SET_MODE, float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                              float(PX4_CUSTOM_MAIN_MODE_OFFBOARD))


def arm_command(arm: bool) -> VehicleCommandSpec:
    """COMPONENT_ARM_DISARM, param1 = 1 arm / 0 disarm."""
    return VehicleCommandSpec("arm" if arm else "disarm", VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)


def arming_sequence() -> tuple[VehicleCommandSpec, ...]:
    """Offboard first (PX4 arms in offboard only with the setpoint stream already flowing), then arm."""
    return (offboard_mode_command(), arm_command(True))


def ack_result_text(result: int | None) -> str:
    return "no acknowledgement (timed out)" if result is None else ACK_RESULTS.get(int(result), f"result {result}")


def px4_status_lost_control(arming_state: int, nav_state: int) -> str | None:
    """While the bridge forwards: why PX4's status says it no longer takes our outputs (None: it does)."""
    if arming_state != ARMING_STATE_ARMED:
        return "PX4 reports disarmed"
    if nav_state != NAVIGATION_STATE_OFFBOARD:
        return f"PX4 left offboard (nav_state {nav_state})"
    return None


class Px4BridgeSafety(BridgeSafety):
    """BridgeSafety (time = node clock, s) with the odometry condition, an external trip and the clock watchdog."""

    def __init__(self, config: SafetyConfig, odometry_timeout_s: float, clock_stall_timeout_s: float):
        super().__init__(config)
        self.odometry_timeout_s = odometry_timeout_s
        self.clock_stall_timeout_s = clock_stall_timeout_s
        self.clock = ClockWatch()

    def request_arm(self, now_s: float, odometry_age_s: float = math.inf) -> tuple[bool, str]:
        """Refused without odometry no older than odometry_timeout_s; then BridgeSafety's checks (link, commands)."""
        if not self.forwarding and not odometry_age_s <= self.odometry_timeout_s:
            what = "no VehicleOdometry received" if math.isinf(odometry_age_s) else \
                f"the last VehicleOdometry is {1000 * odometry_age_s:.0f} ms old"
            return False, f"arming refused: no fresh odometry from PX4 ({what})"
        was_forwarding = self.forwarding
        ok, message = super().request_arm(now_s)
        if ok and not was_forwarding:
            self.clock.reset()  # a lockstep clock stands still before arming: the stall counts from here
        return ok, message

    def trip(self, reason: str) -> str | None:
        """Failsafe now (NaN at once; latched disarm with failsafe_latch). None when not forwarding."""
        if not self.forwarding:
            return None
        return self._trip(f"failsafe: {reason}")

    def check_clock(self, node_ns: int, steady_ns: int) -> str | None:
        """Steady-clock watchdog of the node clock: stopped for clock_stall_timeout_s, or jumped back, while armed."""
        jumped = self.clock.update(node_ns, steady_ns)
        if jumped:
            return self.trip("the node clock jumped back")
        stalled = self.clock.stalled_s(steady_ns)
        if stalled > self.clock_stall_timeout_s:
            return self.trip(f"the node clock has not advanced for {stalled:.2f} s (steady)")
        return None
