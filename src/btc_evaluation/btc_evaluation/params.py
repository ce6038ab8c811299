"""Typed parameters of btc_evaluation's tools, loaded strictly from config/btc_evaluation.yaml (no rclpy)."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from btc_common.param_spec import DIMENSIONLESS, at_least, param, params_dataclass, rule
from btc_common.params_io import (
    ParameterError,
    dataclass_from_dict,
    dataclass_to_dict,
    node_section,
    package_config_path,
    read_params_file,
)
from btc_dynamics_sim.impacts import DIRECTION_CLASSES, DIRECTIONS, POINT_CLASSES, ImpactsParams, episode_params

PACKAGE = "btc_evaluation"
IMPACTS_SECTION = "impacts"  # the one impacts block both tools read
Range = tuple[float, float]
ONE = DIMENSIONLESS


def _weights(classes: tuple[str, ...]):
    return rule(f"{len(classes)} weights ({', '.join(classes)}) with a positive sum",
                lambda p, v: len(v) == len(classes) and sum(v) > 0)


def _controllers_error(names) -> str | None:
    from btc_controller.baselines import CONTROLLER_NAMES  # not at import: btc_controller is heavier

    unknown = [c for c in names if c not in CONTROLLER_NAMES]
    if unknown:
        return f"unknown {unknown[0]!r} (known: {', '.join(CONTROLLER_NAMES)})"
    return "duplicates" if len(set(names)) != len(names) else None


@params_dataclass
class GeneratorParams:
    """Monte Carlo sampling of closed-loop episodes (generate_dataset)."""

    physics_rate_hz: float = param("plant integration rate", "Hz", ge=100)
    episode_duration_s: Range = param("episode length, uniform in [min, max]", "s", ge=1.5, le=600, ordered=True)
    min_time_after_impulse_s: float = param("an episode runs at least this long after its impulse ends", "s", ge=0)
    hover_altitude_m: Range = param("setpoint altitude, uniform in [min, max]", "m", ge=0.3, le=100, ordered=True)
    position_noise_m: float = param("std of the initial offset from the setpoint, per axis", "m", ge=0)
    attitude_noise_rad: float = param("std of the initial roll and pitch", "rad", ge=0)
    velocity_noise_m_s: float = param("std of the initial velocity, per axis", "m/s", ge=0)
    rate_noise_rad_s: float = param("std of the initial body rates, per axis", "rad/s", ge=0)
    free_fraction: float = param("share of impulse-free flights (gusts and manoeuvres only)", ONE, ge=0, le=1)
    impulse_magnitude_n: Range = param("impulse force, uniform in [min, max]", "N", ge=0, le=1000, ordered=True)
    impulse_duration_s: Range = param("impulse duration, uniform in [min, max] (outside the mode share)", "s",
                                      ge=1e-3, le=10, ordered=True)
    impulse_duration_mode_s: float = param("a share of the impacts lasts exactly this long (the paper's 0.1 s)", "s",
                                           gt=0)
    impulse_duration_mode_fraction: float = param("that share", ONE, ge=0, le=1)
    impulse_start_s: Range = param("impulse start time, uniform in [min, max]", "s", ge=1.0, le=600, ordered=True)
    direction_weights_v2: tuple[float, ...] = param("impacts version 2: weights of the direction classes below, "
                                                    "oblique_below, lateral, oblique_above, above", ONE, ge=0,
                                                    rule=_weights(DIRECTION_CLASSES[2]))
    point_weights_v2: tuple[float, ...] = param("impacts version 2: weights of the point classes centre, arm, hub, "
                                                "tip", ONE, ge=0, rule=_weights(POINT_CLASSES))
    direction_weights: tuple[float, float, float] = param("impacts version 1: weights of the direction classes "
                                                          "below, oblique, lateral", ONE, ge=0,
                                                          rule=rule("must have a positive sum",
                                                                    lambda p, v: sum(v) > 0))
    off_arm_fraction: float = param("impacts version 1: share of impacts at a random point of the airframe disc "
                                    "instead of on an arm", ONE, ge=0, le=1)
    arm_fraction: Range = param("impacts version 1, along an arm: distance from the centre as a fraction of the arm "
                                "length, uniform", ONE, ge=0, le=1.5, ordered=True)
    impulse_episode_gust_probability: float = param("probability of gusts in an impulse episode (impulse-free "
                                                    "flights always have them)", ONE, ge=0, le=1)
    sensor_noise_probability: float = param("probability of an episode with the impacts section's sensor noise on "
                                            "what the controller and the frontend see", ONE, ge=0, le=1)
    manoeuvre_probability_free: float = param("probability of setpoint manoeuvres in an impulse-free flight", ONE,
                                              ge=0, le=1)
    manoeuvre_probability_impulse: float = param("probability of setpoint manoeuvres in an impulse episode", ONE,
                                                 ge=0, le=1)
    manoeuvre_interval_s: Range = param("time between setpoint steps, uniform in [min, max]", "s", ge=0.1, le=600,
                                        ordered=True)
    manoeuvre_step_xy_m: float = param("largest horizontal setpoint step", "m", ge=0)
    manoeuvre_step_z_m: float = param("largest vertical setpoint step", "m", ge=0)
    manoeuvre_yaw_step_rad: float = param("largest heading setpoint step", "rad", ge=0)
    impacts: ImpactsParams = param("the impacts section: directions, point height, gusts, sensor noise")

    @property
    def direction_weights_of_version(self) -> tuple[float, ...]:
        """The weights of the direction classes of the impacts section's version, in its order."""
        return self.direction_weights_v2 if self.impacts.version >= 2 else self.direction_weights


