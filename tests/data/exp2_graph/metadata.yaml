rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 7080000000
  files:
  - duration:
      nanoseconds: 7080000000
    message_count: 3449
    path: exp2.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 3449
  relative_file_paths:
  - exp2.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 711
    topic_metadata:
      name: /clock
      offered_qos_profiles: []
      serialization_format: cdr
      type: rosgraph_msgs/msg/Clock
      type_description_hash: 
        RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
  - message_count: 709
    topic_metadata:
      name: /btc/controller_state
      offered_qos_profiles: []
      serialization_format: cdr
      type: btc_msgs/msg/ControllerState
      type_description_hash: 
        RIHS01_b26ea2e5e39aa48e2ec8ca15b0f80f1da992c313ba4d3ab8bfdec06f6f1786d8
  - message_count: 711
    topic_metadata:
      name: /btc/odom
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 609
    topic_metadata:
      name: /btc/risk
      offered_qos_profiles: []
      serialization_format: cdr
      type: btc_msgs/msg/RiskEstimate
      type_description_hash: 
        RIHS01_90c7e5f7e021790c8c625b5d9017d61c415cf4deabdd00505415c7450d0a8b1b
  - message_count: 709
    topic_metadata:
      name: /btc/motor_cmd
      offered_qos_profiles: []
      serialization_format: cdr
      type: btc_msgs/msg/MotorCommands
      type_description_hash: 
        RIHS01_7b02d9a07bd5a3ca678889cbea2422aff75df8bea288e398dbd00d3bac63d9a4
  - message_count: 0
    topic_metadata:
      name: /btc/setpoint
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PoseStamped
      type_description_hash: 
        RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
  version: 9
