"""Typed parameters of btc_frontend, loaded strictly from config/btc_frontend.yaml (no rclpy).

One YAML in the ROS params-file format: the ``risk_node`` section is the node's parameters; the
``train`` section holds the defaults of the training command line (data generation and evaluation on the
simulator are btc_evaluation's).
Unknown, missing or out-of-range keys are errors naming the key (btc_common.params_io).
"""

from __future__ import annotations

from pathlib import Path

from btc_common.param_spec import DIMENSIONLESS, at_least, param, params_dataclass, rule
from btc_common.params_io import (
    ParameterError,
    dataclass_from_dict,
    node_section,
    package_config_path,
    read_params_file,
)

from .models import ARCHITECTURES

PACKAGE = "btc_frontend"
ONE = DIMENSIONLESS
INPUT_SQUASHES = ("asinh", "none")
CALIBRATIONS = ("temperature", "platt")


@params_dataclass
class RiskNodeParams:
    """Settings of risk_node (odometry + controller state -> roll-over risk)."""

    model_path: str = param("model file; empty: the shipped model (share/btc_frontend/models/gru_attention.pt)")
    best_effort_input: bool = param("subscribe odometry / controller state best effort (real-time links)")
    max_sample_gap_s: float = param("consecutive paired stamps up to this far apart (the loop runs at 10 ms) are "
                                    "appended as they are", "s", gt=0, lt=1)
    max_bridge_gap_s: float = param("a gap up to this is bridged (missing rows interpolated), a longer one restarts "
                                    "the window", "s", gt=0, lt=1, rule=at_least("max_sample_gap_s"))
    future_tolerance_s: float = param("stamp policy: inputs stamped further ahead of the node clock are rejected",
                                      "s", ge=0, le=1)
    envelope_position_m: float = param("odometry with |x| or |y| above this is refused (window restarts)", "m", gt=0)
    envelope_altitude_m: tuple[float, float] = param("odometry with z outside [min, max] is refused", "m",
                                                     rule=rule("must be [min, max] with min < max",
                                                               lambda p, v: v[0] < v[1]))
    envelope_disturbance_rad_s2: float = param("controller state with an ESO |d| above this is refused", "rad/s^2",
                                               gt=0)
    max_pending: int = param("unpaired messages kept per topic while waiting for the other topic's stamp", ONE, ge=1,
                             rule=rule("must hold the odometry of a bridged gap: max_pending * 10 ms >= "
                                       "max_bridge_gap_s", lambda p, v: v * 0.01 >= p.max_bridge_gap_s,
                                       lambda p, v: f"got {v}, max_bridge_gap_s = {p.max_bridge_gap_s:g}"))
    frame_id: str = param("header.frame_id of the risk estimates")


@params_dataclass
class TrainParams:
    """Defaults of the training command line (btc_frontend.train)."""

    architecture: str = param("model architecture", choices=ARCHITECTURES)
    outputs: int = param("1: P(roll-over) on LOC-within-horizon labels (train.py); 2: P(LOC | no flip), P(LOC | "
                         "flip now) on counterfactual decision labels (train_decision.py)", ONE, ge=1, le=2)
    calibration: str = param("per-head calibration fitted on validation: temperature (1 output: after the prior "
                             "offset) or platt (affine, 2 outputs only)", choices=CALIBRATIONS,
                             rule=rule("platt needs outputs = 2 (1 output keeps the prior offset + temperature "
                                       "recipe)", lambda p, v: p.outputs == 2 or v == "temperature"))
    window_steps: int = param("samples per input window (100 at stride 1: 1 s; the 50 ms variant: 20 at stride 5)",
                              ONE, ge=2)
    stride: int = param("sample stride of the window (1 = 10 ms)", ONE, ge=1)
    horizon_s: float = param("label: loss of control within this time after the window end", "s", gt=0)
    hidden_size: int = param("recurrent hidden size", ONE, ge=1)
    attention_size: int = param("temporal attention size", ONE, ge=1)
    conv_channels: int = param("CNN-LSTM baseline: 1-D convolution channels", ONE, ge=1)
    conv_kernel: int = param("CNN-LSTM baseline: convolution kernel length", ONE, ge=1)
    pool: int = param("CNN-LSTM baseline: pooling factor", ONE, ge=1)
    input_squash: str = param("asinh: compress the standardised inputs (linear within ~1 sigma, logarithmic for the "
                              "10-100 sigma of an impact); none: linear", choices=INPUT_SQUASHES)
    split_seed: int = param("seed of the train / val / test split by episode", ONE)
    split_fractions: tuple[float, float, float] = param("train, val and test shares of the episodes", ONE, ge=0,
                                                        rule=rule("must sum to 1",
                                                                  lambda p, v: abs(sum(v) - 1) < 1e-9))
    seed: int = param("training seed (weights, sampling)", ONE)
    threads: int = param("torch threads", ONE, ge=1)
    batch_size: int = param("windows per batch", ONE, ge=1)
    learning_rate: float = param("Adam learning rate", ONE, gt=0)
    weight_decay: float = param("Adam weight decay", ONE, ge=0)
    grad_clip: float = param("gradient-norm clip", ONE, gt=0)
    max_epochs: int = param("epoch limit", ONE, ge=1)
    patience: int = param("epochs without a better validation loss before stopping", ONE, ge=1)
    negatives_per_positive: float = param("negative windows drawn afresh each epoch per positive", ONE, gt=0)
    class_weight_power: float = param("pos_weight = (#neg / #pos of the epoch) ** power (1 balanced, 0 unweighted)",
                                      ONE, ge=0, le=1)
    max_positives_per_epoch: int = param("positive windows per epoch at most", ONE, ge=1)
    val_negative_stride: int = param("validation keeps every n-th negative window (weighted by n)", ONE, ge=1)
    decision_weight: float = param("outputs = 2: extra loss weight of the windows where the choice matters (both "
                                   "labels known and not both lost); 0: every window weighs 1", ONE, ge=0)


def config_path() -> Path:
    return package_config_path(PACKAGE)


def load_section(cls: type, section: str, path: str | Path | None = None):
    """The ``section`` of btc_frontend.yaml (or of the file at ``path``) as dataclass ``cls``."""
    values = node_section(read_params_file(path or config_path()), section)
    if not values:
        raise ParameterError(section, f"section missing in {path or config_path()}")
    values.pop("use_sim_time", None)
    return dataclass_from_dict(cls, values)


def load_risk_node_params(path=None) -> RiskNodeParams:
    return load_section(RiskNodeParams, "risk_node", path)


def load_train_params(path=None) -> TrainParams:
    return load_section(TrainParams, "train", path)
