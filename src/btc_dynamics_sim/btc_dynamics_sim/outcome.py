"""What happened in an episode: loss of control, ground contact and crashes (the plant's bookkeeping).

Loss of control (LOC, the frontend's label) is the first of: tilt > 90 deg, touchdown, or altitude more
than ``loc_altitude_loss_m`` below the reference altitude. A touchdown faster than ``crash_speed_m_s``, or
being inverted while in contact with the ground, is a crash. Plant keeps this record for its episode.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

CRASH_SPEED_M_S = 1.0
LOC_ALTITUDE_LOSS_M = 1.0
HALF_PI = 0.5 * math.pi
LOC_TILT = "tilt > 90 deg"
LOC_GROUND = "ground contact"
CRASH_INVERTED = "inverted at ground"


def altitude_loss_reason(limit_m: float) -> str:
    return f"altitude loss > {limit_m:g} m"


def touchdown_crash_reason(speed_m_s: float, limit_m_s: float) -> str:
    return f"touchdown at {speed_m_s:.2f} m/s > {limit_m_s:g} m/s"


@dataclass(frozen=True)
class EpisodeOutcome:
    """What happened in the episode so far (times are plant times in s, None if it did not happen)."""

    crashed: bool
    crash_time_s: float | None
    loc_time_s: float | None  # first of tilt > 90 deg, touchdown, altitude loss > 1 m
    peak_tilt_rad: float
    max_altitude_loss_m: float  # max(0, reference altitude - z)
    ground_contact: bool  # touched down after having been airborne
    crash_reason: str = ""
    loc_reason: str = ""
    touchdown_speed_m_s: float | None = None  # speed at the first touchdown

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)
