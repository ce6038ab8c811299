# Parameters of btc_dynamics_sim (ROS 2 params-file format; pass with --ros-args --params-file).
# The airframe is btc_common's config/vehicle.yaml (declared by sim_node as vehicle.* parameters). SI units.
sim_node:
  ros__parameters:
    physics_rate_hz: 1000.0
    odom_rate_hz: 100.0
    lockstep: false
    lockstep_timeout_s: 2.0
    lockstep_min_subscribers: 0
    lockstep_start_delay_s: 0.0
    real_time_factor: 1.0
    command_timeout_s: 0.5
    initial_position_m: [0.0, 0.0, 2.0]
    initial_yaw_rad: 0.0
    start_at_hover: true
    frame_world: map
    frame_body: base_link
    publish_markers: true
    # Model-honesty knobs, all off by default (the ideal plant): a 3D ESC's slow reversal through zero, and the
    # paper's angular drag form (docs/design.md, "Deviations from the paper").
    plant_model:
      # 3D ESC thrust reversal: a rotor passing through zero speed stays at zero this long (rounded to the
      # physics step) before spinning up the other way; 0 = the plain first-order lag through zero.
      reversal_dead_time_s: 0.0
      # Optional slowed spin-through: inside |Omega| < band the motor lag's time constant is multiplied by
      # the factor (band 0 or factor 1 = none).
      spin_through_band_rad_s: 0.0
      spin_through_lag_factor: 1.0
      # direct: roll/pitch/yaw damping K4, K5, K6 (vehicle.drag_angular_nm_s_rad) as torques per rate;
      # paper_eq2: the paper's eq. 2 as printed, l K4, l K5, K6.
      angular_drag_form: direct

# The ROS shell of sim_node (btc_common.node_common.run_node), not the core's parameters: a section of its
# own, which ROS applies to sim_node in any namespace (/**/sim_node) and the core's loaders do not read.
/**/sim_node:
  ros__parameters:
    # rclpy executor the node's process spins: events = rclpy.experimental.EventsExecutor (a spin_once loop),
    # single = SingleThreadedExecutor. events: the lockstep graph runs faster, real-time latency as low
    # (bench/bench_graph.py; docs/running.md, "Executors and the one-process graph").
    # ros2 run ... --ros-args -p executor:=single; launch_graph --executor single (every node of the graph).
    executor: events
