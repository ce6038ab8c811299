"""The single-episode plant's per-substep bookkeeping: outcome, ground contact and the crash rule (no rclpy).

After every substep, in this order (:meth:`EpisodeEvents.after_substep`): the peak tilt; the largest altitude loss
below the reference; the first loss of control (tilt > 90 deg before altitude loss); then, at z <= 0, ground
contact (z clamped, downward velocity removed; a touchdown's speed, LOC and the crash rules; a crashed airframe
frozen). :meth:`EpisodeEvents.tick_is_quiet` tells from a compiled tick's SUMMARY alone when none of these rules
can fire on any substep; :meth:`note_quiet_tick` then does what the loop would (raise the altitude-loss maximum,
set the airborne flag), so both give the same bits. The rules: src/btc_dynamics_sim/README.md.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass

from btc_common.rotations import tilt_angle_scalar

from .outcome import (
    CRASH_INVERTED,
    HALF_PI,
    LOC_GROUND,
    LOC_TILT,
    EpisodeOutcome,
    altitude_loss_reason,
    touchdown_crash_reason,
)

# Relative margin of tilt_sine_lower_bound: hypot, atan2, sin and the quaternion norm each err by an ulp or
# so (~1e-16), so 1e-9 is wide; it only makes a few more ticks take the per-substep loop.
TILT_SINE_MARGIN = 1e-9
# Below this tilt (rad) the bound's relative error analysis would meet subnormal numbers: the bound is 0.
TILT_BOUND_FLOOR_RAD = 1e-290


def state_tilt_rad(x: Sequence[float]) -> float:
    """Tilt of the state vector ``x``'s attitude (angle between body z and world z, in [0, pi])."""
    return tilt_angle_scalar(x[6], x[7], x[8], x[9])


def tilt_sine_lower_bound(tilt_rad: float) -> float:
    """A bound below hypot(qx, qy) of every unit quaternion whose ``state_tilt_rad`` exceeds ``tilt_rad``.

    The tilt is 2 atan2(hypot(qx, qy), hypot(qw, qz)), so hypot(qx, qy) = |q| sin(tilt / 2), increasing
    in the tilt on [0, pi]; a quaternion with hypot(qx, qy) at or below the bound is tilted by at most
    ``tilt_rad``. 0 for a tilt that small (or 0): then only qx = qy = 0 (tilt 0) is known not to exceed it.
    NaN in, NaN out (a comparison with it is false: no tick is taken for quiet).
    """
    if tilt_rad < TILT_BOUND_FLOOR_RAD:
        return 0.0
    return math.sin(0.5 * tilt_rad) * (1.0 - TILT_SINE_MARGIN)


HALF_PI_TILT_SINE_BOUND = tilt_sine_lower_bound(HALF_PI)  # no substep above it can be tilted > 90 deg


@dataclass(slots=True)
class EpisodeEvents:
    """What happened in one episode so far, updated after each substep (times are plant times in s)."""

    crash_speed_m_s: float
    loc_altitude_loss_m: float
    ref_alt: float  # the altitude-loss reference
    airborne: bool
    peak_tilt: float
    max_alt_loss: float
    crashed: bool = False
    crash_time: float | None = None
    crash_reason: str = ""
    loc_time: float | None = None
    loc_reason: str = ""
    ground_contact: bool = False  # touched down after having been airborne
    touchdown_speed: float | None = None
    _bound_tilt: float = math.nan  # the peak tilt that _bound_sine was computed for
    _bound_sine: float = math.nan  # tilt_sine_lower_bound(_bound_tilt)

    @classmethod
    def start(cls, z_m: float, tilt_rad: float, ref_alt: float, crash_speed_m_s: float,
              loc_altitude_loss_m: float) -> EpisodeEvents:
        """A new episode from a state at altitude ``z_m`` tilted by ``tilt_rad`` (nothing happened yet)."""
        return cls(crash_speed_m_s, loc_altitude_loss_m, ref_alt, airborne=z_m > 0.0, peak_tilt=tilt_rad,
                   max_alt_loss=max(0.0, ref_alt - z_m))

    def copy(self) -> EpisodeEvents:
        return copy.copy(self)

    def after_substep(self, x: list, t: float) -> None:
        """The bookkeeping of the substep that ended at ``t`` in state ``x`` (ground contact mutates x)."""
        z = x[2]
        tilt = state_tilt_rad(x)
        if tilt > self.peak_tilt:
            self.peak_tilt = tilt
        alt_loss = self.ref_alt - z
        if alt_loss > self.max_alt_loss:
            self.max_alt_loss = alt_loss
        if self.loc_time is None:
            if tilt > HALF_PI:
                self.loc_time, self.loc_reason = t, LOC_TILT
            elif alt_loss > self.loc_altitude_loss_m:
                self.loc_time, self.loc_reason = t, altitude_loss_reason(self.loc_altitude_loss_m)
        if z > 0.0:
            self.airborne = True
            return
        speed = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5])
        x[2] = 0.0
        if x[5] < 0.0:
            x[5] = 0.0
        if self.airborne:  # touchdown
            self.airborne = False
            if not self.ground_contact:
                self.ground_contact = True
                self.touchdown_speed = speed
            if self.loc_time is None:
                self.loc_time, self.loc_reason = t, LOC_GROUND
            if speed > self.crash_speed_m_s:
                self.crash(t, touchdown_crash_reason(speed, self.crash_speed_m_s))
        if not self.crashed and tilt > HALF_PI:
            self.crash(t, CRASH_INVERTED)
        if self.crashed:
            x[3] = x[4] = x[5] = 0.0
            x[10] = x[11] = x[12] = 0.0

    def crash(self, t: float, reason: str) -> None:
        self.crashed = True
        self.crash_time = t
        self.crash_reason = reason

    def tick_is_quiet(self, all_airborne: float, z_min: float, tilt_sine_max: float) -> bool:
        """Whether a compiled tick with this SUMMARY (see the module doc) needs no per-substep bookkeeping.

        Every comparison is written so that a NaN makes the tick not quiet.
        """
        if not all_airborne:
            return False
        if self.peak_tilt != self._bound_tilt:
            self._bound_tilt, self._bound_sine = self.peak_tilt, tilt_sine_lower_bound(self.peak_tilt)
        if not tilt_sine_max <= self._bound_sine:
            return False  # some substep may set a new peak tilt
        if self.loc_time is None:
            return tilt_sine_max <= HALF_PI_TILT_SINE_BOUND and self.ref_alt - z_min <= self.loc_altitude_loss_m
        return True

    def note_quiet_tick(self, z_min: float) -> None:
        """The per-substep bookkeeping of a quiet tick whose lowest substep altitude is ``z_min``."""
        alt_loss = self.ref_alt - z_min
        if alt_loss > self.max_alt_loss:
            self.max_alt_loss = alt_loss
        self.airborne = True

    @property
    def outcome(self) -> EpisodeOutcome:
        return EpisodeOutcome(
            crashed=self.crashed,
            crash_time_s=self.crash_time,
            loc_time_s=self.loc_time,
            peak_tilt_rad=self.peak_tilt,
            max_altitude_loss_m=self.max_alt_loss,
            ground_contact=self.ground_contact,
            crash_reason=self.crash_reason,
            loc_reason=self.loc_reason,
            touchdown_speed_m_s=self.touchdown_speed,
        )
