# Parameters of btc_controller (ROS 2 params-file format; pass with --ros-args --params-file).
# The vehicle model (mass, inertia, rotor geometry, kf/km, limits) is NOT repeated here: it is btc_common's
# config/vehicle.yaml, declared by the node as vehicle.* parameters (one shared source).
# SI units throughout; per-axis triples are (roll, pitch, yaw) for attitude and (x, y, z) for position.
controller_node:
  ros__parameters:
    # The ROS shell: how ticks are triggered and synchronised (the control law is below).
    node:
      # Lockstep graphs: the tick answering odometry t_k waits for the risk stamped t_k-1 (deterministic).
      sync_risk: false
      risk_sync_timeout_s: 0.5
      risk_sync_max_misses: 3
      # The risk node publishes once its 1-s window is full.
      risk_expected_after_s: 1.0
      best_effort: false
      frame_world: map
      frame_body: base_link
      # Stamp policy (btc_common.stamp_policy) for odom, risk and setpoint: a sample stamped more than this
      # ahead of the node clock is rejected. Measured skew stamp - node clock at arrival in this node:
      # +10 ms lockstep and real time (/clock and odometry of a tick arrive in either order), up to +50 ms
      # in real time on a heavily loaded machine (rclpy's best-effort /clock lags): twice that.
      future_tolerance_s: 0.1
      # Second watchdog on the steady clock: no odometry arrival for this long (and no tick published by the
      # node-clock watchdog) -> FAILSAFE published at the control rate, stamped with the (stopped) node clock.
      # This is what catches a killed sim under use_sim_time: /clock stops too, so the node-clock watchdog
      # (odom_timeout_s) never runs. While /clock runs, or under system time, that one acts first (50 ms).
      # With /clock stopped the simulated world is frozen as well, so this is no flight deadline but the
      # time after which the fault is published: 2 s = the lockstep sim's own lockstep_timeout_s, the
      # longest a healthy lockstep graph (or a bag replay's linger) may be silent.
      steady_odom_timeout_s: 2.0
      # Geofence of setpoints (map, m): outside the box they are rejected with the reason (z min = lowest
      # allowed hover altitude).
      setpoint_box_min_m: [-100.0, -100.0, 0.3]
      setpoint_box_max_m: [100.0, 100.0, 50.0]
    rate_hz: 100.0

    adrc:
      # What the ESO measures. angle: Han's third-order ESO on the Euler angle alone, as in the paper;
      # angle_and_rate: the gyro's (Euler) rate corrects z2 and z3, the angle z1 (adrc.eso_step_rate_aided).
      # On the angle alone the 60 rad/s observer differentiates the attitude noise twice: with the sweep's
      # sensor noise its disturbance estimate is 14.6 rad/s^2 rms in hover and the rotors swing +-400 rad/s.
      eso_measurement: angle_and_rate
      # Linear ESO by default (gains by bandwidth); true: Han's fal-based nonlinear ESO.
      eso_nonlinear: false
      # Observer bandwidth w_o per channel: beta1 = 3 w_o, beta2 = 3 w_o^2, beta3 = w_o^3.
      observer_bandwidth_rad_s: [60.0, 60.0, 30.0]
      # fal exponents of the z2 and z3 corrections of the nonlinear ESO (Han: 0.5, 0.25) and its linear zone.
      eso_fal_alpha: [0.5, 0.25]
      eso_fal_delta: 0.05
      # Feed the ESO the commanded moments passed through the motor-lag model (true) or as commanded.
      eso_motor_lag_model: true
      # Tracking differentiator: fhan speed factor r (rad/s^2) per channel; filter factor h0 = factor * dt.
      td_speed: [400.0, 400.0, 10.0]
      td_filter_factor: 2.0
      # NLSEF u0 = beta4 fal(e1, a1, delta) + beta5 fal(e2, a2, delta); 0 < a1 < 1 < a2. Kept near 1:
      # inside |e| < delta fal scales the gains by delta^(a-1), and Han's 0.75 / 1.5 (2.1x stiffness,
      # 0.22x damping) makes the roll loop limit-cycle on this airframe (measured in closed loop).
      nlsef_gain_p: [150.0, 150.0, 25.0]
      nlsef_gain_d: [20.0, 20.0, 8.0]
      nlsef_alpha: [0.9, 1.1]
      nlsef_delta: 0.05

    mpc:
      dt_s: 0.05
      horizon_steps: 12
      max_iterations: 100
      weight_position: [10.0, 10.0, 15.0]
      weight_velocity: [2.0, 2.0, 2.0]
      weight_accel: [0.5, 0.5, 0.5]
      # |Ux|, |Uy| <= g tan(tilt_max); the thrust map also caps the combined tilt at tilt_max.
      tilt_max_rad: 0.6
      # Uz in [f_min g - g, f_max (4 F_max / m) - g]: collective thrust bounds as fractions.
      thrust_min_fraction_of_hover: 0.3
      thrust_max_fraction_of_max: 0.7
      # Thrust cone in the QP: |(Ux, Uy)| <= (Uz + g) tan(tilt_max) (an inscribed octagon), the horizontal
      # acceleration a tilt-limited thrust vector gives at the planned collective (without it, a plan braking a
      # climb at minimum thrust, Uz + g = 2.9 m/s^2, counts on up to 6.7 m/s^2 sideways that the thrust map cuts
      # to 2). Off: on the first 400 episodes of the default sweep (with attitude_from_acting_thrust, before the
      # attitude recovery and the raise limit existed) it traded altitude for horizontal braking after big
      # lateral hits (3 m climbs) and mpc_adrc_uni survived 90.5 % with it against 93.2 % without.
      thrust_tilt_coupling: false
      velocity_max_m_s: [2.0, 2.0, 1.5]
      # The plan's position error is capped (horizontal norm at [0], z at [2]): far from the setpoint after a hit
      # the plan tracks a reference this far ahead, and flies back at 1.2 x the cap drag-free (1.45 m/s: the ratio
      # K_p / K_v of the weights' discrete LQR gains, test_mpc; 1.25 m/s on the plant with its drag), a smooth
      # velocity loop below velocity_max. Uncapped, the hard velocity
      # bound at v_1 is the velocity loop: gain 1/dt_s = 20 1/s, which the attitude lag turned into a 3 Hz roll
      # oscillation of 4-5 rad/s flying back at v_max after a 150 N hit (U swinging +6.7 / -3 m/s^2).
      position_error_max_m: [1.2, 1.2, 0.8]
      # A solution is accepted when its KKT residual and bound violation are below this.
      kkt_tolerance: 1.0e-5
      # Saturated PD used for a tick when the solver fails: U = clip(-kp e_p - kd v).
      fallback_kp: [4.0, 4.0, 6.0]
      fallback_kd: [3.0, 3.0, 4.0]
      delay_compensation_s: 0.05

    flip:
      # Algorithm 1: a_des = -Kp e_p - Kv e_v + g e3; M = -K_R e_R - K_w e_w + w x I w.
      kp: [4.0, 4.0, 8.0]
      kv: [3.0, 3.0, 5.0]
      k_r: [4.0, 4.0, 1.5]
      k_w: [0.35, 0.35, 0.25]
      position_error_max_m: 2.0
      # a_des_z >= accel_z_min (m/s^2) and tilt(a_des) <= tilt_max: z_bd stays on the eta hemisphere
      # (braking a climb is left to gravity rather than turning the vehicle back mid-flip).
      accel_z_min_m_s2: 3.0
      tilt_max_rad: 0.6
      # Hopf chart hysteresis: N -> S when c < -chart_switch_c, S -> N when c > +chart_switch_c.
      chart_switch_c: 0.6
      # Heading slew while INVERTED (toward the setpoint yaw), rad/s.
      heading_rate_max_rad_s: 1.0
      # |e_R| floor beyond a 90 deg error: e_R = sin(angle) axis vanishes at 180 deg, so without it a
      # flip commanded from rest would never start.
      min_attitude_error: 0.5
      # NOMINAL attitude recovery (eta = +1, NOMINAL's rotor range): beyond the enter tilt this law rights the
      # vehicle instead of the Euler-angle ADRC, whose angles jump past 90 deg and whose unwrapped error asks to
      # unwind whole turns after a tumble; MPC + ADRC restart bumplessly below the exit tilt. pi: never.
      nominal_recovery_enter_tilt_rad: 1.4
      nominal_recovery_exit_tilt_rad: 0.52

    allocation:
      # NOMINAL per-rotor thrust range [f_min_nominal_n, F_max]; FLIP/INVERTED use [-eta_rev F_max, F_max].
      f_min_nominal_n: 0.0
      # Recovery thrust on reversible rotors: NOMINAL uses [-eta_rev F_max, F_max] where the forward range cannot
      # deliver the roll/pitch moment and the collective (a rotor reverses instead of the collective rising to
      # make room); yaw alone never reverses a rotor. mpc_adrc_signed sets it true. Off by default (BTC's NOMINAL is
      # then the forward-only MPC + ADRC): on the first 360 episodes of the default sweep with gusts and noise,
      # after the rate-aided ESO and the capped plan error, forward-only survived 98.6 %, with it 97.2 %: it lost 5
      # episodes forward-only survives (oblique / lateral 60-150 N at 1-2 m: a reversed rotor's moment costs
      # collective, touchdowns at 4-12 m/s) and won none; at a 100 ms ESC reversal dead time it crashed 58 %.
      nominal_allows_reversal: false
      raise_free_tilt_rad: 0.7
      sign_iterations: 3

    supervisor:
      # false: never flip (the frontend's dataset and the unidirectional baselines).
      flip_enabled: true
      # Flip decision (btc_controller/flip_decision.py). paper: the learned risk (P(roll-over) of a
      # 1-output model) >= risk_enter flips, re-armed below risk_rearm. advantage (a 2-output model): flip
      # when P(LOC | no flip) - P(LOC | flip now) >= flip_margin and P(LOC | no flip) >= advantage_risk_floor
      # on every fresh risk sample for decision_hold_s (0: one sample; a one-tick spike never flips), while
      # armed (the same re-arm below risk_rearm). While INVERTED both modes flip back on the paper rule
      # (on P(LOC | no flip)). A risk stream without P(LOC | flip now) in advantage mode: paper rule,
      # with the cause saying so. flip_margin, advantage_risk_floor and decision_hold_s: chosen for the
      # shipped 2-output model (btc_frontend models/gru_decision.pt) on the validation episodes of its data
      # set by choose_decision_threshold (most survived under a 2 % false-flip budget, ties to the most
      # conservative rule; docs/results/decision_threshold_val.json): no candidate beat never flipping there.
      # The graph flies `paper` with the 1-output model by default; advantage needs the risk node's
      # model_path set to models/gru_decision.pt.
      decision: paper
      flip_margin: 0.6
      decision_hold_s: 0.05
      advantage_risk_floor: 0.8
      risk_enter: 0.8
      risk_rearm: 0.3
      # An explicit command_flip needs the risk below risk_rearm for this long.
      risk_low_hold_s: 1.0
      # No odometry for > odom_timeout_s: FAILSAFE. Measured from the arrival of the last accepted sample
      # on the node clock (btc_common.stamp_policy), not from its stamp: 50 ms is five periods, so four
      # consecutive missed samples (or a 40 ms scheduling stall) are ridden through and the fifth is the
      # fault (confirmed after the odometry already queued in the node has been taken: a starved node may
      # see /clock first); a sample already older than this on arrival is rejected. See
      # node.steady_odom_timeout_s for the watchdog that works when /clock stops.
      odom_timeout_s: 0.05
      # No fresh risk for > risk_timeout_s: DEGRADED (rule-based trigger); back to NOMINAL only after fresh
      # risk has been back for risk_restore_hold_s (while holding, the trigger is max(learned, rule)).
      risk_timeout_s: 0.1
      risk_restore_hold_s: 0.5
      quaternion_norm_tolerance: 0.01
      # FLIP ends when |z_b - z_bd| and |e_w| stay below these for settle_hold_s.
      settle_z_error: 0.1
      settle_rate_error_rad_s: 1.5
      settle_hold_s: 0.1
      # Rule-based trigger while the risk stream is stale: tilt (from the eta hover attitude) above
      # rule_tilt_rad, or |dz_b/dt| above rule_tilt_rate_rad_s with tilt above rule_tilt_rate_min_tilt_rad.
      rule_tilt_rad: 1.2
      rule_tilt_rate_rad_s: 8.0
      rule_tilt_rate_min_tilt_rad: 0.35
      # FAILSAFE: every rotor at this fraction of hover thrust, signed by eta, for failsafe_descent_s; then 0.
      failsafe_thrust_fraction_of_hover: 0.8
      failsafe_descent_s: 3.0
      # Fresh valid odometry for this long ends FAILSAFE (only during the descent phase).
      failsafe_recover_hold_s: 0.1

