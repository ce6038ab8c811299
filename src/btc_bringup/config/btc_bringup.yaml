# Parameters of btc_bringup's recorder and replay (ROS 2 params-file format; btc_bringup/params.py).
# Topic names are relative to the node's namespace (odom is /btc/odom in the default graph).
recorder:
  ros__parameters:
    output_dir: ""
    topics:
      - /clock
      - odom
      - rotor_state
      - ext_wrench
      - markers
      - sim_status
      - motor_cmd
      - controller_state
      - risk
      - setpoint
      - impulse

replay:
  ros__parameters:
    bag: ""
    topics: [/clock, odom, setpoint]
    mode: lockstep
    rate: 1.0
    step_topic: odom
    gate_topic: motor_cmd
    gate_type: btc_msgs/msg/MotorCommands
    gate_timeout_s: 2.0
    wait_for_subscribers: [odom]
    min_subscribers: 1
    start_delay_s: 0.5
    linger_s: 0.5
    clock_pacing_s: 0.003
