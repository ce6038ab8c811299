# State of the BTC backend controller, published every tick (100 Hz).
std_msgs/Header header

# Mode constants.
uint8 NOMINAL=0    # MPC position loop + ADRC attitude loop, upright (eta = +1)
uint8 FLIP=1       # geometric flip controller carrying the vehicle through 180 degrees
uint8 INVERTED=2   # holding hover upside down on reversed thrust (eta = -1)
uint8 FAILSAFE=3   # odometry stale or invalid: rotors commanded to the safe value
uint8 DEGRADED=4   # risk stream stale: flight continues, rule-based flip trigger in use

# Attitude chart constants of the Hopf-fibration parametrisation.
uint8 CHART_N=0    # north chart, singular at c = -1
uint8 CHART_S=1    # south chart, singular at c = +1

# Current mode (one of the mode constants above).
uint8 mode
# Human-readable cause of the last mode transition (e.g. "risk 0.93 >= 0.80").
string mode_cause

# Thrust direction: +1 upright, -1 inverted (reversed rotors).
int8 eta
# Hopf chart in use by the flip controller (CHART_N or CHART_S).
uint8 chart

# ESO total-disturbance estimates (z3) of roll, pitch and yaw channels, rad/s^2.
# These are the d_x, d_y, d_z inputs of the risk frontend.
float64 disturbance_x
float64 disturbance_y
float64 disturbance_z

# Risk value used by the supervisor this tick (from /btc/risk, or the rule-based trigger when DEGRADED).
float32 risk
# True when the risk came from the rule-based trigger instead of the learned frontend.
bool risk_from_rule

# References: position (map, m), velocity (map, m/s), desired body z axis in map (unit),
# desired attitude (map <- base_link), desired body rates (base_link, rad/s).
geometry_msgs/Point position_ref_m
geometry_msgs/Vector3 velocity_ref_m_s
geometry_msgs/Vector3 z_body_desired
geometry_msgs/Quaternion attitude_ref
geometry_msgs/Vector3 body_rate_ref_rad_s

# Desired acceleration from the position loop (map, m/s^2) and signed collective thrust (N).
geometry_msgs/Vector3 accel_cmd_m_s2
float64 collective_thrust_n

# Timing of this tick, s: MPC solve and whole controller step.
float64 mpc_solve_time_s
float64 step_time_s
# False when the MPC solver failed this tick and the saturated PD fallback was used.
bool mpc_ok
