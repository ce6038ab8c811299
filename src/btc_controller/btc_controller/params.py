"""Typed parameters of the BTC controller core, loaded from config/btc_controller.yaml.

The YAML is a ROS 2 params file; the ``controller_node`` section (merged over ``/**``) holds every key
below, nested as in the dataclasses. Loading is strict (btc_common.params_io): unknown or missing
keys and out-of-range values are errors naming the dotted key. The airframe is not part of these
parameters: it is btc_common's VehicleParams from vehicle.yaml (one shared source).
"""

from __future__ import annotations

import math
from pathlib import Path

from btc_common.param_spec import DIMENSIONLESS, below, param, params_dataclass, rule
from btc_common.params_io import (
    ParameterError,
    dataclass_from_dict,
    node_section,
    package_config_path,
    read_params_file,
)

PACKAGE = "btc_controller"
NODE_NAME = "controller_node"
Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
ESO_MEASUREMENTS = ("angle", "angle_and_rate")  # adrc.AdrcChannel's measurement models
HALF_PI = math.pi / 2
ONE = DIMENSIONLESS


@params_dataclass
class AdrcParams:
    """Three ADRC attitude channels (roll, pitch, yaw); docs/design.md, "Deviations from the paper"."""

    eso_measurement: str = param("what the ESO measures: angle (Han's ESO, the paper's) or angle_and_rate (the gyro "
                                 "corrects z2, z3)", choices=ESO_MEASUREMENTS)
    eso_nonlinear: bool = param("true: Han's fal-based nonlinear ESO; false: linear ESO with gains by bandwidth",
                                rule=rule("must be false with eso_measurement angle_and_rate (the rate-aided ESO is "
                                          "linear)", lambda p, v: not (v and p.eso_measurement == "angle_and_rate")))
    observer_bandwidth_rad_s: Vec3 = param("ESO bandwidth w_o per channel (beta1 = 3 w_o, beta2 = 3 w_o^2, beta3 = "
                                           "w_o^3), roll, pitch, yaw", "rad/s", gt=0)
    eso_fal_alpha: Vec2 = param("fal exponents of the z2 and z3 corrections of the nonlinear ESO (Han: 0.5, 0.25)",
                                ONE, gt=0, le=1)
    eso_fal_delta: float = param("linear zone half-width of the ESO's fal", "rad", gt=0)
    eso_motor_lag_model: bool = param("feed the ESO the commanded moments through the motor-lag model")
    td_speed: Vec3 = param("tracking-differentiator speed factor r of fhan per channel", "rad/s^2", gt=0)
    td_filter_factor: float = param("TD filter factor: h0 = factor * dt", ONE, ge=1)
    nlsef_gain_p: Vec3 = param("NLSEF proportional gain beta4 per channel", "1/s^2", gt=0)
    nlsef_gain_d: Vec3 = param("NLSEF derivative gain beta5 per channel", "1/s", gt=0)
    nlsef_alpha: Vec2 = param("NLSEF fal exponents (a1, a2)", ONE, gt=0,
                              rule=rule("must satisfy 0 < a1 < 1 < a2", lambda p, v: v[0] < 1 < v[1]))
    nlsef_delta: float = param("linear zone half-width of the NLSEF's fal", "rad", gt=0)


