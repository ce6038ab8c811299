# Parameters of btc_evaluation (ROS 2 params-file layout, read by the command-line tools; each takes
# --config PATH to read another file of this layout). SI units; angles in rad.

# The impacts model (btc_dynamics_sim.impacts), one for generate_dataset and safety_sweep: the hit model
# (direction classes, application points), gusts and sensor noise.
impacts:
  ros__parameters:
    # Hit model: 2 = directions over the whole sphere, points out to the propeller tip; 1 = the three
    # classes below / oblique / lateral with points up to the rotor hub (old data sets and sweeps redraw
    # bit for bit with their seed and version 1).
    version: 2
    # Version 1 direction classes: 'below' within this cone about +z world; 'oblique' elevation range
    # (negative: from above); 'lateral' |elevation| at most this.
    below_cone_rad: 0.2
    oblique_elevation_rad: [-0.5, 1.2]
    lateral_elevation_max_rad: 0.15
    # Version 2 direction classes, by the elevation of the force in the map frame (force up = hit from
    # below), edges at |elevation| 15 and 60 deg: below [+60, +90], oblique_below [+15, +60], lateral
    # [-15, +15], oblique_above [-60, -15], above [-90, -60]; inside a class area-uniform over its band of
    # the sphere (sin(elevation) uniform), azimuth uniform.
    elevation_bands_rad: [0.2617993877991494, 1.0471975511965976]
    # Version 2 point classes: centre = within this radius of the centre of mass; arm = along an arm from
    # there to the hub; hub = at the rotor hub; tip = a propeller strike on the outer half of that rotor's
    # disc, at this fraction of the blade radius (prop_diameter_m / 2 of the vehicle; inside 0.3 of it is
    # the motor bell, the hub).
    centre_radius_m: 0.04
    tip_radius_fraction: [0.3, 1.0]
    # Height of an application point above/below the rotor plane (uniform in +-), m.
    point_z_max_m: 0.03
    # Gusts: Poisson arrivals over the flight, isotropic direction, a point on the airframe disc,
    # piecewise-constant force for a uniform duration.
    gust_rate_hz: 1.0
    gust_force_n: [0.3, 4.0]
    gust_duration_s: [0.05, 0.5]
    # Sensor noise: white Gaussian std on what the controller and frontend see (position, velocity,
    # attitude as a body rotation vector, body rates), per axis. The generator's position_noise_m etc.
    # are the spread of the initial state, not sensor noise.
    noise_position_m: 0.005
    noise_velocity_m_s: 0.02
    noise_attitude_rad: 0.005
    noise_rate_rad_s: 0.05

generate_dataset:
  ros__parameters:
    physics_rate_hz: 1000.0
    episode_duration_s: [6.0, 8.0]
    min_time_after_impulse_s: 2.5
    hover_altitude_m: [1.0, 3.0]
    position_noise_m: 0.05
    attitude_noise_rad: 0.03
    velocity_noise_m_s: 0.05
    rate_noise_rad_s: 0.05
    free_fraction: 0.25
    impulse_magnitude_n: [0.0, 80.0]
    impulse_duration_s: [0.02, 0.2]
    # Half of the impacts last the paper's 0.1 s (its Exp 1 / Exp 2), the rest are uniform in
    # impulse_duration_s: the paper's case is sampled densely, and the sweep still covers 20-200 ms.
    impulse_duration_mode_s: 0.1
    impulse_duration_mode_fraction: 0.5
    impulse_start_s: [1.5, 4.5]
    # Hits of the impacts section's version 2: weights of its direction classes below, oblique_below,
    # lateral, oblique_above, above (below, the paper's case, a quarter; from above as often as the other
    # classes) and of its point classes centre, arm, hub, tip (on a random arm).
    direction_weights_v2: [0.25, 0.2, 0.15, 0.2, 0.2]
    point_weights_v2: [0.15, 0.35, 0.25, 0.25]
    # Hits of version 1: weights of its direction classes below, oblique, lateral; share of points anywhere
    # on the airframe disc, the rest on a random arm at a fraction of the arm length uniform in arm_fraction.
    direction_weights: [0.6, 0.25, 0.15]
    off_arm_fraction: 0.3
    arm_fraction: [0.2, 1.0]
    # Impulse-free flights always have gusts (impacts section); impulse episodes with this probability.
    impulse_episode_gust_probability: 0.5
    # Sensor noise (impacts section) on what the controller and the frontend see, in this share of the episodes:
    # the rows are then the noisy estimate. Without it the frontend never saw noise in training and the paper
    # decision flipped 26 times in 0.5 h of impulse-free noisy flight.
    sensor_noise_probability: 0.5
    manoeuvre_probability_free: 0.6
    manoeuvre_probability_impulse: 0.2
    manoeuvre_interval_s: [1.0, 3.0]
    manoeuvre_step_xy_m: 1.0
    manoeuvre_step_z_m: 0.3
    manoeuvre_yaw_step_rad: 1.5

