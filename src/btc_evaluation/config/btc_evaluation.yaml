# Parameters of btc_evaluation's command-line tools (ROS 2 params-file layout; each takes --config PATH to read
# another file of this layout). Meaning, unit and bounds of each key: btc_evaluation/params.py and
# btc_dynamics_sim/impacts.py; why: docs/design.md, "Measurements behind the defaults".

# The impacts model (btc_dynamics_sim.impacts), one for generate_dataset and safety_sweep.
impacts:
  ros__parameters:
    version: 2
    below_cone_rad: 0.2
    oblique_elevation_rad: [-0.5, 1.2]
    lateral_elevation_max_rad: 0.15
    elevation_bands_rad: [0.2617993877991494, 1.0471975511965976]
    centre_radius_m: 0.04
    tip_radius_fraction: [0.3, 1.0]
    point_z_max_m: 0.03
    gust_rate_hz: 1.0
    gust_force_n: [0.3, 4.0]
    gust_duration_s: [0.05, 0.5]
    noise_position_m: 0.005
    noise_velocity_m_s: 0.02
    noise_attitude_rad: 0.005
    noise_rate_rad_s: 0.05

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
    impulse_duration_mode_s: 0.1
    impulse_duration_mode_fraction: 0.5
    impulse_start_s: [1.5, 4.5]
    direction_weights_v2: [0.25, 0.2, 0.15, 0.2, 0.2]
    point_weights_v2: [0.15, 0.35, 0.25, 0.25]
    direction_weights: [0.6, 0.25, 0.15]
    off_arm_fraction: 0.3
    arm_fraction: [0.2, 1.0]
    impulse_episode_gust_probability: 0.5
    sensor_noise_probability: 0.5
    manoeuvre_probability_free: 0.6
    manoeuvre_probability_impulse: 0.2
    manoeuvre_interval_s: [1.0, 3.0]
    manoeuvre_step_xy_m: 1.0
    manoeuvre_step_z_m: 0.3
    manoeuvre_yaw_step_rad: 1.5

evaluate:
  ros__parameters:
    n_bins: 10
    timing_windows: 2000
    example_episodes: 6

safety_sweep:
  ros__parameters:
    seed: 0
    controllers: [mpc_adrc_uni, se3_uni, mpc_adrc_signed, btc_learned, btc_decision, btc_oracle, btc_rule]
    # 8 x 6 x 5 x 2 x 1 x 3 = 1440 episodes x replicates. Point fractions: 0 centre, 0.33 and 0.67 arm, 1 hub,
    # 1.1 and 1.2 tip (version 2 classes with centre_radius_m; the tip is 1 + blade radius / arm length = 1.22).
    magnitudes_n: [0.0, 20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 150.0]
    point_fractions: [0.0, 0.33, 0.67, 1.0, 1.1, 1.2]
    directions: [below, oblique_below, lateral, oblique_above, above]
    durations_s: [0.02, 0.2]
    start_times_s: [1.5]
    hover_altitudes_m: [1.0, 2.0, 3.0]
    replicates: 1
    time_after_impulse_s: 3.0
    gusts: false
    sensor_noise: false
    reversal_dead_time_s: 0.0
    oracle_stride_ticks: 1
    oracle_scan_s: 1.0
    control_tilt_rad: 0.7
    control_rate_rad_s: 4.0
    control_speed_m_s: 5.0
    control_hold_s: 0.5
    recovery_position_m: 0.3
    recovery_speed_m_s: 0.5
    physics_rate_hz: 1000.0
    model_path: ""
    decision_model_path: ""
    controller_config: ""
    vehicle_config: ""
