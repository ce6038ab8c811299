# An airframe variant for the safety sweep (safety_sweep --vehicle-config): btc_common's vehicle.yaml with the
# mass 1.4 -> 1.8 kg (+29 %: a payload) and the inertia x 1.4, all else the same. T_max / (m g) falls from 3.31 to 2.57.
/**:
  ros__parameters:
    vehicle:
      mass_kg: 1.8
      inertia_diag_kg_m2: [0.02954, 0.03066, 0.05124]
      arm_length_m: 0.225
      rotor_angles_deg: [45.0, 135.0, 225.0, 315.0]
      spin_directions: [1, -1, 1, -1]
      # Table II's kf / km, swapped and scaled (docs/design.md, "Deviations from the paper", 9).
      kf_n_s2_rad2: 1.1366e-5
      km_nm_s2_rad2: 3.5611e-7
      eta_rev: 0.85
      km_rev_ratio: 0.85
      rotor_inertia_kg_m2: 1.287e-4
      motor_time_constant_s: 0.03
      omega_max_rad_s: 1000.0
      esc_dead_band_rad_s: 0.0
      prop_diameter_m: 0.1
      drag_linear_n_s_m: [0.62, 0.65, 0.7]
      drag_angular_nm_s_rad: [0.048, 0.05, 0.045]
      gravity_m_s2: 9.81
