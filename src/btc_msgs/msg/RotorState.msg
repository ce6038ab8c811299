# Measured (simulated) state of the four rotors, same order as MotorCommands.
std_msgs/Header header

# Actual signed rotor speed after motor lag and saturation, rad/s.
float64[4] rotor_speed_rad_s

# Last accepted signed rotor speed command, rad/s.
float64[4] commanded_rad_s

# Signed thrust along +z_body produced by each rotor, N.
float64[4] thrust_n

# Reaction torque about z_body of each rotor (drag torque plus rotor-inertia term), N m.
float64[4] reaction_torque_nm
