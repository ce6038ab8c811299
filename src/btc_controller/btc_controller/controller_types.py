"""The plain values BtcController (controller.py) returns and keeps: outputs, per-section results, snapshot.

Per-tick values (ControllerOutput, SectionTimes, Measured, LawResult, and likewise SupervisorInput/Output,
MpcResult, MixResult, FlipOutput, Se3Output in their modules) are slotted dataclasses, not frozen ones: a frozen
dataclass's __init__ costs microseconds a tick (docs/design.md, "Measurements behind the defaults"). They are
immutable by convention: nothing writes a field after construction (dataclasses.replace makes a new one). The
snapshot stays frozen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from btc_common.types import Mode, Setpoint

from .flip import FlipOutput


@dataclass(slots=True)  # per-tick value: see btc_controller.controller_types
class SectionTimes:
    """Wall time of each part of the last tick, s (zero for parts that did not run)."""

    mpc_s: float
    adrc_s: float
    flip_s: float
    allocation_s: float


@dataclass(slots=True)  # per-tick value: see btc_controller.controller_types
class ControllerOutput:
    rotor_speed_rad_s: np.ndarray  # (4,) signed, |.| <= omega_max
    thrust_n: np.ndarray  # (4,) signed per-rotor thrust commanded
    normalized: np.ndarray  # (4,) in [-1, 1]: Omega / omega_max
    mode: Mode
    mode_cause: str
    eta: int
    chart: int
    disturbance: np.ndarray  # (3,) ESO z3 of roll, pitch, yaw, rad/s^2 (d_x, d_y, d_z)
    position_ref_m: np.ndarray
    velocity_ref_m_s: np.ndarray  # NOMINAL: velocity after the MPC plan's first step; flip law: 0
    z_body_desired: np.ndarray  # unit, map
    attitude_ref_wxyz: np.ndarray  # NOMINAL: TD-filtered Euler references; flip law: R_d of the Hopf chart
    body_rate_ref_rad_s: np.ndarray  # NOMINAL: TD Euler-rate references (~ body rates upright); flip: w_d
    accel_cmd_m_s2: np.ndarray  # world, gravity excluded: MPC U, or a_des - g e3 of Algorithm 1
    collective_thrust_n: float
    mpc_solve_time_s: float
    step_time_s: float
    mpc_ok: bool
    risk_used: float
    risk_from_rule: bool
    section_times: SectionTimes


@dataclass(slots=True)  # per-tick value: see btc_controller.controller_types
class Measured:
    """Section 1's result: the estimate checked and in the law's terms (arrays unset when odom_fault)."""

    odom_fault: str
    p: np.ndarray | None = None
    v: np.ndarray | None = None
    q: np.ndarray | None = None  # normalised
    w: np.ndarray | None = None
    rot: np.ndarray | None = None
    cos_tilt: float = 1.0
    tilt_rate_rad_s: float = 0.0  # |dz_b/dt| = |w x e3|


@dataclass(slots=True)  # per-tick value: see btc_controller.controller_types
class LawResult:
    """Section 3's result: the wrench to allocate, its rotor range, and what the output reports."""

    wrench: tuple  # (T, Mx, My, Mz) as floats
    limits: tuple[float, float]  # per-rotor thrust range, N
    z_body_desired: np.ndarray
    chart: int
    attitude_ref_wxyz: np.ndarray
    body_rate_ref_rad_s: np.ndarray
    accel_cmd_m_s2: np.ndarray
    velocity_ref_m_s: np.ndarray
    mpc_ok: bool = True
    mpc_solve_time_s: float = 0.0
    t_mpc_s: float = 0.0
    t_adrc_s: float = 0.0
    t_flip_s: float = 0.0
    reverse_lo_n: float | None = None  # set: the signed range's floor, used where ``limits`` saturate
    raise_max_n: float = math.inf  # the allocator raises the collective for roll/pitch room up to max(T, this)


@dataclass(frozen=True)
class ControllerSnapshot:
    """Everything BtcController remembers between ticks (see :meth:`BtcController.snapshot`)."""

    supervisor: tuple
    mpc: tuple
    flip: tuple
    allocator: tuple
    channels: tuple
    rotor_model: tuple | None
    applied_thrust_n: float
    last_phase: Mode | None
    setpoint: Setpoint | None
    last_flip: FlipOutput | None
    tick_times: tuple[float, ...] = ()
    nominal_recovery: bool = False  # NOMINAL's geometric attitude recovery is holding the attitude
