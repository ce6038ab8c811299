# Parameters of btc_frontend (ROS 2 params-file format; pass with --ros-args --params-file): risk_node is the
# node, train the defaults of the training command line (--config PATH reads another file of this layout).
# Meaning, unit and bounds of each key: btc_frontend/params.py; why: docs/design.md, "Measurements behind the defaults".
risk_node:
  ros__parameters:
    model_path: ""
    best_effort_input: false
    max_sample_gap_s: 0.015
    max_bridge_gap_s: 0.25
    future_tolerance_s: 0.1
    envelope_position_m: 10000.0
    envelope_altitude_m: [-10.0, 1000.0]
    envelope_disturbance_rad_s2: 100000.0
    max_pending: 32
    frame_id: map

train:
  ros__parameters:
    architecture: gru_attention
    outputs: 1
    calibration: temperature
    window_steps: 100
    stride: 1
    horizon_s: 0.5
    hidden_size: 32
    attention_size: 16
    conv_channels: 32
    conv_kernel: 5
    pool: 2
    input_squash: asinh
    split_seed: 0
    split_fractions: [0.7, 0.15, 0.15]
    seed: 0
    threads: 1
    batch_size: 256
    learning_rate: 0.001
    weight_decay: 1.0e-5
    grad_clip: 1.0
    max_epochs: 40
    patience: 8
    negatives_per_positive: 20.0
    class_weight_power: 0.0
    max_positives_per_epoch: 8000
    val_negative_stride: 8
    decision_weight: 0.0

# The ROS shell's own parameters (node_common.ShellParams), applied in any namespace.
/**/risk_node:
  ros__parameters:
    executor: events
    lock_memory: false
    realtime_priority: 0
    cpu_affinity: ""
