"""Outcomes of one flight from per-tick flags and the plant's outcome (no rclpy).

Per tick: *under control* = within control_tilt_rad of upright or inverted, tilt rate below control_rate_rad_s
and speed below control_speed_m_s; *at the setpoint* = also within recovery_position_m and slower than
recovery_speed_m_s. Per flight: in_control = complete and under control for the last control_hold_s;
recovered = also at the setpoint then; recovery time = impulse start -> that final hover; survived = in
control and no ground contact. :class:`FlagsObserver` records the flags (it branches with the flight) and
says when a flight can no longer survive (:meth:`FlagsObserver.doomed`: a crash, a ground contact, a tick
of the final hold out of control), so a branch may stop there without changing its outcome.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from .design import TICK_S


class TickFlags:
    """Per-tick 'under control' and 'at the setpoint' flags of a flight of ``n_ticks`` (n_ticks + 1 states)."""

    def __init__(self, sp, n_ticks: int, hover_m):
        self.n = n_ticks
        self.hover = np.asarray(hover_m)
        self.controlled = np.zeros(n_ticks + 1, dtype=bool)
        self.at_setpoint = np.zeros(n_ticks + 1, dtype=bool)
        self.cos_tol = math.cos(sp.control_tilt_rad)
        self.speed_max, self.rate_max = sp.control_speed_m_s, sp.control_rate_rad_s
        self.rec_speed, self.rec_pos = sp.recovery_speed_m_s, sp.recovery_position_m

    def record(self, k: int, st) -> None:
        """Flags of plant state ``st`` at tick ``k``."""
        q = st.q_wxyz
        r33 = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])  # cos(tilt)
        speed = float(np.linalg.norm(st.v_world_m_s))
        self.controlled[k] = (abs(r33) >= self.cos_tol and speed <= self.speed_max
                              and math.hypot(st.w_body_rad_s[0], st.w_body_rad_s[1]) <= self.rate_max)
        self.at_setpoint[k] = (self.controlled[k] and speed <= self.rec_speed
                               and float(np.linalg.norm(st.p_world_m - self.hover)) <= self.rec_pos)


class FlagsObserver(TickFlags):
    """:class:`TickFlags` as an observer of btc_dynamics_sim.closed_loop (``on_tick``, ``snapshot``, ``restore``)."""

    def __init__(self, sp, n_ticks: int, hover_m):
        super().__init__(sp, n_ticks, hover_m)
        self.hold_start = n_ticks - int(round(sp.control_hold_s / TICK_S)) + 1
        self.hold_failed = False  # a tick of the final hold window was not under control

    def record(self, k: int, st) -> None:
        super().record(k, st)
        if k >= self.hold_start and not self.controlled[k]:
            self.hold_failed = True

    def on_tick(self, tick) -> None:
        self.record(tick.k, tick.state)

    def snapshot(self) -> tuple:
        return self.controlled.copy(), self.at_setpoint.copy(), self.hold_failed

    def restore(self, snap: tuple) -> None:
        self.controlled[:], self.at_setpoint[:], self.hold_failed = snap[0], snap[1], snap[2]

    def copy(self) -> FlagsObserver:
        """An independent copy (the flags of one finished branch)."""
        other = copy.copy(self)
        other.controlled, other.at_setpoint = self.controlled.copy(), self.at_setpoint.copy()
        return other

    def doomed(self, plant) -> bool:
        """True once the flight cannot survive: crashed, touched the ground, or lost control in the final hold."""
        if self.hold_failed or plant.crashed:
            return True
        return plant.loc_time_s is not None and plant.outcome.ground_contact  # contact sets the LOC time


@dataclass(frozen=True)
class FlightOutcome:
    in_control: bool
    recovered: bool
    recovery_time_s: float  # nan unless recovered from an impulse
    survived: bool


def flight_outcome(sp, flags: TickFlags, last_tick: int, plant_outcome, onset_s: float | None) -> FlightOutcome:
    """Outcome of a flight that ended at ``last_tick`` (== flags.n when complete); ``onset_s`` None: no hit."""
    n = flags.n
    hold = int(round(sp.control_hold_s / TICK_S))
    complete = (not plant_outcome.crashed) and last_tick == n
    in_control = complete and bool(flags.controlled[n - hold + 1:n + 1].all())
    recovered = complete and bool(flags.at_setpoint[n - hold + 1:n + 1].all())
    recovery_time = math.nan
    if recovered and onset_s is not None:
        i0 = int(round(onset_s / TICK_S))
        bad = np.flatnonzero(~flags.at_setpoint[i0:n + 1])
        recovery_time = 0.0 if bad.size == 0 else (i0 + int(bad[-1]) + 1) * TICK_S - onset_s
    survived = in_control and not plant_outcome.ground_contact
    return FlightOutcome(in_control, recovered, recovery_time, survived)
