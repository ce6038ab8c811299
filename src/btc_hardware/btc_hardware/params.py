"""Typed parameters of btc_hardware's nodes, loaded from config/btc_hardware.yaml (no rclpy).

``mocap_node`` -> :class:`MocapNodeParams`; ``mavlink_bridge`` -> :class:`MavlinkBridgeParams` (with its
``signing`` block). The airframe of the bridge's thrust curve is btc_common's VehicleParams (vehicle.*).
"""

from __future__ import annotations

from pathlib import Path

from btc_common.param_spec import DIMENSIONLESS, param, params_dataclass, rule
from btc_common.params_io import (
    dataclass_from_dict,
    node_section,
    package_config_path,
    read_params_file,
)

from .bridge_safety import SafetyConfig
from .mavlink_commands import COMMAND_SOURCES, OUTPUT_MESSAGES
from .mavlink_signing import parse_address

PACKAGE = "btc_hardware"
ONE = DIMENSIONLESS
IMU_SOURCES = ("highres_imu", "scaled_imu")
ODOMETRY_SOURCES = ("local_position_ned", "odometry", "none")
CONNECTION_PREFIXES = ("udpin:", "udpout:", "tcp:", "tcpin:", "/dev/")


def _address_error(text: str) -> str | None:
    try:
        parse_address(text)
    except ValueError as exc:
        return str(exc)
    return None


@params_dataclass
class MocapNodeParams:
    """Settings of mocap_node (pose stream -> odometry)."""

    pose_topic: str = param("motion-capture pose topic (geometry_msgs/PoseStamped)", prefixes="/")
    velocity_filter_cutoff_hz: float = param("cut-off of the first-order low-pass on finite-difference velocities",
                                             "Hz", gt=0)
    stale_timeout_s: float = param("no pose for this long: odometry flagged stale", "s", gt=0)
    max_frame_gap_s: float = param("a longer gap between frames counts as dropped frames", "s", gt=0)
    expected_rate_hz: float = param("nominal pose rate of the motion-capture system", "Hz", gt=0)
    frame_world: str = param("world frame id of the odometry")
    frame_body: str = param("body frame id (odometry child frame)")
    future_stamp_tolerance_s: float = param("poses stamped further ahead of the node clock are rejected "
                                            "(btc_common.stamp_policy)", "s", ge=0, le=1)
    max_speed_m_s: float = param("plausibility gate: a frame implying a faster motion from the last accepted "
                                 "one is an outlier", "m/s", gt=0)
    max_acceleration_m_s2: float = param("plausibility gate: a frame implying a larger acceleration (off the "
                                         "constant-velocity prediction) is an outlier", "m/s^2", gt=0)
    position_jitter_m: float = param("mocap position noise allowed on top of max_acceleration_m_s2 by the "
                                     "acceleration gate", "m", ge=0)
    max_angular_rate_rad_s: float = param("plausibility gate: a frame implying a faster rotation from the last "
                                          "accepted one is an outlier", "rad/s", gt=0)
    max_hit_force_n: float = param("attitude gate: an external hit of up to this force at a rotor hub is allowed "
                                   "for on top of the airframe's own angular acceleration (vehicle.*)", "N", ge=0)
    attitude_jitter_rad: float = param("mocap attitude noise allowed on top of the airframe's angular acceleration "
                                       "by the attitude gate", "rad", ge=0)
    reacquire_frames: int = param("this many consecutive mutually consistent outliers re-acquire the stream at "
                                  "the new pose (a real relocation)", ONE, ge=2)


def load_mocap_node_params(path: str | Path | None = None) -> MocapNodeParams:
    section = node_section(read_params_file(path or package_config_path(PACKAGE)), "mocap_node")
    section.pop("use_sim_time", None)
    return dataclass_from_dict(MocapNodeParams, section)


@params_dataclass
class SigningParams:
    """MAVLink 2 signing of the bridge's link."""

    enabled: bool = param("sign outgoing messages and reject unsigned / wrongly signed incoming ones")
    key_file: str = param("path of the 32-byte secret (raw, or 64 hex characters); the key is never a parameter",
                          rule=rule("must be set when signing is enabled", lambda p, v: not p.enabled or bool(v)))
    link_id: int = param("MAVLink 2 signing link id of this link", ONE, ge=0, le=255)
    state_file: str = param("path of the persisted signing timestamps (local, and the last accepted one of every "
                            "incoming stream); empty = the key file's path + '.state'")
    state_save_period_s: float = param("the signing state is written at most this often while it changes, and at "
                                       "shutdown", "s", gt=0, le=60)


