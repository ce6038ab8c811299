"""Typed parameters of sim_node, loaded from config/btc_dynamics_sim.yaml (the airframe is btc_common's)."""

from __future__ import annotations

from pathlib import Path

from btc_common.param_spec import DIMENSIONLESS, param, params_dataclass, require
from btc_common.params_io import (
    dataclass_from_dict,
    node_section,
    package_config_path,
    read_params_file,
)
from btc_common.vehicle import Vec3, VehicleParams, load_vehicle_params  # noqa: F401 (re-exported)

PACKAGE = "btc_dynamics_sim"


@params_dataclass
class SimNodeParams:
    """Settings of sim_node (the ROS shell around the plant core)."""

    physics_rate_hz: float = param("RK4 integration rate", "Hz", ge=100)
    odom_rate_hz: float = param("odometry publication rate", "Hz", gt=0,
                                constraints="must be <= physics_rate_hz, which must be a whole multiple of it")
    lockstep: bool = param("advance one control period only after the command for the latest state arrived")
    lockstep_timeout_s: float = param("lockstep: wall time to wait for a command before holding (and warning)", "s",
                                      gt=0)
    lockstep_min_subscribers: int = param("lockstep: the first state goes out once odom has this many subscribers",
                                          DIMENSIONLESS, ge=0)
    lockstep_start_delay_s: float = param("lockstep: and this much more wall time (lets the graph match up)", "s",
                                          ge=0)
    real_time_factor: float = param("real-time mode: sim seconds per wall second", DIMENSIONLESS, gt=0)
    command_timeout_s: float = param("sim time without a valid command before the rotors are commanded to zero", "s",
                                     gt=0)
    initial_position_m: Vec3 = param("initial position in the world frame (ground at z = 0)", "m",
                                     constraints="z must be >= 0 (ground at z = 0)")
    initial_yaw_rad: float = param("initial heading", "rad")
    start_at_hover: bool = param("rotors start at hover speed (else at rest)")
    frame_world: str = param("world frame id of odometry and markers", min_len=1)
    frame_body: str = param("body frame id (odometry child frame)", min_len=1)
    publish_markers: bool = param("publish visualisation markers")

    def __post_init__(self):
        require(self.odom_rate_hz <= self.physics_rate_hz, "odom_rate_hz", "must be in (0, physics_rate_hz]")
        ratio = self.physics_rate_hz / self.odom_rate_hz
        require(abs(ratio - round(ratio)) < 1e-9, "odom_rate_hz", "physics_rate_hz must be a multiple of it")
        require(self.initial_position_m[2] >= 0, "initial_position_m", "z must be >= 0 (ground at z = 0)")


def default_config_path() -> Path:
    return package_config_path(PACKAGE)


def load_sim_node_params(path: str | Path | None = None) -> SimNodeParams:
    section = node_section(read_params_file(path or default_config_path()), "sim_node")
    section.pop("vehicle", None)
    section.pop("use_sim_time", None)
    return dataclass_from_dict(SimNodeParams, section)
