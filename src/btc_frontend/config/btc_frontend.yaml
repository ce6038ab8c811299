# Parameters of btc_frontend (ROS 2 params-file format; pass with --ros-args --params-file).
# risk_node is the node; train holds the defaults of the training command line (--config PATH reads
# another file of this layout). SI units; angles in rad.
risk_node:
  ros__parameters:
    # Empty: the shipped model, <share>/btc_frontend/models/gru_attention.pt; else a model file path.
    model_path: ""
    # Subscribe /btc/odom and /btc/controller_state best-effort (for a best-effort real-time link).
    best_effort_input: false
    # Consecutive paired stamps up to this far apart (the loop runs at 10 ms) are appended as they are.
    max_sample_gap_s: 0.015
    # A longer gap up to this (24 missed ticks: a loaded computer skipping controller ticks) is bridged
    # (window.py): a missing row takes the odometry of its tick when that arrived unpaired (kept in
    # max_pending) and interpolates the ESO estimates, else it is interpolated whole; a longer gap restarts
    # the window (1 s without risk). Measured (bench_soak.py): the controller skipped at most 12 ticks in a
    # row in 3 min at 2x CPU load, 53 in 10 min with the machine at a load of 6-10.
    max_bridge_gap_s: 0.25
    # Stamp policy (btc_common.stamp_policy): odometry / controller state stamped more than this ahead of
    # the node clock are rejected (measured skew in the graph: <= +50 ms; docs/design.md, "Measurements behind the defaults").
    future_tolerance_s: 0.1
    # Plausibility envelope of the model's inputs: beyond it a sample is refused and the window restarts.
    envelope_position_m: 10000.0
    envelope_altitude_m: [-10.0, 1000.0]
    envelope_disturbance_rad_s2: 100000.0
    # Messages of one topic kept while their partner (same stamp) of the other topic has not arrived.
    max_pending: 32
    frame_id: map

train:
  ros__parameters:
    architecture: gru_attention
    # 1: P(roll-over), labels = loss of control within horizon_s (the paper's frontend, the shipped models).
    # 2: [P(LOC | no flip), P(LOC | flip now)] on a data set with decision labels (y_no_flip, y_flip + masks,
    # from counterfactual branching; btc_frontend/dataset.py), for supervisor.decision = advantage.
    outputs: 1
    # Calibration on validation, per head: temperature (1 output: after the sampling prior offset, as
    # the shipped models) or platt (sigmoid(a z + b), 2 outputs only).
    calibration: temperature
    # 100 samples at stride 1 (10 ms) = 1 s; the 50 ms variant is window_steps 20, stride 5.
    window_steps: 100
    stride: 1
    horizon_s: 0.5
    hidden_size: 32
    attention_size: 16
    conv_channels: 32
    conv_kernel: 5
    pool: 2
    # asinh of the standardised input: linear within ~1 sigma, logarithmic for the 10-100 sigma of an impact.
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
    # Class weighting: each epoch keeps every positive and 20 random negatives per positive (the natural
    # ratio is ~230), and pos_weight = 20 ** class_weight_power on top (1: both classes weigh the same).
    # Chosen on validation (Brier, PR-AUC, recall/precision at 0.8): power 0 over 0.5 and 1 (docs/design.md,
    # "Measurements behind the defaults").
    negatives_per_positive: 20.0
    class_weight_power: 0.0
    max_positives_per_epoch: 8000
    val_negative_stride: 8

# The ROS shell of risk_node (btc_common.node_common.run_node), not the core's parameters: a section of its
# own, which ROS applies to risk_node in any namespace (/**/risk_node) and the core's loaders do not read.
/**/risk_node:
  ros__parameters:
    # rclpy executor the node's process spins: events = rclpy.experimental.EventsExecutor (a spin_once loop),
    # single = SingleThreadedExecutor. events: the lockstep graph runs faster, real-time latency as low
    # (bench/bench_graph.py; docs/running.md, "Executors and the one-process graph").
    # ros2 run ... --ros-args -p executor:=single; launch_graph --executor single (every node of the graph).
    executor: events
