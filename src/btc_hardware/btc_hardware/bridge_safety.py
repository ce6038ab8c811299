"""The bridge's arming / link / stale-command failsafe state machine (no rclpy, no pymavlink; time passed in)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from btc_common.stamp_policy import StampGate

from .mavlink_commands import command_rejection_reason


@dataclass(frozen=True)
class SafetyConfig:
    command_timeout_s: float  # armed and no valid command for longer than this -> failsafe
    link_timeout_s: float  # no vehicle heartbeat for longer than this -> link down
    failsafe_latch: bool  # true: a failsafe disarms (re-arm through the service); false: resumes on commands
    disarmed_output_period_s: float  # how often the disarmed value is repeated while not forwarding


@dataclass(frozen=True)
class CommandResult:
    accepted: bool
    forward: bool  # send this command to the vehicle now
    reason: str | None = None  # rejection reason
    transition: str | None = None  # state change caused by this command (failsafe cleared)


class BridgeSafety:
    """Arming, link and stale-command failsafe decisions of the bridge; pure (time ``now_s`` passed in).

    States: disarmed (sends the disarmed value), armed (forwards every valid command), failsafe
    (armed, then no valid command for > command_timeout_s or the vehicle heartbeat was lost: sends
    the disarmed value). With ``failsafe_latch`` the failsafe also disarms, so only the arm service
    brings outputs back; without it, outputs resume with the next valid command.
    """

    def __init__(self, config: SafetyConfig):
        self.config = config
        self.armed = False
        self.failsafe = False
        self.reason = "started disarmed"
        self.commands_rejected = 0
        self.last_command: np.ndarray | None = None  # last valid command
        self._last_heartbeat_s: float | None = None
        self._last_valid_command_s: float | None = None
        self._last_command_valid = False
        self._any_command = False
        # btc_common's stamp policy: stamps ahead of the node clock, out of order or repeated are refused.
        self.stamps = StampGate("motor command")
        self._last_output_s = -math.inf
        self._link_was_up = False

    # --- link -----------------------------------------------------------------------------------
    def heartbeat_age_s(self, now_s: float) -> float:
        return math.inf if self._last_heartbeat_s is None else now_s - self._last_heartbeat_s

    def link_up(self, now_s: float) -> bool:
        return self.heartbeat_age_s(now_s) <= self.config.link_timeout_s

    def on_vehicle_heartbeat(self, now_s: float) -> str | None:
        self._last_heartbeat_s = now_s
        if not self._link_was_up:
            self._link_was_up = True
            return self._set_reason("vehicle heartbeat received: link up")
        return None

    # --- commands -------------------------------------------------------------------------------
    @property
    def forwarding(self) -> bool:
        return self.armed and not self.failsafe

    def command_age_s(self, now_s: float) -> float:
        return math.inf if self._last_valid_command_s is None else now_s - self._last_valid_command_s

    def on_command(self, now_s: float, stamp_ns: int, normalized: Sequence[float], clock_ns: int) -> CommandResult:
        """Validate one command; valid ones refresh the failsafe timer and are forwarded while armed.

        ``now_s``: monotonic time (the failsafe's clock); ``stamp_ns``: the command's header stamp;
        ``clock_ns``: the node clock at arrival (the stamp policy's reference). The values are checked first,
        then the stamp (btc_common.stamp_policy): more than its tolerance ahead of the node clock, older than
        the last accepted command, or a repetition of its stamp -> rejected. Only an accepted command moves the
        stamp reference, so one future-stamped command cannot lock out the valid ones after it. A repeated stamp
        (the same command again) is ignored without counting (``reason`` empty).
        """
        self._any_command = True
        reason = command_rejection_reason(normalized)
        if reason is None:
            verdict = self.stamps.check(stamp_ns, clock_ns, steady_ns=int(now_s * 1e9))
            if verdict.duplicate:
                return CommandResult(accepted=False, forward=False, reason="")
            if not verdict.accepted:
                reason = verdict.reason
        if reason is not None:
            self._last_command_valid = False
            self.commands_rejected += 1
            return CommandResult(accepted=False, forward=False, reason=reason)
        self._last_command_valid = True
        self._last_valid_command_s = now_s
        self.last_command = np.asarray(normalized, dtype=float).copy()
        transition = None
        if self.armed and self.failsafe and not self.config.failsafe_latch:
            self.failsafe = False
            transition = self._set_reason("valid commands resumed: failsafe cleared")
        return CommandResult(accepted=True, forward=self.forwarding, transition=transition)

    # --- services -------------------------------------------------------------------------------
    def request_arm(self, now_s: float) -> tuple[bool, str]:
        if self.forwarding:
            return True, "already armed"
        if not self.link_up(now_s):
            age = self.heartbeat_age_s(now_s)
            what = "no vehicle heartbeat yet" if math.isinf(age) else f"last vehicle heartbeat {age:.2f} s ago"
            return False, f"arming refused: no live vehicle heartbeat ({what})"
        if not self._any_command:
            return False, "arming refused: no motor command received yet"
        if not self._last_command_valid:
            return False, "arming refused: the last motor command was invalid"
        age = self.command_age_s(now_s)
        if age > self.config.command_timeout_s:
            return False, f"arming refused: the last valid motor command is stale ({age:.3f} s old)"
        self.armed = True
        self.failsafe = False
        return True, self._set_reason("armed by service")

    def request_disarm(self, now_s: float) -> tuple[bool, str]:
        was = self.armed or self.failsafe
        self.armed = False
        self.failsafe = False
        return True, self._set_reason("disarmed by service" if was else "disarm requested (was not armed)")

    # --- periodic -------------------------------------------------------------------------------
    def tick(self, now_s: float) -> str | None:
        """Time-driven transitions: link lost, stale-command failsafe. Returns the new reason or None."""
        transition = None
        up = self.link_up(now_s)
        if self._link_was_up and not up:
            self._link_was_up = False
            transition = self._set_reason(f"vehicle heartbeat lost ({self.heartbeat_age_s(now_s):.2f} s): link down")
        if self.forwarding:
            if not up:
                transition = self._trip("failsafe: vehicle heartbeat lost")
            elif self.command_age_s(now_s) > self.config.command_timeout_s:
                ms = 1000.0 * self.command_age_s(now_s)
                transition = self._trip(f"failsafe: no valid motor command for {ms:.1f} ms")
        return transition

    def disarmed_output_due(self, now_s: float) -> bool:
        """While not forwarding, the disarmed value is repeated every disarmed_output_period_s."""
        return not self.forwarding and now_s - self._last_output_s >= self.config.disarmed_output_period_s

    def note_output_sent(self, now_s: float) -> None:
        self._last_output_s = now_s

    def _trip(self, reason: str) -> str:
        self.failsafe = True
        if self.config.failsafe_latch:
            self.armed = False
            reason += " (latched: disarmed, re-arm through the service)"
        self._last_output_s = -math.inf  # send the disarmed value at once
        return self._set_reason(reason)

    def _set_reason(self, reason: str) -> str:
        self.reason = reason
        return reason