evaluate:
  ros__parameters:
    n_bins: 10
    timing_windows: 2000
    example_episodes: 6

# safety_sweep (btc_evaluation.sweep): Monte Carlo survival of BTC against the baselines. Defaults of
# the command-line tool; every list below is one axis of the factorial design (episodes = the product of
# their lengths x replicates), each controller flies every episode. SI units, angles in rad.
safety_sweep:
  ros__parameters:
    seed: 0
    controllers: [mpc_adrc_uni, se3_uni, mpc_adrc_signed, btc_learned, btc_decision, btc_oracle, btc_rule]
    # Impulse magnitude (N; 0 = no impulse: the control group), application point as a fraction of the
    # arm length along a random arm (0 = centre of mass, 1 = rotor hub, above 1 = a propeller strike on
    # the disc along the arm, up to 1 + blade radius / arm length = 1.22 at the tip; with the impacts
    # section's centre_radius_m the classes are centre 0, arm 0.33 and 0.67, hub 1, tip 1.1 and 1.2),
    # direction class of the impacts section's version, duration (s), start time (s) and hover altitude
    # (m). 8 x 6 x 5 x 2 x 1 x 3 = 1,440 episodes.
    magnitudes_n: [0.0, 20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 150.0]
    point_fractions: [0.0, 0.33, 0.67, 1.0, 1.1, 1.2]
    directions: [below, oblique_below, lateral, oblique_above, above]
    durations_s: [0.02, 0.2]
    start_times_s: [1.5]
    hover_altitudes_m: [1.0, 2.0, 3.0]
    replicates: 1
    # Flight after the impulse ends (s): long enough for a tumble from 3 m to reach the ground and for
    # a recovery to be held.
    time_after_impulse_s: 3.0
    # Gusts (on with --gusts) and sensor noise (on with --sensor-noise), as the impacts section models them.
    gusts: false
    sensor_noise: false
    # Plant: a 3D ESC holds a rotor whose speed crosses zero at zero this long (s) before it spins the other
    # way (btc_dynamics_sim plant_model.reversal_dead_time_s). 0: the ideal reversal of the paper.
    reversal_dead_time_s: 0.0
    # Counterfactual truth (btc_evaluation.counterfactual): each episode's BTC flight held NOMINAL is the
    # no-flip reference; where it does not survive, flips are tried at the impulse start and every
    # oracle_stride_ticks ticks (10 ms each) after it, up to oracle_scan_s later, stopping at the first
    # that survives: the oracle's flip tick (btc_oracle flips there) and the best-choice bound.
    oracle_stride_ticks: 1
    oracle_scan_s: 1.0
    # Survived = no crash, no ground contact, and under control for the last control_hold_s: within
    # control_tilt_rad of upright or inverted (above the controllers' 0.6 rad tilt limit: flying back is
    # fine), tilt rate |(w_x, w_y)| below control_rate_rad_s (a tumble turns at 10-50 rad/s; a wobble or
    # a heading slew is not a loss) and speed below control_speed_m_s (flying back is fine; still being
    # flung by the hit or falling is not).
    control_tilt_rad: 0.7
    control_rate_rad_s: 4.0
    control_speed_m_s: 5.0
    control_hold_s: 0.5
    # Recovered = also back at the setpoint: within recovery_position_m and slower than recovery_speed_m_s
    # for the last control_hold_s; recovery time = impulse start -> the start of that final hover.
    recovery_position_m: 0.3
    recovery_speed_m_s: 0.5
    physics_rate_hz: 1000.0
    # Empty: the shipped frontend model (btc_frontend models/gru_attention.pt).
    model_path: ""
    # Empty: the shipped 2-output decision model of btc_decision (btc_frontend models/gru_decision.pt).
    decision_model_path: ""
    controller_config: ""
