"""Typed parameters of px4_bridge, loaded from config/btc_hardware.yaml, section ``px4_bridge`` (no rclpy).

The airframe (thrust curve, omega_max) is btc_common's VehicleParams (vehicle.*), as for the MAVLink bridge.
"""

from __future__ import annotations

from pathlib import Path

from btc_common.param_spec import DIMENSIONLESS, at_least, param, params_dataclass, rule
from btc_common.params_io import dataclass_from_dict, node_section, package_config_path, read_params_file

from .bridge_safety import SafetyConfig
from .mavlink_commands import COMMAND_SOURCES
from .px4_frames import STAMP_SOURCES
from .px4_motors import motor_order_error

PACKAGE = "btc_hardware"
NODE_KEY = "px4_bridge"
ONE = DIMENSIONLESS


@params_dataclass
class Px4BridgeParams:
    """Parameters of px4_bridge (config/btc_hardware.yaml, section ``px4_bridge``)."""

    px4_namespace: str = param("prefix of the uXRCE-DDS agent's topics (/fmu, or /px4_N/fmu with UXRCE_DDS_NS_IDX)",
                               prefixes="/", min_len=2)
    vehicle_status_topic: str = param("VehicleStatus topic under px4_namespace (v1.16: out/vehicle_status_v1)",
                                      min_len=1)
    command_topic: str = param("motor command topic (btc_msgs/MotorCommands)", topic=True)
    command_source: str = param("which MotorCommands field is forwarded", choices=COMMAND_SOURCES)
    best_effort_commands: bool = param("subscribe the motor commands best effort (real-time links)")
    odom_topic: str = param("odometry output topic (nav_msgs/Odometry, map / base_link)", topic=True)
    frame_world: str = param("world frame id of the odometry output", min_len=1)
    frame_body: str = param("body frame id of the odometry output", min_len=1)
    stamp_source: str = param("PX4 timestamps already on the ROS clock (synced: uXRCE-DDS time sync) or stamped "
                              "from the arrival time minus PX4's sample age (arrival)", choices=STAMP_SOURCES)
    motor_order: tuple[int, int, int, int] = param("PX4 motor slot (0-based control[] index, CA_ROTORn) of BTC rotors "
                                                   "1..4", ONE, ge=0, le=11,
                                                   rule=rule("four distinct slots",
                                                             lambda p, v: motor_order_error(v) is None))
    target_system: int = param("MAVLink system id of the autopilot (VehicleCommand.target_system)", ONE, ge=1, le=255)
    target_component: int = param("MAVLink component id of the autopilot (1 = autopilot)", ONE, ge=0, le=255)
    source_system: int = param("own MAVLink system id in VehicleCommand", ONE, ge=1, le=255)
    source_component: int = param("own MAVLink component id in VehicleCommand (191 = onboard computer)", ONE, ge=0,
                                  le=65535)
    offboard_rate_hz: float = param("OffboardControlMode (direct_actuator) heartbeat rate", "Hz", ge=10, le=100)
    command_timeout_s: float = param("armed and no valid command for this long (node clock): NaN and failsafe", "s",
                                     gt=0, le=1)
    clock_stall_timeout_s: float = param("armed and the node clock (sim time: /clock) still for this long of steady "
                                         "time: failsafe", "s", gt=0, le=10)
    odometry_timeout_s: float = param("arming needs a VehicleOdometry sample at most this old (node clock)", "s", gt=0)
    link_timeout_s: float = param("no VehicleOdometry / VehicleStatus for this long: link down (arming refused, "
                                  "failsafe while armed)", "s", gt=0, rule=at_least("command_timeout_s"))
    ack_timeout_s: float = param("a VehicleCommand without VehicleCommandAck for this long (steady) failed", "s",
                                 gt=0, le=10)
    failsafe_latch: bool = param("true: a failsafe disarms and only the ~/arm service brings the outputs back")
    disarmed_output_rate_hz: float = param("repeat rate of the all-NaN ActuatorMotors while disarmed / in failsafe",
                                           "Hz", gt=0)
    poll_rate_hz: float = param("watchdog rate (steady clock; resolution of the failsafe outside sample arrivals)",
                                "Hz", ge=100)
    status_rate_hz: float = param("bridge status publication rate", "Hz", gt=0)
    disarm_on_shutdown: bool = param("send a disarm VehicleCommand (and NaN outputs) when the node shuts down")
    shutdown_disarm_timeout_s: float = param("at shutdown the disarm is repeated until PX4 acknowledges it, for at "
                                             "most this long (steady)", "s", gt=0, le=4)

    def topic(self, name: str) -> str:
        """A PX4 topic under the agent's namespace: topic('in/actuator_motors') -> /fmu/in/actuator_motors."""
        return f"{self.px4_namespace.rstrip('/')}/{name}"

    @property
    def safety(self) -> SafetyConfig:
        return SafetyConfig(command_timeout_s=self.command_timeout_s, link_timeout_s=self.link_timeout_s,
                            failsafe_latch=self.failsafe_latch,
                            disarmed_output_period_s=1.0 / self.disarmed_output_rate_hz)


def load_px4_bridge_params(path: str | Path | None = None) -> Px4BridgeParams:
    section = node_section(read_params_file(path or package_config_path(PACKAGE)), NODE_KEY)
    section.pop("use_sim_time", None)
    return dataclass_from_dict(Px4BridgeParams, section)