@params_dataclass
class MavlinkBridgeParams:
    """Parameters of mavlink_bridge (config/btc_hardware.yaml, section ``mavlink_bridge``)."""

    connection_url: str = param("pymavlink endpoint: udpin:HOST:PORT (PX4 SITL's onboard link sends to 14540), "
                                "udpout:HOST:PORT, tcp:HOST:PORT or a serial device (needs pyserial)",
                                prefixes=CONNECTION_PREFIXES)
    baud_rate: int = param("serial baud rate (serial devices only)", "bit/s", gt=0)
    system_id: int = param("own MAVLink system id (the vehicle's system)", ONE, ge=1, le=255)
    component_id: int = param("own MAVLink component id (onboard computer: 191)", ONE, ge=1, le=255)
    target_system: int = param("system id of the flight controller / ESC board", ONE, ge=1, le=255)
    target_component: int = param("component id of the flight controller; 0 = any component", ONE, ge=0, le=255)
    output_message: str = param("MAVLink message carrying the motor outputs", choices=OUTPUT_MESSAGES)
    actuator_group: int = param("SET_ACTUATOR_CONTROL_TARGET group_mlx", ONE, ge=0, le=255)
    actuator_set_index: int = param("DO_SET_ACTUATOR param7 (index of the actuator set)", ONE, ge=0, le=255)
    command_topic: str = param("motor command topic (btc_msgs/MotorCommands)", topic=True)
    command_source: str = param("which MotorCommands field is forwarded: normalized (as is), rotor_speed "
                                "(/ omega_max) or thrust (the airframe's inverse curve)", choices=COMMAND_SOURCES)
    best_effort_commands: bool = param("subscribe the motor commands best effort (real-time links)")
    heartbeat_rate_hz: float = param("own HEARTBEAT rate", "Hz", gt=0)
    link_timeout_s: float = param("no vehicle HEARTBEAT for this long: link down (arming refused, failsafe)", "s",
                                  gt=0, rule=rule("must be > 1 / heartbeat_rate_hz (one heartbeat period)",
                                                  lambda p, v: v > 1.0 / p.heartbeat_rate_hz,
                                                  lambda p, v: f"got {v:g} s, heartbeat_rate_hz = "
                                                               f"{p.heartbeat_rate_hz:g}"))
    command_timeout_s: float = param("armed and no valid command for this long: failsafe", "s", gt=0)
    failsafe_latch: bool = param("true: a failsafe disarms and only the ~/arm service brings the outputs back")
    disarmed_output_rate_hz: float = param("repeat rate of the disarmed value while disarmed / in failsafe", "Hz",
                                           gt=0)
    poll_rate_hz: float = param("non-blocking receive and watchdog rate (resolution of the failsafe)", "Hz", ge=100)
    status_rate_hz: float = param("bridge status publication rate", "Hz", gt=0)
    imu_source: str = param("MAVLink message of the IMU output", choices=IMU_SOURCES)
    odometry_source: str = param("MAVLink message(s) of the flight-controller odometry output",
                                 choices=ODOMETRY_SOURCES)
    frame_world: str = param("world frame id of the odometry output", min_len=1)
    frame_body: str = param("body frame id of the IMU and odometry outputs", min_len=1)
    udp_peer: str = param("udpin only: HOST:PORT of the vehicle, the only address listened and sent to; empty = the "
                          "source of the first accepted vehicle heartbeat", rule=(
                              rule("only with a udpin: connection_url",
                                   lambda p, v: not v or p.connection_url.startswith("udpin:")),
                              rule("must be HOST:PORT", lambda p, v: not v or _address_error(v) is None,
                                   lambda p, v: _address_error(v))))
    signing: SigningParams = param("MAVLink 2 signing")

    @property
    def safety(self) -> SafetyConfig:
        return SafetyConfig(
            command_timeout_s=self.command_timeout_s,
            link_timeout_s=self.link_timeout_s,
            failsafe_latch=self.failsafe_latch,
            disarmed_output_period_s=1.0 / self.disarmed_output_rate_hz,
        )
