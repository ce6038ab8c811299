# Four signed motor commands for a quadrotor with reversible (3D) ESCs.
# Rotor order and spin directions follow the X layout of btc_dynamics_sim config:
# rotor i sits at 45 + 90*i degrees from +x_body (FLU), spin direction s_i alternates.
# Positive speed/thrust = normal rotation, thrust along +z_body; negative = reversed rotation.

# Stamp: the time of the odometry sample this command was computed from (sim time under use_sim_time).
# The simulator uses it in lockstep mode to match a command to the state it answers.
std_msgs/Header header

# Signed rotor speed commands, rad/s, in [-omega_max, omega_max].
float64[4] rotor_speed_rad_s

# Signed thrust each rotor is commanded to produce, N (negative = along -z_body, reversed rotor).
float64[4] thrust_n

# Normalized signed command in [-1, 1] with PX4 ActuatorMotors semantics:
# -1 full reverse, 0 stopped, +1 full forward; NaN means disarmed / motor off.
float32[4] normalized

# Controller mode that produced the command (ControllerState mode constants).
uint8 mode
