# Parameters of btc_controller (ROS 2 params-file format; pass with --ros-args --params-file). What each key
# means, its unit and bounds: its param() description (btc_controller/params.py, ros2 param describe); why a
# default is what it is: docs/design.md, "Measurements behind the defaults". The airframe is btc_common's
# config/vehicle.yaml (vehicle.*).
controller_node:
  ros__parameters:
    node:
      sync_risk: false
      risk_sync_timeout_s: 0.5
      risk_sync_max_misses: 3
      risk_expected_after_s: 1.0
      best_effort_input: false
      frame_world: map
      frame_body: base_link
      future_tolerance_s: 0.1
      steady_odom_timeout_s: 2.0
      setpoint_box_min_m: [-100.0, -100.0, 0.3]
      setpoint_box_max_m: [100.0, 100.0, 50.0]
    rate_hz: 100.0

    adrc:
      eso_measurement: angle_and_rate
      eso_nonlinear: false
      observer_bandwidth_rad_s: [60.0, 60.0, 30.0]
      eso_fal_alpha: [0.5, 0.25]
      eso_fal_delta: 0.05
      eso_motor_lag_model: true
      td_speed: [400.0, 400.0, 10.0]
      td_filter_factor: 2.0
      nlsef_gain_p: [150.0, 150.0, 25.0]
      nlsef_gain_d: [20.0, 20.0, 8.0]
      nlsef_alpha: [0.9, 1.1]
      nlsef_delta: 0.05

    mpc:
      dt_s: 0.05
      horizon_steps: 12
      max_iterations: 100
      weight_position: [10.0, 10.0, 15.0]
      weight_velocity: [2.0, 2.0, 2.0]
      weight_accel: [0.5, 0.5, 0.5]
      tilt_max_rad: 0.6
      thrust_min_fraction_of_hover: 0.3
      thrust_max_fraction_of_max: 0.7
      thrust_tilt_coupling: false
      velocity_max_m_s: [2.0, 2.0, 1.5]
      position_error_max_m: [1.2, 1.2, 0.8]
      kkt_tolerance: 1.0e-5
      fallback_kp: [4.0, 4.0, 6.0]
      fallback_kd: [3.0, 3.0, 4.0]
      delay_compensation_s: 0.05

    flip:
      kp: [4.0, 4.0, 8.0]
      kv: [3.0, 3.0, 5.0]
      k_r: [4.0, 4.0, 1.5]
      k_w: [0.35, 0.35, 0.25]
      position_error_max_m: 2.0
      accel_z_min_m_s2: 3.0
      tilt_max_rad: 0.6
      chart_switch_c: 0.6
      heading_rate_max_rad_s: 1.0
      min_attitude_error: 0.5
      collective_cos_min: 1.0
      nominal_recovery_enter_tilt_rad: 1.4
      nominal_recovery_exit_tilt_rad: 0.52

    allocation:
      f_min_nominal_n: 0.0
      nominal_allows_reversal: false
      raise_free_tilt_rad: 0.7
      sign_iterations: 3

    supervisor:
      flip_enabled: true
      decision: paper
      flip_margin: 0.05
      decision_hold_s: 0.03
      advantage_risk_floor: 0.6
      advantage_window_s: 0.3
      advantage_disturbance_gate_rad_s2: 200.0
      risk_enter: 0.8
      risk_rearm: 0.3
      risk_low_hold_s: 1.0
      odom_timeout_s: 0.05
      risk_timeout_s: 0.1
      risk_restore_hold_s: 0.5
      quaternion_norm_tolerance: 0.01
      settle_z_error: 0.1
      settle_rate_error_rad_s: 1.5
      settle_hold_s: 0.1
      rule_tilt_rad: 1.2
      rule_tilt_rate_rad_s: 8.0
      rule_tilt_rate_min_tilt_rad: 0.35
      failsafe_thrust_fraction_of_hover: 0.8
      failsafe_descent_s: 3.0
      failsafe_recover_hold_s: 0.1

# The SE(3) baseline the safety sweep compares BTC against (no node runs it).
geometric_se3:
  ros__parameters:
    rate_hz: 100.0
    k_x: [11.2, 11.2, 11.2]
    k_v: [5.6, 5.6, 5.6]
    k_r: [2.26, 2.35, 1.5]
    k_w: [0.65, 0.68, 0.3]
    position_error_max_m: 2.0
    thrust_z_min_fraction_of_weight: 0.3
    tilt_max_rad: 0.6
    use_rate_feedforward: true

# The ROS shell's own parameters (node_common.ShellParams), applied in any namespace.
/**/controller_node:
  ros__parameters:
    executor: events
    lock_memory: false
    realtime_priority: 0
    cpu_affinity: ""
