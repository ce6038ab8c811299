# Parameters of btc_frontend (ROS 2 params-file format; pass with --ros-args --params-file).
# risk_node is the node; generate_dataset, train and evaluate hold the defaults of the command-line tools
# (each tool takes --config PATH to read another file of this layout). SI units; angles in rad.
risk_node:
  ros__parameters:
    # Empty: the shipped model, <share>/btc_frontend/models/gru_attention.pt; else a model file path.
    model_path: ""
    # Subscribe /btc/odom and /btc/controller_state best-effort (for a best-effort real-time link).
    best_effort_input: false
    # Consecutive paired stamps further apart than this (the loop runs at 10 ms) restart the window.
    max_sample_gap_s: 0.015
    # Messages of one topic kept while their partner (same stamp) of the other topic has not arrived.
    max_pending: 32
    frame_id: map

generate_dataset:
  ros__parameters:
    physics_rate_hz: 1000.0
    episode_duration_s: [6.0, 8.0]
    min_time_after_impulse_s: 2.5
    hover_altitude_m: [1.0, 3.0]
    position_noise_m: 0.05
    attitude_noise_rad: 0.03
    velocity_noise_m_s: 0.05
    rate_noise_rad_s: 0.05
    free_fraction: 0.25
    impulse_magnitude_n: [0.0, 80.0]
    impulse_duration_s: [0.02, 0.2]
    # Half of the impacts last the paper's 0.1 s (its Exp 1 / Exp 2), the rest are uniform in
    # impulse_duration_s: the paper's case is sampled densely, and the sweep still covers 20-200 ms.
    impulse_duration_mode_s: 0.1
    impulse_duration_mode_fraction: 0.5
    impulse_start_s: [1.5, 4.5]
    # Weights of the impact directions: from below (+z world), oblique, lateral.
    direction_weights: [0.6, 0.25, 0.15]
    below_cone_rad: 0.2
    oblique_elevation_rad: [-0.5, 1.2]
    lateral_elevation_max_rad: 0.15
    off_arm_fraction: 0.3
    arm_fraction: [0.2, 1.0]
    point_z_max_m: 0.03
    gust_rate_hz: 1.0
    gust_force_n: [0.3, 4.0]
    gust_duration_s: [0.05, 0.5]
    impulse_episode_gust_probability: 0.5
    manoeuvre_probability_free: 0.6
    manoeuvre_probability_impulse: 0.2
    manoeuvre_interval_s: [1.0, 3.0]
    manoeuvre_step_xy_m: 1.0
    manoeuvre_step_z_m: 0.3
    manoeuvre_yaw_step_rad: 1.5

train:
  ros__parameters:
    architecture: gru_attention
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
    # Chosen on validation (Brier, PR-AUC, recall/precision at 0.8): power 0 over 0.5 and 1 (README).
    negatives_per_positive: 20.0
    class_weight_power: 0.0
    max_positives_per_epoch: 8000
    val_negative_stride: 8

evaluate:
  ros__parameters:
    alarm_threshold: 0.8
    rearm_threshold: 0.3
    n_bins: 10
    timing_windows: 2000
    example_episodes: 6
