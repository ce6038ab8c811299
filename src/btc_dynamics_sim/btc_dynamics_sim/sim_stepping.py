"""What sim_node decides between plant steps, as a plain class (no rclpy): fed with plant and wall times.

:class:`SimStepping` holds the command the plant flies (the last valid one; zero after ``command_timeout_s``
of sim time without one), judges each motor command (sim_inputs' checks, then the stamp policy against the
plant's clock) and, in lockstep, says when the first state may go out, when a command answers the state
(advance the plant) and when an unanswered state is re-published (docs/design.md, "Tick contract"). Also:
when sim_status is due, and an impulse request made an Impulse. Tested with numbers, without DDS.
"""

from __future__ import annotations

import math

import numpy as np

from btc_common.stamp_policy import StampGate

from .plant_state import Impulse
from .sim_inputs import validate_impulse, validate_rotor_command

STAMP_EPS_S = 1e-6  # a command answers the state whose time its stamp equals within this
STATUS_PERIOD_S = 1.0  # sim seconds between sim_status messages while the outcome's events do not change


class SimStepping:
    """Command hold, command checks and the lockstep hand-shake of sim_node (see the module docstring)."""

    def __init__(self, command: np.ndarray, omega_max_rad_s: float, command_timeout_s: float, lockstep: bool,
                 lockstep_start_delay_s: float = 0.0):
        self.command = np.array(command, dtype=float)  # the last valid command
        self.omega_max_rad_s = omega_max_rad_s
        self.command_timeout_s = command_timeout_s
        self.lockstep = lockstep
        self.start_delay_s = lockstep_start_delay_s
        # The stamp policy of every subscriber: a command stamped ahead of the plant's clock (beyond the
        # tolerance) or older than the last accepted one is refused, so one bad stamp cannot lock the input.
        self.cmd_gate = StampGate("motor command")
        self.last_valid_cmd_time_s = 0.0  # sim time of the last accepted command
        self.rejected = 0
        self.timed_out = False
        self.started = not lockstep  # lockstep: the first state has gone out
        self.ready_since_s: float | None = None  # wall time the listeners were first seen
        self.answered = False  # lockstep: the command for the current state arrived
        self.status_events: tuple | None = None  # (crashed, loss of control, ground contact) last published
        self.status_time_s = -math.inf

    def on_command(self, speeds: np.ndarray, stamp_ns: int, t_s: float,
                   now_ns: int | None = None) -> tuple[str | None, bool]:
        """A motor command at plant time ``t_s``: (why it was rejected or None, advance the plant now). The
        stamp policy judges ``stamp_ns`` against ``now_ns``, the stamps' clock (None: plant time).

        Only a valid command moves the stamp reference; in lockstep an invalid one still answers the state
        (the last valid command is held), so a bad controller cannot stall the graph.
        """
        reason = validate_rotor_command(speeds, self.omega_max_rad_s)
        duplicate = False
        if reason is None:
            verdict = self.cmd_gate.check(stamp_ns, int(round(t_s * 1e9)) if now_ns is None else now_ns)
            duplicate = verdict.duplicate
            if not verdict.accepted and not duplicate:
                reason = verdict.reason
        if reason is not None:
            self.rejected += 1
        elif not duplicate:
            self.command = speeds
            self.last_valid_cmd_time_s = t_s
        if self.lockstep and self.started and abs(stamp_ns / 1e9 - t_s) < STAMP_EPS_S and not self.answered:
            self.answered = True
            return reason, True
        return reason, False

    def held_command(self, t_s: float) -> tuple[np.ndarray, str | None]:
        """The command for the next step at plant time ``t_s``, and the error to log when it times out."""
        if t_s - self.last_valid_cmd_time_s > self.command_timeout_s:
            note = None
            if not self.timed_out:
                self.timed_out = True
                note = f"no valid motor command for {self.command_timeout_s:.2f} s: rotors to zero"
            return np.zeros(4), note
        self.timed_out = False
        return self.command, None

    def start_due(self, listeners_ready: bool, wall_s: float) -> bool:
        """Lockstep start poll: True once the graph has listened for ``lockstep_start_delay_s`` (then started)."""
        if self.started or not listeners_ready:
            return False
        if self.ready_since_s is None:
            self.ready_since_s = wall_s
        if wall_s - self.ready_since_s >= self.start_delay_s:
            self.started = True
            return True
        return False

    def republish_due(self) -> bool:
        """Lockstep time-out poll: the state went out and is still unanswered."""
        return self.started and not self.answered

    def status_due(self, events: tuple, t_s: float) -> bool:
        """sim_status goes out when the outcome's events change, else every STATUS_PERIOD_S of sim time."""
        if events == self.status_events and t_s - self.status_time_s < STATUS_PERIOD_S - STAMP_EPS_S:
            return False
        self.status_events, self.status_time_s = events, t_s
        return True


def impulse_request(force_world_n, point_body_m, duration_s: float, start_s: float,
                    now_s: float) -> tuple[Impulse | None, str]:
    """The Impulse to schedule, or (None, why not); a start of 0 (unset) or in the past is now."""
    f = np.asarray(force_world_n, dtype=float)
    r = np.asarray(point_body_m, dtype=float)
    reason = validate_impulse(f, r, duration_s)
    if reason:
        return None, reason
    if start_s == 0.0 or start_s < now_s:
        start_s = now_s
    text = f"impulse {f.tolist()} N at {r.tolist()} m for {duration_s:.3f} s from t = {start_s:.3f} s"
    return Impulse(force_world_n=tuple(f), point_body_m=tuple(r), start_s=start_s, duration_s=float(duration_s)), text


def speed_rgba(x: float) -> tuple[float, float, float, float]:
    """Rotor colour (r, g, b, a) of a normalised signed speed: red forward, blue reversed, white at rest."""
    x = min(max(float(x), -1.0), 1.0)
    if x >= 0:
        return 1.0, 1.0 - x, 1.0 - x, 1.0
    return 1.0 + x, 1.0 + x, 1.0, 1.0