# The geometric SE(3) baseline (Lee, Leok, McClamroch 2010) with forward-only rotors: what the safety
# sweep compares BTC against (btc_controller.geometric_se3; no node runs it by default).
geometric_se3:
  ros__parameters:
    rate_hz: 100.0
    # F_d = -k_x e_x - k_v e_v + m g e3; M = -k_R e_R - k_W e_W + W x J W - J (...). Attitude: Lee et al.'s
    # gains scaled by inertia (theirs: k_R = 8.81, k_W = 2.54 for J_xx = 0.082) except yaw, whose k_R / J_zz
    # saturates this airframe's small yaw authority (z sags 0.8 m in a 1 rad turn). Position: k_x/m = 8,
    # k_v/m = 4 (theirs 16 and 5.6 leave the position loop too close to the attitude loop here: a 10 N hit
    # tilted 34 deg instead of 9); 1 m steps settle (2 %) in 2.1 s (x, no overshoot) and 1.3 s (z, 1.5 %).
    k_x: [11.2, 11.2, 11.2]
    k_v: [5.6, 5.6, 5.6]
    k_r: [2.26, 2.35, 1.5]
    k_w: [0.65, 0.68, 0.3]
    # |e_x| cap (m) and the hemisphere guard on F_d: F_d,z >= fraction m g and tilt(F_d) <= tilt_max.
    position_error_max_m: 2.0
    thrust_z_min_fraction_of_weight: 0.3
    tilt_max_rad: 0.6
    # W_d from b3d' (F_d' from the model acceleration of the commanded thrust); W_d' = 0.
    use_rate_feedforward: true

# The ROS shell of controller_node (btc_common.node_common.run_node), not the core's parameters: a section of its
# own, which ROS applies to controller_node in any namespace (/**/controller_node) and the core's loaders do not read.
/**/controller_node:
  ros__parameters:
    # rclpy executor the node's process spins: events = rclpy.experimental.EventsExecutor (a spin_once loop),
    # single = SingleThreadedExecutor. events: the lockstep graph runs faster, real-time latency as low
    # (bench/bench_graph.py; docs/running.md, "Executors and the one-process graph").
    # ros2 run ... --ros-args -p executor:=single; launch_graph --executor single (every node of the graph).
    executor: events
