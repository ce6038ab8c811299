# Off-board control mode
# PX4 v1.16.0, msg/OffboardControlMode.msg (not versioned: topic /fmu/in/offboard_control_mode)

uint64 timestamp		# time since system start (microseconds)

bool position
bool velocity
bool acceleration
bool attitude
bool body_rate
bool thrust_and_torque
bool direct_actuator
