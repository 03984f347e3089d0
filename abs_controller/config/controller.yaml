# Parameters of the slip controller node (both variants), with the defaults the node
# declares; tests/test_controller_node.py checks that they stay equal. Units and ranges:
# abs_controller/README.md (Parameters). Use: --ros-args --params-file <this file>.
controller:
  ros__parameters:
    controller_type: dafc
    lockstep: true
    reference_wait_s: 1.0
    reference_max_age_s: 0.02
    speed_source: auto          # auto | measured | estimated (auto: the measured vehicle_speed when finite, else the speed_estimate of the stamp)
    expected_speed_estimate_publishers: 0   # speed_estimate publishers (run_stack: 1 with an estimator); 0 = speed_estimate not read, nothing waits for it
    extrapolate_held_wheel_speed: true   # omega extrapolated downwards while a held wheel-speed signal (toothed wheel) waits for its next edge
    held_wheel_speed_slope_window_s: 0.005   # its slope: between two omega updates at least this far apart
    held_wheel_speed_noise_sigmas: 4.0   # a noisy held omega: within this many noise std (estimated from the signal) of the hold
    held_wheel_speed_extrapolation_max_s: 0.02   # longest extrapolation from an omega update
    encoder_teeth: 48   # teeth of the wheel-speed sensor's toothed wheel (a noisy hold lasts at most 1.5 intervals); 0: not known, exact repeats only
    noisy_wheel_speed_loss_per_tooth_max: 2.0   # noisy toothed wheel: the DAFC's slip reference lowered so the brake torque alone takes at most this many wheel speeds off per tooth interval; 0: off
    fallback_slip_ratio: 0.08
    min_control_speed_m_s: 1.0
    max_step_s: 0.05
    max_vehicle_speed_m_s: 150.0
    wheel_radius_m: 0.25
    brake_gain_nm_per_bar: 25.0
    wheel_inertia_kg_m2: 12.891
    wheel_inertia_min_kg_m2: 0.3     # DAFC: bounds of what it identifies (R*K_b/I); wheel_inertia_kg_m2 and brake_gain_nm_per_bar are its starting point
    wheel_inertia_max_kg_m2: 50.0
    brake_gain_min_nm_per_bar: 5.0
    brake_gain_max_nm_per_bar: 80.0
    brake_lag_max_s: 0.04            # DAFC: largest brake lag / delay it identifies (and assumes in its safe fallback schedule)
    brake_delay_max_s: 0.008
    pressure_rate_max_bar_s: 2000.0
    pressure_max_bar: 200.0
    diagnostics_period_s: 0.1
    expected_subscribers: 1     # brake_command readers to wait for before subscribing to the inputs (run_stack: 2)
    expected_diagnostics_subscribers: 0   # /diagnostics readers to wait for as well (run_stack: 1, the recorder)
    input_timeout_s: 0.0        # wall time without input (after the first) that ends the node with exit 1; run_stack: 5; 0 = never
    autostart: true             # lifecycle_controller_node only (ignored by controller_node)
    dafc:
      slip_error_gain_per_s2: 3600.0
      slip_rate_error_gain_per_s: 120.0
      observer_gain_1_per_s: 360.0
      observer_gain_2_per_s2: 32400.0
      slip_error_centres: [-0.1, -0.075, -0.05, -0.025, 0.0, 0.025, 0.05, 0.075, 0.1]
      slip_rate_error_centres: [-2.0, -1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0]
      membership_width_ratio: 0.7
      adaptation_rate_per_s3: 10000000.0
      adaptation_bound_ratio: 1.5
      supervisory_gain_per_s2: 5.0
      boundary_layer: 0.0001
    bang_bang:
      hysteresis_slip: 0.002
    pid:
      proportional_per_s2: 3600.0
      integral_per_s3: 14400.0
      derivative_per_s: 120.0
      derivative_filter_s: 0.0025
