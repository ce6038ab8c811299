# Parameters of btc_hardware (ROS 2 params-file format; pass with --ros-args --params-file).
# The airframe (thrust curve of the bridges) is btc_common's config/vehicle.yaml, declared as vehicle.*.
mocap_node:
  ros__parameters:
    pose_topic: /vrpn_mocap/btc/pose
    velocity_filter_cutoff_hz: 15.0
    stale_timeout_s: 0.05
    max_frame_gap_s: 0.03
    expected_rate_hz: 100.0
    frame_world: map
    frame_body: base_link
    # Stamp policy (btc_common.stamp_policy): a pose stamped more than this ahead of the node clock is
    # rejected, so one future stamp cannot become the reference every later pose is "out of order" to.
    # 50 ms: well above the skew of a mocap stamped on this machine or a chrony-synced one.
    future_stamp_tolerance_s: 0.05
    # Plausibility gates (outlier rejection), each against the last accepted frame; see mocap_estimator.py.
    # Speed: 20 m/s. The airframe's largest acceleration is 4 kf omega_max^2 / m + g = 42 m/s^2; accelerating
    # across half of a 10 m capture volume reaches sqrt(2 * 42 * 5) = 20 m/s. A one-frame 100 m jump at
    # 100 Hz implies 1e4 m/s.
    max_speed_m_s: 20.0
    # Acceleration: 100 m/s^2 (~10 g) = the 42 m/s^2 of full thrust plus the sim's 50 N impact on 1.4 kg
    # (36 m/s^2), with margin. position_jitter_m is the noise allowance of that gate (its second difference
    # amplifies a 1 mm mocap noise to 2.4 mm rms): at 100 Hz a frame may miss the constant-velocity
    # prediction by 1 cm + 100 m/s^2 * (10 ms)^2 = 2 cm; a 5 cm marker glitch is rejected.
    max_acceleration_m_s2: 100.0
    position_jitter_m: 0.01
    # Angular rate: 100 rad/s, a cap on any frame (the risk rule acts at 8 rad/s; a flip peaks at ~20 rad/s).
    max_angular_rate_rad_s: 100.0
    # Attitude reach: a frame may miss the constant-rate prediction from the last accepted rate by no more
    # than the airframe's angular acceleration allows (mocap_estimator.max_angular_acceleration_rad_s2, from
    # vehicle.*): full forward / reverse thrust on the arms gives 317 / 306 rad/s^2 in roll / pitch, rotor
    # drag + spin-up reaction 977 rad/s^2 in yaw; a 50 N hit at a rotor hub (as for the acceleration gate)
    # adds 533 / 514 / 307. From hover, a 30 ms dropout (40 ms gap) allows 0.85 rad of roll, not a 180 deg
    # flip; at 100 Hz a frame may miss by 0.01 rad (noise) + 850 rad/s^2 * 10 ms * 20 ms / 2 = 0.095 rad.
    max_hit_force_n: 50.0
    attitude_jitter_rad: 0.01
    # Re-acquisition after a real relocation: 5 consecutive frames consistent with each other (50 ms at
    # 100 Hz, as long as stale_timeout_s) at the new pose. A glitch of up to 4 frames is rejected.
    reacquire_frames: 5

mavlink_bridge:
  ros__parameters:
    # pymavlink endpoint: udpin:HOST:PORT (listen; PX4 SITL's onboard link sends to 14540),
    # udpout:HOST:PORT (send first), tcp:HOST:PORT, or a serial device such as /dev/ttyAMA0 (needs pyserial).
    connection_url: "udpin:127.0.0.1:14540"
    baud_rate: 921600
    # Own ids: an onboard computer (MAV_COMP_ID_ONBOARD_COMPUTER = 191) of the vehicle's system.
    system_id: 1
    component_id: 191
    # Flight controller / ESC board (MAV_COMP_ID_AUTOPILOT1 = 1); target_component 0 = any component.
    target_system: 1
    target_component: 1
    # set_actuator_control_target: controls[0..3] = motors 1..4, NaN = disarmed (PX4 ActuatorMotors).
    # do_set_actuator: COMMAND_LONG MAV_CMD_DO_SET_ACTUATOR param1..4 (NaN there means "ignore", so the
    # disarmed value sent is 0 = centre of a reversible output).
    output_message: set_actuator_control_target
    actuator_group: 0
    actuator_set_index: 0
    # Relative to the node's namespace (/btc/motor_cmd in the default graph).
    command_topic: motor_cmd
    # MotorCommands field forwarded: normalized (as is), rotor_speed (/ omega_max) or thrust (inverse curve).
    command_source: normalized
    best_effort_commands: false
    heartbeat_rate_hz: 1.0
    # No vehicle HEARTBEAT for this long: link down (arming refused; failsafe while armed).
    link_timeout_s: 2.5
    # Armed and no valid command for longer than this: failsafe (disarmed value sent at once).
    command_timeout_s: 0.1
    # true: a failsafe disarms and only the ~/arm service brings the outputs back.
    failsafe_latch: true
    # While disarmed / in failsafe the disarmed value is repeated at this rate.
    disarmed_output_rate_hz: 20.0
    # Non-blocking receive and watchdog timer (also the resolution of the failsafe timeout).
    poll_rate_hz: 500.0
    status_rate_hz: 10.0
    imu_source: highres_imu
    # fc_odom from local_position_ned (+ ATTITUDE_QUATERNION), odometry (ODOMETRY) or none.
    odometry_source: local_position_ned
    frame_world: map
    frame_body: base_link
    # udpin only: HOST:PORT of the vehicle, the one address listened and sent to. Empty: the source of the first
    # accepted (with signing: correctly signed) vehicle heartbeat, replaceable only after link_timeout_s of silence.
    udp_peer: ""
    signing:
      # MAVLink 2 signing: outgoing messages signed, unsigned / wrongly signed / replayed incoming ones rejected.
      enabled: false
      # Path of the 32-byte secret key (raw bytes or 64 hex characters). The key itself is never a parameter.
      key_file: ""
      link_id: 1
      # Persisted signing timestamps (replays across restarts are rejected); empty = key_file + ".state".
      # Keep it as private as the key. A corrupt file stops the bridge (exit 2); a missing one starts afresh.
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
