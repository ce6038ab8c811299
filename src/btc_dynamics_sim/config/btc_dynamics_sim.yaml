# Parameters of btc_dynamics_sim (ROS 2 params-file format; pass with --ros-args --params-file); meaning, unit
# and bounds of each key: btc_dynamics_sim/params.py. The airframe is btc_common's config/vehicle.yaml.
sim_node:
  ros__parameters:
    physics_rate_hz: 1000.0
    odom_rate_hz: 100.0
    lockstep: false
    lockstep_timeout_s: 2.0
    lockstep_min_subscribers: 0
    lockstep_start_delay_s: 0.0
    real_time_factor: 1.0
    stamp_clock: sim
    command_timeout_s: 0.5
    initial_position_m: [0.0, 0.0, 2.0]
    initial_yaw_rad: 0.0
    start_at_hover: true
    frame_world: map
    frame_body: base_link
    publish_markers: true
    plant_model:
      reversal_dead_time_s: 0.0
      spin_through_band_rad_s: 0.0
      spin_through_lag_factor: 1.0
      angular_drag_form: direct

# The ROS shell's own parameters (node_common.ShellParams), applied in any namespace.
/**/sim_node:
  ros__parameters:
    executor: events
    lock_memory: false
    realtime_priority: 0
    cpu_affinity: ""