@params_dataclass
class MpcParams:
    """Per-axis double-integrator MPC position loop (condensed QP, built once)."""

    dt_s: float = param("MPC step", "s", gt=0)
    horizon_steps: int = param("horizon length in MPC steps", ONE, ge=1,
                               rule=rule("must make the horizon dt_s * horizon_steps >= 0.5 s",
                                         lambda p, v: p.dt_s * v >= 0.5 - 1e-9,
                                         lambda p, v: f"got {v} steps of {p.dt_s:g} s"))
    max_iterations: int = param("QP solver iteration limit", ONE, ge=1)
    weight_position: Vec3 = param("stage weight on position error, x y z", "1/m^2", gt=0)
    weight_velocity: Vec3 = param("stage weight on velocity error, x y z", "s^2/m^2", ge=0)
    weight_accel: Vec3 = param("stage weight on the commanded acceleration, x y z", "s^4/m^2", gt=0)
    tilt_max_rad: float = param("tilt limit: |Ux|, |Uy| <= g tan(tilt_max); caps the combined tilt", "rad", gt=0,
                                lt=HALF_PI)
    thrust_min_fraction_of_hover: float = param("lower collective-thrust bound as a fraction of hover thrust", ONE,
                                                gt=0, lt=1)
    thrust_max_fraction_of_max: float = param("upper collective-thrust bound as a fraction of 4 F_max", ONE, gt=0, le=1)
    thrust_tilt_coupling: bool = param("bound the horizontal demand by the planned collective: |(Ux, Uy)| <= "
                                       "(Uz + g) tan(tilt_max) (inscribed octagon), as the thrust map can deliver")
    velocity_max_m_s: Vec3 = param("velocity box limit, x y z", "m/s", gt=0)
    position_error_max_m: Vec3 = param("the plan's position error is capped at this per axis (x y as one horizontal "
                                       "norm, z): the reference a fly-back tracks", "m", gt=0)
    kkt_tolerance: float = param("accept a QP solution below this KKT residual and bound violation", ONE, gt=0)
    fallback_kp: Vec3 = param("saturated-PD fallback position gain when the solver fails, x y z", "1/s^2", ge=0)
    fallback_kd: Vec3 = param("saturated-PD fallback velocity gain, x y z", "1/s", ge=0)
    delay_compensation_s: float = param("plan from the state predicted this far ahead with the acceleration that "
                                        "acts (rotor-lag thrust along the measured body z)", "s", ge=0, le=0.2)


@params_dataclass
class FlipParams:
    """Geometric flip controller (Algorithm 1) on two Hopf charts."""

    kp: Vec3 = param("position gain Kp of a_des = -Kp e_p - Kv e_v + g e3, x y z", "1/s^2", gt=0)
    kv: Vec3 = param("velocity gain Kv, x y z", "1/s", gt=0)
    k_r: Vec3 = param("attitude gain K_R of M = -K_R e_R - K_w e_w + w x I w, roll pitch yaw", "N m/rad", gt=0)
    k_w: Vec3 = param("body-rate gain K_w, roll pitch yaw", "N m s/rad", gt=0)
    position_error_max_m: float = param("cap on |e_p|", "m", gt=0)
    accel_z_min_m_s2: float = param("a_des_z >= this: z_bd stays on the eta hemisphere (braking a climb is left to "
                                    "gravity, not a turn back mid-flip)", "m/s^2", gt=0)
    tilt_max_rad: float = param("tilt limit of a_des", "rad", gt=0, lt=HALF_PI)
    chart_switch_c: float = param("Hopf chart hysteresis: N -> S when c < -value, S -> N when c > +value", ONE, gt=0,
                                  lt=1)
    heading_rate_max_rad_s: float = param("heading slew rate toward the setpoint yaw while INVERTED", "rad/s", gt=0)
    min_attitude_error: float = param("|e_R| floor beyond a 90 deg error (a flip from rest must start)", ONE, gt=0,
                                      le=1)
    collective_cos_min: float = param("collective T = |F_d| c / max(c^2, value^2), c = cos(z_b, F_d): 1 is the "
                                      "paper's projection T = F_d . z_b; below 1 the thrust along F_d is kept "
                                      "while |c| >= value, and T falls linearly through 0 (the reversal) inside",
                                      ONE, gt=0, le=1)
    nominal_recovery_enter_tilt_rad: float = param("NOMINAL attitude recovery: beyond this tilt this law (eta = +1) "
                                                   "rights the vehicle instead of the Euler-angle ADRC (pi: never)",
                                                   "rad", gt=0, le=math.pi)
    nominal_recovery_exit_tilt_rad: float = param("... and MPC + ADRC take over again below this tilt", "rad", gt=0,
                                                  lt=math.pi, rule=below("nominal_recovery_enter_tilt_rad"))


