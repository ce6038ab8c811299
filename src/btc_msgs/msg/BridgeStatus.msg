# Status of the MAVLink bridge toward the flight controller / ESC board.
std_msgs/Header header
# True while the vehicle's HEARTBEAT arrived within the link timeout.
bool link_up
# True while the bridge forwards motor outputs (armed through the arm service).
bool armed
# True while the stale-command failsafe is sending the disarmed value.
bool failsafe
# Seconds since the last vehicle heartbeat (inf if none yet).
float64 heartbeat_age_s
# Counters: commands forwarded, commands rejected (NaN/inf/out of range/stale), incoming
# messages rejected by MAVLink 2 signing.
uint64 commands_sent
uint64 commands_rejected
uint64 signing_rejected
# Last normalized outputs sent, [-1, 1] or NaN (disarmed).
float32[4] last_output
# Human-readable reason of the last state change.
string reason
