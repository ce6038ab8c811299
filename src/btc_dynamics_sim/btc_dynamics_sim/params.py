"""Typed parameters of sim_node, loaded from config/btc_dynamics_sim.yaml (the airframe is btc_common's)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from btc_common.param_spec import DIMENSIONLESS, at_most, check_rule, param, params_dataclass, rule
from btc_common.params_io import (
    dataclass_from_dict,
    node_section,
    package_config_path,
    read_params_file,
)
from btc_common.vehicle import Vec3, VehicleParams

PACKAGE = "btc_dynamics_sim"
ANGULAR_DRAG_FORMS = ("direct", "paper_eq2")
STAMP_CLOCKS = ("sim", "system")  # sim_node.stamp_clock


@params_dataclass
class PlantModelParams:
    """Model-honesty knobs of the plant, all off by default (docs/design.md, "Deviations from the paper").

    - 3D ESC thrust reversal: a rotor whose speed passes through zero is held at zero for
      ``reversal_dead_time_s`` (the ESC stops, re-syncs and restarts the motor the other way) before its
      lag resumes; optionally |Omega| < ``spin_through_band_rad_s`` is a band of slowed response (sensorless
      commutation is poor near zero speed), the lag's time constant there times ``spin_through_lag_factor``.
    - ``angular_drag_form``: ``direct`` (the default) damps roll/pitch/yaw with K4, K5, K6 (N m s/rad, the units
      the vehicle file states); ``paper_eq2`` is the paper's eq. 2 literally, l K4, l K5, K6 (about 4.4x less
      roll/pitch damping; with K4..K6 in one unit, l K4 and K6 cannot both be torques).
    """

    reversal_dead_time_s: float = param(
        "3D ESC: a rotor whose speed passes through zero is held at zero this long (rounded to whole physics "
        "steps) before spinning up the other way (0: no reversal model)", "s", ge=0, le=1.0)
    spin_through_band_rad_s: float = param(
        "3D ESC: |Omega| below this is the slow spin-through band (0: none)", "rad/s", ge=0,
        rule=rule("must be < vehicle.omega_max_rad_s"))
    spin_through_lag_factor: float = param(
        "3D ESC: motor time constant multiplier inside the spin-through band", DIMENSIONLESS, ge=1, le=100)
    angular_drag_form: str = param(
        "roll/pitch angular drag: direct (K4, K5) or paper_eq2 (l K4, l K5, the paper's eq. 2); yaw K6 in both",
        choices=ANGULAR_DRAG_FORMS)

    @property
    def esc_reversal(self) -> bool:
        """Whether the ESC reversal model acts at all (a dead time or a spin-through band)."""
        return self.reversal_dead_time_s > 0.0 or (self.spin_through_band_rad_s > 0.0
                                                    and self.spin_through_lag_factor != 1.0)


# Every knob off: the ideal plant (Plant's default model).
IDEAL_PLANT_MODEL = PlantModelParams(reversal_dead_time_s=0.0, spin_through_band_rad_s=0.0,
                                     spin_through_lag_factor=1.0, angular_drag_form="direct")


def validate_plant_model(model: PlantModelParams, vp: VehicleParams) -> PlantModelParams:
    """``model`` if it fits the airframe ``vp`` (ParameterError naming the ``plant_model.`` key otherwise)."""
    if not isinstance(model, PlantModelParams):
        raise TypeError(f"model must be a PlantModelParams, got {type(model).__name__}")
    check_rule(model, "spin_through_band_rad_s", model.spin_through_band_rad_s < vp.omega_max_rad_s,
               f"got {model.spin_through_band_rad_s:g}, vehicle.omega_max_rad_s = {vp.omega_max_rad_s:g}",
               prefix="plant_model.")
    return model


def plant_model(**knobs) -> PlantModelParams:
    """The ideal model with ``knobs`` changed, validated (e.g. ``plant_model(reversal_dead_time_s=0.05)``)."""
    return dataclasses.replace(IDEAL_PLANT_MODEL, **knobs)


@params_dataclass
class SimNodeParams:
    """Settings of sim_node (the ROS shell around the plant core)."""

    physics_rate_hz: float = param("RK4 integration rate", "Hz", ge=100)
    odom_rate_hz: float = param("odometry publication rate", "Hz", gt=0, rule=(
        at_most("physics_rate_hz"),
        rule("must divide physics_rate_hz (a whole number of physics steps per odometry sample)",
             lambda p, v: abs(p.physics_rate_hz / v - round(p.physics_rate_hz / v)) < 1e-9,
             lambda p, v: f"got {v:g} Hz, physics_rate_hz = {p.physics_rate_hz:g}")))
    lockstep: bool = param("advance one control period only after the command for the latest state arrived")
    lockstep_timeout_s: float = param("lockstep: wall time to wait for a command before holding (and warning)", "s",
                                      gt=0)
    lockstep_min_subscribers: int = param("lockstep: the first state goes out once odom has this many subscribers",
                                          DIMENSIONLESS, ge=0)
    lockstep_start_delay_s: float = param("lockstep: and this much more wall time (lets the graph match up)", "s",
                                          ge=0)
    real_time_factor: float = param("real-time mode: sim seconds per wall second", DIMENSIONLESS, gt=0)
    stamp_clock: str = param(
        "the outputs' stamps: sim (plant time, published on /clock) or system (the node's system clock when the "
        "state goes out, no /clock: the flight nodes run on system time, as beside a real vehicle)",
        choices=STAMP_CLOCKS, rule=rule(
            "system: real-time mode (lockstep false) at real_time_factor 1",
            lambda p, v: v == "sim" or (not p.lockstep and p.real_time_factor == 1.0),
            lambda p, v: f"got lockstep {p.lockstep}, real_time_factor {p.real_time_factor:g}"))
    command_timeout_s: float = param("sim time without a valid command before the rotors are commanded to zero", "s",
                                     gt=0)
    initial_position_m: Vec3 = param("initial position in the world frame (ground at z = 0)", "m",
                                     rule=rule("z must be >= 0 (ground at z = 0)", lambda p, v: v[2] >= 0))
    initial_yaw_rad: float = param("initial heading", "rad")
    start_at_hover: bool = param("rotors start at hover speed (else at rest)")
    frame_world: str = param("world frame id of odometry and markers", min_len=1)
    frame_body: str = param("body frame id (odometry child frame)", min_len=1)
    publish_markers: bool = param("publish visualisation markers")
    plant_model: PlantModelParams = param("model-honesty knobs of the plant (3D ESC reversal, angular drag form)")


def default_config_path() -> Path:
    return package_config_path(PACKAGE)


def load_sim_node_params(path: str | Path | None = None) -> SimNodeParams:
    section = node_section(read_params_file(path or default_config_path()), "sim_node")
    section.pop("vehicle", None)
    section.pop("use_sim_time", None)
    return dataclass_from_dict(SimNodeParams, section)
