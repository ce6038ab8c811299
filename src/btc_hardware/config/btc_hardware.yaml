# Parameters of btc_hardware (ROS 2 params-file format; pass with --ros-args --params-file); meaning, unit and
# bounds of each key: btc_hardware/params.py. The bridges' airframe is btc_common's config/vehicle.yaml.
# Why mocap_node's gates are what they are: docs/design.md, "Measurements behind the defaults"; the
# bridge: docs/mavlink_bridge.md.
mocap_node:
  ros__parameters:
    pose_topic: /vrpn_mocap/btc/pose
    velocity_filter_cutoff_hz: 15.0
    stale_timeout_s: 0.05
    max_frame_gap_s: 0.03
    expected_rate_hz: 100.0
    frame_world: map
    frame_body: base_link
    future_stamp_tolerance_s: 0.05
    max_speed_m_s: 20.0
    max_acceleration_m_s2: 100.0
    position_jitter_m: 0.01
    max_angular_rate_rad_s: 100.0
    max_hit_force_n: 50.0
    attitude_jitter_rad: 0.01
    reacquire_frames: 5

mavlink_bridge:
  ros__parameters:
    connection_url: "udpin:127.0.0.1:14540"
    baud_rate: 921600
    system_id: 1
    component_id: 191
    target_system: 1
    target_component: 1
    output_message: set_actuator_control_target
    actuator_group: 0
    actuator_set_index: 0
    command_topic: motor_cmd
    command_source: normalized
    best_effort_commands: false
    heartbeat_rate_hz: 1.0
    link_timeout_s: 2.5
    command_timeout_s: 0.1
    failsafe_latch: true
    disarmed_output_rate_hz: 20.0
    poll_rate_hz: 500.0
    status_rate_hz: 10.0
    imu_source: highres_imu
    odometry_source: local_position_ned
    frame_world: map
    frame_body: base_link
    udp_peer: ""
    signing:
      enabled: false
      key_file: ""
      link_id: 1
      state_file: ""
      state_save_period_s: 1.0

# PX4 over uXRCE-DDS (docs/px4_bridge.md): px4_msgs of PX4 v1.16.0 on the agent's /fmu/in, /fmu/out topics.
px4_bridge:
  ros__parameters:
    # The agent's topic prefix (PX4 UXRCE_DDS_NS_IDX = N gives /px4_N/fmu).
    px4_namespace: /fmu
    # PX4 v1.16 versions VehicleStatus (MESSAGE_VERSION 1): its topic carries the _v1 suffix.
    vehicle_status_topic: out/vehicle_status_v1
    # Relative to the node's namespace (/btc/motor_cmd, /btc/odom in the default graph).
    command_topic: motor_cmd
    # normalized (Omega / omega_max as is), rotor_speed (/ omega_max) or thrust (the airframe's inverse curve).
    command_source: normalized
    best_effort_commands: false
    odom_topic: odom
    frame_world: map
    frame_body: base_link
    # synced: PX4's timestamp_sample is on the ROS clock (uXRCE-DDS time sync, UXRCE_DDS_SYNCT = 1, the default).
    # arrival: node clock at arrival - (timestamp - timestamp_sample); for a link without time sync.
    stamp_source: synced
    # BTC rotor i -> PX4 motor slot motor_order[i] (control[k], CA_ROTORk). Print the matching PX4 airframe
    # parameters with: python -m btc_hardware.px4_motors --motor-order 0 1 2 3
    motor_order: [0, 1, 2, 3]
    target_system: 1
    target_component: 1
    source_system: 1
    source_component: 191
    # PX4 needs the OffboardControlMode proof of life at >= 2 Hz; 20 Hz keeps COM_OF_LOSS_T far away.
    offboard_rate_hz: 20.0
    # The failsafe contract of the MAVLink bridge: no valid command for 100 ms -> NaN (disarmed) + status.
    # Judged on the node clock (sim time under use_sim_time), with a steady-clock watchdog for a stopped clock.
    command_timeout_s: 0.1
    clock_stall_timeout_s: 0.5
    # Arming needs odometry from PX4 no older than this (PX4 publishes vehicle_odometry at 100-250 Hz).
    odometry_timeout_s: 0.1
    link_timeout_s: 1.0
    ack_timeout_s: 1.0
    failsafe_latch: true
    disarmed_output_rate_hz: 20.0
    poll_rate_hz: 500.0
    status_rate_hz: 10.0
    disarm_on_shutdown: true
    # One disarm sample written just before the process exits is lost when PX4's reader lags (a loaded
    # companion): it is sent again every 0.2 s until acknowledged, within this bound (launch escalates to
    # SIGTERM after 5 s).
    shutdown_disarm_timeout_s: 2.0