@params_dataclass
class AllocationParams:
    """Signed allocation with prioritized saturation."""

    f_min_nominal_n: float = param("NOMINAL lower per-rotor thrust (use nominal_allows_reversal for < 0)", "N", ge=0)
    nominal_allows_reversal: bool = param("NOMINAL recovery thrust: the signed range where the forward range cannot "
                                          "deliver the roll/pitch moment and the collective (yaw alone never; true: "
                                          "the mpc_adrc_signed baseline)")
    raise_free_tilt_rad: float = param("NOMINAL: inside this tilt the allocator raises the collective for roll/pitch "
                                       "room only up to the collective acting now (a decrease request never becomes "
                                       "a climb); beyond it up to the full range", "rad", gt=0, le=math.pi)
    sign_iterations: int = param("iterations of the per-rotor sign assignment", ONE, ge=1)


@params_dataclass
class SupervisorParams:
    """Mode supervisor: flip decision (btc_controller.flip_decision), risk hysteresis, flip settling, faults."""

    flip_enabled: bool = param("false: never flip (the frontend's dataset and the unidirectional baselines)")
    decision: str = param("flip decision: paper (risk >= risk_enter) or advantage (P(LOC | no flip) - "
                          "P(LOC | flip now) >= flip_margin for decision_hold_s; needs a 2-output risk model)",
                          choices=("paper", "advantage"))
    flip_margin: float = param("advantage: flip when P(LOC | no flip) - P(LOC | flip now) reaches this", ONE, ge=0,
                               lt=1)
    decision_hold_s: float = param("advantage: the condition must hold on consecutive fresh risk samples this long "
                                   "(0: a single sample)", "s", ge=0, le=0.5)
    advantage_risk_floor: float = param("advantage: flip only when P(LOC | no flip) is at least this", ONE, ge=0,
                                        le=1)
    advantage_window_s: float = param("advantage: flip only within this time of the last tick whose risk was below "
                                      "risk_rearm (the decision data's flip-label window)", "s", gt=0, le=5)
    advantage_disturbance_gate_rad_s2: float = param(
        "advantage: flip only within advantage_window_s of a tick whose observer disturbance |d| (the ESO's z3 of "
        "the three attitude channels) reached this: an impact, not a gust (0: no gate)", "rad/s^2", ge=0)
    risk_enter: float = param("flip when the risk reaches this (paper; while INVERTED: flip back, both modes)",
                              ONE, gt=0, le=1)
    risk_rearm: float = param("re-arm the flip trigger only after the risk fell below this", ONE, ge=0,
                              rule=below("risk_enter"))
    risk_low_hold_s: float = param("an explicit command_flip needs the risk below risk_rearm this long", "s", ge=0)
    odom_timeout_s: float = param("no odometry for longer than this (since the last accepted one arrived, node "
                                  "clock): FAILSAFE; an older sample on arrival is rejected", "s", gt=0)
    risk_timeout_s: float = param("no risk for longer than this: DEGRADED with the rule-based trigger", "s", gt=0)
    risk_restore_hold_s: float = param("DEGRADED ends only after fresh risk has been back this long (no flapping; "
                                       "meanwhile the trigger is max(learned, rule))", "s", ge=0)
    quaternion_norm_tolerance: float = param("odometry with | |q| - 1 | above this is invalid", ONE, gt=0, lt=0.5)
    settle_z_error: float = param("FLIP ends when |z_b - z_bd| stays below this ...", ONE, gt=0, lt=2)
    settle_rate_error_rad_s: float = param("... and |e_w| below this ...", "rad/s", gt=0)
    settle_hold_s: float = param("... for this long", "s", ge=0)
    rule_tilt_rad: float = param("stale-risk rule: flip above this tilt from the eta hover attitude", "rad", gt=0,
                                 lt=math.pi)
    rule_tilt_rate_rad_s: float = param("stale-risk rule: or above this |dz_b/dt| ...", "rad/s", gt=0)
    rule_tilt_rate_min_tilt_rad: float = param("... with the tilt above this", "rad", ge=0, lt=math.pi)
    failsafe_thrust_fraction_of_hover: float = param("FAILSAFE per-rotor thrust as a fraction of hover, signed by eta",
                                                     ONE, ge=0, le=1)
    failsafe_descent_s: float = param("FAILSAFE descent duration before the rotors stop", "s", ge=0)
    failsafe_recover_hold_s: float = param("fresh valid odometry this long ends FAILSAFE (descent phase only)", "s",
                                           ge=0)


