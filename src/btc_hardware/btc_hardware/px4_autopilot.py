"""What px4_bridge takes from PX4's answers (no rclpy, no px4_msgs): acks and statuses, judged before use.

An ack counts only if it is addressed to the bridge (PX4 answers the command's source system / component),
answers a command the bridge is waiting for, and its stamp passes btc_common's stamp policy; VehicleStatus
goes through a StampGate of its own, and only statuses stamped after the accepted arm ack can end an armed
session. A forged, misaddressed or mis-stamped answer must never arm the bridge nor blind its status guard.
:class:`ShutdownDisarm` schedules the disarm of a shutdown: one best-effort sample written by a process that
exits right after is lost when the autopilot's reader lags, so it is repeated until acknowledged.
"""

from __future__ import annotations

import math
from collections.abc import Container
from dataclasses import dataclass

from btc_common.stamp_policy import StampGate

from .px4_safety import ACK_TEMPORARILY_REJECTED, ack_result_text, px4_status_lost_control

ACK_IN_PROGRESS = 5  # VehicleCommandAck.VEHICLE_CMD_RESULT_IN_PROGRESS: not the final answer yet
NS_PER_US = 1000


@dataclass(frozen=True)
class AckVerdict:
    """``final``: the ack answers the awaited command (its result decides); else ``reason`` says why not
    ('' = a valid IN_PROGRESS: keep waiting)."""

    final: bool
    reason: str = ""
    stamp_ns: int = 0


@dataclass(frozen=True)
class StatusVerdict:
    """``usable``: the status may be acted on; ``fresh``: a new sample (it refreshes the link);
    ``lost``: while armed, why PX4 no longer takes the bridge's outputs; ``reason``: why it was refused."""

    usable: bool
    fresh: bool = False
    lost: str | None = None
    reason: str = ""


class AutopilotAnswers:
    """Judges VehicleCommandAck and VehicleStatus samples for the bridge whose ids are ``own_system`` /
    ``own_component`` (the VehicleCommand source ids). Stamps: ``synced`` = PX4's timestamp (us) is on the
    node clock; ``arrival`` = the node clock at arrival (PX4's clock is not trusted)."""

    def __init__(self, own_system: int, own_component: int, stamp_source: str = "synced"):
        self.own = (int(own_system), int(own_component))
        self.stamp_source = stamp_source
        self.ack_gate = StampGate("PX4 VehicleCommandAck")
        self.status_gate = StampGate("PX4 VehicleStatus")
        self.armed_since_ns: int | None = None  # stamp of the accepted arm ack (later statuses count)
        self.acks_refused = 0

    def stamp_ns(self, timestamp_us: float, arrival_ns: int) -> float:
        """The sample's stamp on the node clock (ns); a non-finite one is passed on for the gate to name."""
        if self.stamp_source == "arrival":
            return int(arrival_ns)
        if isinstance(timestamp_us, float) and not math.isfinite(timestamp_us):
            return timestamp_us
        return int(timestamp_us) * NS_PER_US

    def check_ack(self, command: int, result: int, target_system: int, target_component: int,
                  timestamp_us: float, arrival_ns: int, awaiting: Container[int],
                  steady_ns: int | None = None) -> AckVerdict:
        """Whether the ack answers ``command`` for this bridge now (``awaiting``: the commands sent and not
        yet answered). The stamp gate comes last: a refused ack never moves its reference."""
        what = f"VehicleCommandAck of command {command} ({ack_result_text(result)}) ignored"
        if (int(target_system), int(target_component)) != self.own:
            return self._refuse(f"{what}: addressed to system/component {target_system}/{target_component}, "
                                f"this bridge is {self.own[0]}/{self.own[1]}")
        if int(command) not in awaiting:
            return self._refuse(f"{what}: no command {command} of this bridge is waiting for an acknowledgement")
        stamp = self.stamp_ns(timestamp_us, arrival_ns)
        verdict = self.ack_gate.check(stamp, arrival_ns, steady_ns)
        if not verdict.accepted and not verdict.duplicate:  # the same stamp again: PX4 answered twice in a tick
            return self._refuse(f"{what}: {verdict.reason}")
        if int(result) == ACK_IN_PROGRESS:
            return AckVerdict(False, "", int(stamp))
        return AckVerdict(True, "", int(stamp))

    def check_status(self, timestamp_us: float, arrival_ns: int, arming_state: int, nav_state: int,
                     forwarding: bool, steady_ns: int | None = None) -> StatusVerdict:
        """A VehicleStatus: refused by the stamp policy, or usable (and ``lost`` while armed after the arm ack)."""
        stamp = self.stamp_ns(timestamp_us, arrival_ns)
        verdict = self.status_gate.check(stamp, arrival_ns, steady_ns)
        if not verdict.accepted and not verdict.duplicate:
            return StatusVerdict(False, reason=verdict.reason)
        lost = None
        if forwarding and self.armed_since_ns is not None and stamp > self.armed_since_ns:
            lost = px4_status_lost_control(arming_state, nav_state)
        return StatusVerdict(True, fresh=verdict.accepted, lost=lost)

    def armed_at(self, ack_stamp_ns: int | None) -> None:
        """The arm ack was accepted (None: not armed / disarmed)."""
        self.armed_since_ns = ack_stamp_ns

    def _refuse(self, reason: str) -> AckVerdict:
        self.acks_refused += 1
        return AckVerdict(False, reason)


class ShutdownDisarm:
    """When the shutdown disarm is (re)sent, steady seconds: at once, then every ``period_s`` until a final
    acknowledgement (TEMPORARILY_REJECTED is not final) or until ``timeout_s`` after the start."""

    def __init__(self, start_s: float, period_s: float, timeout_s: float):
        self.start_s, self.period_s, self.deadline_s = start_s, period_s, start_s + timeout_s
        self.sends = 0
        self.result: int | None = None
        self.acked_s: float | None = None
        self._next_s = start_s

    def due(self, now_s: float) -> bool:
        return not self.finished(now_s) and now_s >= self._next_s

    def sent(self, now_s: float) -> None:
        self.sends += 1
        self._next_s = now_s + self.period_s

    def acknowledged(self, result: int, now_s: float) -> None:
        if int(result) not in (ACK_TEMPORARILY_REJECTED, ACK_IN_PROGRESS) and self.result is None:
            self.result, self.acked_s = int(result), now_s

    def finished(self, now_s: float) -> bool:
        return self.result is not None or now_s >= self.deadline_s

    def summary(self) -> str:
        if self.result is None:
            return (f"no acknowledgement of the disarm after {self.sends} sends in "
                    f"{self.deadline_s - self.start_s:.1f} s")
        return (f"disarm {ack_result_text(self.result)} after {self.sends} send(s), "
                f"{1000 * (self.acked_s - self.start_s):.0f} ms")
