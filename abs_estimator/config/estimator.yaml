# Parameters of the estimator node (abs_estimator/estimator_node.py) with their defaults.
# Descriptions, units and ranges: the node's parameter descriptors and docs/design.md §4.
# The vehicle parameters carry the plant's names, so a shared '/**:' file can set both.
estimator:
  ros__parameters:
    # which estimator answers: observer (the report's, needs K_b, I, m), fusion (omega and the
    # accelerometer, needs only R, F_z/m and the tyre) or auto (the fusion on samples with
    # accelerometer data, else the observer)
    estimator: auto
    # imu publishers to wait for; > 0 also pairs each wheel_state with the imu of its stamp
    # (run_stack sets 1; 0: a stack without accelerometer), and the longest wait for one, s
    expected_imu_publishers: 0
    imu_wait_s: 0.5
    # matched speed_estimate subscribers to wait for as well (run_stack: controller + recorder)
    expected_speed_estimate_subscribers: 0
    # matched subscribers of the output topic to wait for before subscribing to the inputs
    # (1: the next node; run_stack.sh sets 2, the recorder being the second; 0: do not wait)
    expected_subscribers: 1
    # /diagnostics: sim time between two messages, s; its readers to wait for as well
    # (run_stack sets 1, the recorder)
    diagnostics_period_s: 0.1
    expected_diagnostics_subscribers: 0
    # wall time without input (after the first) that ends the node with exit 1, s
    # (run_stack sets 5; 0: never)
    input_timeout_s: 0.0
    # accelerometer fusion (estimator fusion / auto; docs/field_conditions.md)
    fusion:
      period_s: 0.001
      substeps: 2
      theta_min: 0.3
      theta_max: 12.0
      theta_initial: 12.0
      log_theta_initial_std: 1.5
      speed_initial_std_m_s: 0.01
      bias_initial_std_m_s2: 0.2
      bristle_initial_std_m: 0.0001
      bias_random_walk_m_s2_sqrt_s: 0.01
      log_theta_random_walk_sqrt_s: 0.2
      bristle_random_walk_m_sqrt_s: 0.0001
      model_error_std_m_s2: 0.3
      gate_sigma: 6.0
      acquisition_log_theta_std: 0.2
      speed_bias_innovation_max: 3.0
      consistency_time_constant_s: 0.02
      consistency_max: 9.0
      inconsistent_log_theta_random_walk_sqrt_s: 5.0
      gate_freeze_s: 0.1
      gate_speed_min_m_s: 3.0
      probe_slip_scale: 0.3
      probe_duration_s: 0.08
      probe_spacing_s: 0.4
      probe_speed_min_m_s: 5.0
      probe_relative_speed_std: 0.01
      probe_remaining_stop_min_s: 0.8
      valid_log_theta_std: 0.25
      valid_relative_speed_std: 0.03
      wheel_speed_min_rad_s: 1.0
      vehicle_speed_min_m_s: 2.0
      free_rolling_acceleration_m_s2: 0.5
      max_bridge_s: 0.5
      omega_limit_rad_s: 1000.0
      acceleration_limit_m_s2: 100.0
      # the wheel-speed sensor: teeth of its toothed wheel (0: omega measured at the sample)
      encoder_teeth: 48
      encoder_slope_window_s: 0.005
      encoder_extrapolation_max_s: 0.02
    # observer
    period_s: 0.001
    substeps: 10
    theta_min: 0.3
    theta_max: 12.0
    theta_initial: 12.0
    adaptation_gain: 900.0
    normalise_adaptation: true
    sensitivity_floor_rad_s2: 0.05
    momentum_injection: 0.0
    wheel_speed_injection_per_s: 50.0
    bristle_injection: 0.0
    alpha_scale: 0.0
    relative_speed_min_m_s: 0.4
    vehicle_speed_min_m_s: 1.0
    wheel_speed_min_rad_s: 1.0
    valid_excited_time_s: 0.2
    stale_time_s: 0.5
    residual_time_constant_s: 0.02
    residual_max_rad_s: 0.25
    max_bridge_s: 0.5
    omega_limit_rad_s: 1000.0
    pressure_limit_bar: 1000.0
    # vehicle model inside the observer (the pinned defaults of docs/design.md §2)
    mass_kg: 275.0
    wheel_radius_m: 0.25
    wheel_inertia_kg_m2: 12.891
    normal_force_n: 2695.0
    brake_gain_nm_per_bar: 25.0
    tire:
      sigma0_per_m: 181.54
      sigma1_s_per_m: 1.0
      sigma2_s_per_m: 0.0018
      mu_coulomb: 0.6
      mu_static: 1.55
      stribeck_speed_m_s: 12.5
      kappa_per_m: 5.76