@params_dataclass
class ControllerParams:
    """Everything the controller core needs except the airframe (btc_common.vehicle.VehicleParams)."""

    rate_hz: float = param("control rate", "Hz", ge=10)
    adrc: AdrcParams = param("ADRC attitude loop")
    mpc: MpcParams = param("MPC position loop")
    flip: FlipParams = param("geometric flip controller")
    allocation: AllocationParams = param("signed allocation")
    supervisor: SupervisorParams = param("mode supervisor")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz


def default_config_path() -> Path:
    return package_config_path(PACKAGE)


@params_dataclass
class ControllerNodeParams:
    """Settings of the ROS shell (the ``node`` block of the controller_node section), not of the control law."""

    sync_risk: bool = param("lockstep graphs: the tick for odometry t_k waits for the risk stamped t_k-1 "
                            "(deterministic)")
    risk_sync_timeout_s: float = param("wall time to wait for that risk before ticking without it", "s", gt=0)
    risk_sync_max_misses: int = param("after this many consecutive time-outs, stop waiting until risk is back", ONE,
                                      ge=1)
    risk_expected_after_s: float = param("sim time after the first odometry before any risk is expected (the risk "
                                         "node's 1-s window fills)", "s", ge=0)
    best_effort_input: bool = param("subscribe odometry and risk best effort (real-time links; the writers stay "
                                    "reliable, so reliable readers still match)")
    frame_world: str = param("world frame id (REP-105 map)", min_len=1)
    frame_body: str = param("body frame id (REP-105 base_link)", min_len=1)
    future_tolerance_s: float = param("stamp policy: odometry, risk and setpoints stamped further ahead of the node "
                                      "clock are rejected", "s", ge=0, le=1)
    steady_odom_timeout_s: float = param("steady-clock watchdog: no odometry arrival for this long (and no tick "
                                         "published) gives FAILSAFE at the control rate, even when /clock stops",
                                         "s", gt=0, le=10)
    setpoint_box_min_m: Vec3 = param("geofence: setpoints below this corner (map x y z; z: the lowest hover "
                                     "altitude allowed) are rejected", "m")
    setpoint_box_max_m: Vec3 = param("geofence: setpoints above this corner (map x y z) are rejected", "m",
                                     rule=rule("must be > setpoint_box_min_m on every axis", lambda p, v: all(
                                         lo < hi for lo, hi in zip(p.setpoint_box_min_m, v, strict=True))))


def controller_params_from_section(section: dict) -> ControllerParams:
    """Build ControllerParams from a merged node section (``use_sim_time`` is ROS's, ``node`` the shell's)."""
    section = dict(section)
    section.pop("use_sim_time", None)
    section.pop("node", None)
    section.pop("vehicle", None)
    return dataclass_from_dict(ControllerParams, section)


def load_controller_node_params(path: str | Path | None = None) -> ControllerNodeParams:
    section = node_section(read_params_file(path or default_config_path()), NODE_NAME)
    if "node" not in section:
        raise ParameterError("node", "missing")
    return dataclass_from_dict(ControllerNodeParams, section["node"], prefix="node.")


def load_controller_params(path: str | Path | None = None) -> ControllerParams:
    """Load the ``controller_node`` section of btc_controller.yaml (default: the package's own)."""
    sections = read_params_file(path or default_config_path())
    section = node_section(sections, NODE_NAME)
    if not section:
        raise ParameterError(NODE_NAME, "section missing")
    return controller_params_from_section(section)
