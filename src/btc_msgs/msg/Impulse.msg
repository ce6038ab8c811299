# An external impulse applied to the vehicle: a constant force over a time interval,
# acting at a point fixed in the body.
# Force in the world frame (map, ENU), N.
geometry_msgs/Vector3 force_world_n
# Application point in the body frame (base_link, FLU), relative to the centre of mass, m.
geometry_msgs/Point point_body_m
# Duration, s (> 0).
float64 duration_s
# Start time (sim time). Zero means "as soon as received".
builtin_interfaces/Time start
