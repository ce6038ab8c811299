"""Core types every BTC package shares (no rclpy): what a controller reads, what it is, what it reports.

- :class:`StateEstimate`, :class:`RiskSample`, :class:`Setpoint`: the controller's inputs at one tick
  (odometry in controller terms, the frontend's latest output, the position/heading reference);
- :class:`Mode`: the supervisor's modes, numbered as the btc_msgs/ControllerState constants;
- :class:`Controller`: the protocol every controller implements (BTC and each baseline), so one
  closed-loop runner flies any of them and can branch a flight from a snapshot.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Protocol, runtime_checkable

import numpy as np


class Mode(IntEnum):
    """btc_msgs/ControllerState mode constants (one name per mode; never a literal 0/1 elsewhere)."""

    NOMINAL = 0
    FLIP = 1
    INVERTED = 2
    FAILSAFE = 3
    DEGRADED = 4


@dataclass(frozen=True)
class StateEstimate:
    """Odometry in controller terms: position/velocity in map (ENU), attitude body->map, body rates (FLU)."""

    stamp_s: float
    p_world_m: Sequence[float]
    v_world_m_s: Sequence[float]
    q_wxyz: Sequence[float]
    w_body_rad_s: Sequence[float]
    # The stamp exactly, in integer ns, when it came from a message (None: only stamp_s). Stamps on the system
    # clock (~1.8e9 s) do not survive a round trip through float seconds (spacing ~240 ns): a node that stamps
    # its output with the stamp it answered must use this one, or an exact-stamp pairing downstream fails.
    stamp_ns: int | None = None


@dataclass(frozen=True)
class RiskSample:
    """The frontend's output stamped with the odometry stamp of the window's last sample.

    ``probability``: a 1-output model's P(roll-over) (the paper's decision), or a 2-output model's
    P(LOC | no flip); ``probability_flip``: a 2-output model's P(LOC | flip now), NaN = absent (a 1-output
    model). Mirrors btc_msgs/RiskEstimate.
    """

    stamp_s: float
    probability: float
    probability_flip: float = math.nan


@dataclass(frozen=True)
class Setpoint:
    """Position reference (map, m) and heading (rad)."""

    position_m: Sequence[float]
    yaw_rad: float


@runtime_checkable
class ControllerOutputLike(Protocol):
    """What the closed loop needs of a controller's answer (btc_controller.ControllerOutput has more)."""

    rotor_speed_rad_s: np.ndarray  # (4,) signed, |.| <= omega_max
    mode: Mode
    eta: int
    disturbance: np.ndarray  # (3,) ESO d_x, d_y, d_z (zeros for controllers without an observer)


@runtime_checkable
class Controller(Protocol):
    """A controller the closed-loop runner can fly: one ``step`` per control period.

    ``snapshot()`` returns an opaque value holding every piece of internal state (observers, filters,
    solver warm starts, supervisor); ``restore(snap)`` puts it back, so a flight branched at tick k and
    continued equals the unbranched flight bit for bit. A snapshot may be restored many times.
    """

    def reset(self) -> None: ...

    def step(self, now_s: float, estimate: StateEstimate | None, risk: RiskSample | None,
             setpoint: Setpoint | None) -> ControllerOutputLike: ...

    def snapshot(self) -> Any: ...

    def restore(self, snap: Any) -> None: ...