@params_dataclass
class EvaluateParams:
    """Settings of the frontend evaluation (btc_evaluation.evaluate_frontend); alarms are counted with the
    supervisor's risk_enter / risk_rearm (btc_controller.yaml), not thresholds of its own."""

    n_bins: int = param("reliability diagram / ECE bins", ONE, ge=2)
    timing_windows: int = param("single-window calls timed per model", ONE, ge=10)
    example_episodes: int = param("test episodes drawn in the predicted-vs-truth figure", ONE, ge=1)


def config_path() -> Path:
    return package_config_path(PACKAGE)


def _section_values(section: str, path: str | Path | None = None) -> dict:
    values = node_section(read_params_file(path or config_path()), section)
    if not values:
        raise ParameterError(section, f"section missing in {path or config_path()}")
    return values


def load_section(cls: type, section: str, path: str | Path | None = None):
    """The ``section`` of btc_evaluation.yaml (or of the file at ``path``) as dataclass ``cls``."""
    return dataclass_from_dict(cls, _section_values(section, path))


def load_with_impacts(cls: type, section: str, path: str | Path | None = None):
    """``section`` as ``cls`` with its ``impacts`` field from the file's one ``impacts`` section."""
    values = _section_values(section, path)
    if IMPACTS_SECTION in values:
        raise ParameterError(f"{section}.{IMPACTS_SECTION}", f"belongs in the '{IMPACTS_SECTION}' section")
    return dataclass_from_dict(cls, {**values, IMPACTS_SECTION: _section_values(IMPACTS_SECTION, path)})


def load_impacts_params(path: str | Path | None = None) -> ImpactsParams:
    return load_section(ImpactsParams, IMPACTS_SECTION, path)


def load_generator_params(path=None) -> GeneratorParams:
    return load_with_impacts(GeneratorParams, "generate_dataset", path)


def load_evaluate_params(path=None) -> EvaluateParams:
    return load_section(EvaluateParams, "evaluate", path)


@params_dataclass
class SweepParams:
    """The safety sweep's factorial design and outcome rules (btc_evaluation safety_sweep): each ``design axis``
    list is one axis (episodes = the product of their lengths x replicates); every controller flies every episode."""

    seed: int = param("seed of every random draw of the design", ONE)
    controllers: tuple[str, ...] = param("controllers that fly every episode", min_len=1,
                                         rule=rule("each one of btc_controller.baselines.CONTROLLER_NAMES, once",
                                                   lambda p, v: _controllers_error(v) is None,
                                                   lambda p, v: _controllers_error(v)))
    magnitudes_n: tuple[float, ...] = param("design axis: impulse magnitude (0 = no impulse, the control group)", "N",
                                            ge=0, min_len=1)
    point_fractions: tuple[float, ...] = param(
        "design axis: application point as a fraction of the arm length (1 = hub, above: on the propeller disc)", ONE,
        ge=0, min_len=1, rule=rule("<= 1 (the rotor hub) with impacts version 1; version 2: <= 1 + blade radius "
                                   "/ arm length (per episode)",
                                   lambda p, v: p.impacts.version > 1 or max(v) <= 1.0))
    directions: tuple[str, ...] = param("design axis: impact direction class", choices=DIRECTIONS, min_len=1,
                                        rule=rule("each a class of the impacts version",
                                                  lambda p, v: set(v) <= set(p.impacts.directions),
                                                  lambda p, v: f"got {list(v)}, impacts version {p.impacts.version}"
                                                               f": {', '.join(p.impacts.directions)}"))
    durations_s: tuple[float, ...] = param("design axis: impulse duration", "s", gt=0, min_len=1)
    start_times_s: tuple[float, ...] = param("design axis: impulse start (the frontend's 1-s window must be full)",
                                             "s", ge=1.0, min_len=1)
    hover_altitudes_m: tuple[float, ...] = param("design axis: hover altitude", "m", ge=1.0, le=10.0, min_len=1)
    replicates: int = param("episodes per design point (different random draws)", ONE, ge=1)
    time_after_impulse_s: float = param("flight after the impulse ends (a tumble from 3 m reaches the ground, a "
                                        "recovery is held)", "s", ge=0,
                                        rule=at_least("control_hold_s"))
    gusts: bool = param("gusts of the impacts model in every episode (--gusts)")
    sensor_noise: bool = param("sensor noise of the impacts model on what the controllers and the frontend see "
                               "(--sensor-noise)")
    impacts: ImpactsParams = param("the impacts section: directions, point height, gusts, sensor noise")
    reversal_dead_time_s: float = param(
        "plant: 3D ESC reversal dead time of every episode (btc_dynamics_sim plant_model; 0 = ideal reversal)",
        "s", ge=0, le=1.0)
    oracle_stride_ticks: int = param("counterfactual scan: flip ticks tried every this many ticks from the onset", ONE,
                                     ge=1)
    oracle_scan_s: float = param("counterfactual scan: flip ticks tried up to this long after the onset", "s", ge=0)
    control_tilt_rad: float = param("under control: within this tilt of upright or inverted", "rad", gt=0,
                                    lt=math.pi / 2)
    control_rate_rad_s: float = param("under control: tilt rate |(w_x, w_y)| below this", "rad/s", gt=0)
    control_speed_m_s: float = param("under control: speed below this", "m/s", gt=0)
    control_hold_s: float = param("under control (and recovered) for the last this long", "s", gt=0)
    recovery_position_m: float = param("recovered: within this distance of the setpoint for the last control_hold_s "
                                       "(recovery time: impulse start to the start of that hover)", "m", gt=0)
    recovery_speed_m_s: float = param("recovered: slower than this", "m/s", gt=0)
    physics_rate_hz: float = param("plant integration rate", "Hz", ge=100)
    model_path: str = param("frontend model file; empty: the shipped model (btc_frontend models/gru_attention.pt)")
    decision_model_path: str = param("btc_decision's 2-output frontend model file; empty: the shipped one "
                                     "(btc_frontend models/gru_decision.pt)")
    controller_config: str = param("btc_controller.yaml the BTC variants fly with (e.g. other decision "
                                   "thresholds); empty: the package's own")
    vehicle_config: str = param("vehicle.yaml of the airframe the plant and every controller fly (an airframe "
                                "variant: docs/results/airframe_heavy/vehicle.yaml); empty: btc_common's own")

    @property
    def grid_shape(self) -> tuple[int, ...]:
        return (len(self.magnitudes_n), len(self.point_fractions), len(self.directions), len(self.durations_s),
                len(self.start_times_s), len(self.hover_altitudes_m), self.replicates)

    @property
    def n_episodes(self) -> int:
        return int(np.prod(self.grid_shape))

    def to_json(self) -> str:
        return json.dumps(dataclass_to_dict(self), sort_keys=True)

    def design_hash(self) -> str:
        """What fixes the episodes (not which controllers fly them).

        The impacts parameters are hashed as top-level keys (as they were before they moved to their own
        section), so a sweep directory of identical episodes still resumes; only those of the design's hit
        model version are (impacts.episode_params: a version-1 design hashes as before the version existed,
        a version-2 design hashes its version). Gusts drawn by the shared impacts model (a height per gust
        point, sorted by start) differ from the sweep's own old gusts, so designs with gusts carry a marker
        that refuses to mix them.
        """
        d = dataclass_to_dict(self)
        d.pop("controllers")
        d.pop("decision_model_path")  # which model flies btc_decision, as model_path, is checked by its sha256
        for key in ("controller_config", "vehicle_config"):
            if not d[key]:  # the package's controller / airframe: designs from before the option
                d.pop(key)
        d.update(episode_params(self.impacts, d.pop(IMPACTS_SECTION)))
        if self.gusts:
            d["gust_model"] = "btc_dynamics_sim.impacts"
        if d["reversal_dead_time_s"] == 0.0:  # the ideal plant: the episodes of designs from before the knob
            d.pop("reversal_dead_time_s")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def load_sweep_params(path: str | Path | None = None) -> SweepParams:
    return load_with_impacts(SweepParams, "safety_sweep", path)
