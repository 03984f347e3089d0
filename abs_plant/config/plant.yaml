# Defaults of the plant node (abs_plant/plant_node.py); every benchmark uses exactly these
# (docs/design.md §2). Units are in each parameter's descriptor and below.
plant:
  ros__parameters:
    # shipped scenario name (dry, wet, snow, ice, dry_to_ice, ice_to_dry; each also as <name>_field: the field vehicle) or path to a scenario .yaml file (its vehicle block overrides the vehicle parameters below)
    scenario: dry
    # control period T_s, s (an integer number of nanoseconds)
    period_s: 0.001
    # integration sub-steps per control period
    substeps: 10
    # the run ends at the first sample with v <= this, m/s
    stop_speed_m_s: 0.5
    # sim-time limit of a run, s
    time_limit_s: 60.0
    # lockstep (wait for the command of every sample) or free_running (step on a wall timer, holding the latest command)
    mode: lockstep
    # free-running mode: sim seconds per wall second
    real_time_factor: 1.0
    # lockstep: wall time to wait for the brake_command of a sample before re-sending it, s
    command_timeout_s: 1.5
    # lockstep: re-sends of a sample before the run ends with an error
    command_resends: 3
    # wall time to wait for the expected subscribers and publishers before the first step, s
    start_timeout_s: 30.0
    # matched wheel_state subscribers to wait for before the first step (estimator, mapping, controller; +1 with a recorder)
    expected_wheel_state_subscribers: 3
    # matched imu subscribers to wait for before the first step (run_stack: the estimator and the recorder)
    expected_imu_subscribers: 0
    # matched plant_state subscribers to wait for (the recorder subscribes plant_state last, so this also waits for the recorder)
    expected_plant_state_subscribers: 0
    # matched /clock subscribers to wait for
    expected_clock_subscribers: 0
    # matched run_status subscribers to wait for
    expected_run_status_subscribers: 0
    # matched brake_command publishers to wait for
    expected_command_publishers: 1
    # JSON file the plant writes at the end of a run: steps and stepping wall time, s (kept out of the bag, whose values hold no wall time); empty: none
    timing_file: ""
    # sim time between two /diagnostics messages, s
    diagnostics_period_s: 0.1
    # matched /diagnostics subscribers to wait for as well before the first step (run_stack: 1, the recorder)
    expected_diagnostics_subscribers: 0
    # quarter-vehicle mass m, kg
    mass_kg: 275.0
    # rolling radius R, m
    wheel_radius_m: 0.25
    # wheel moment of inertia I, kg*m^2 (the report's 12.891 is about ten times a real wheel)
    wheel_inertia_kg_m2: 12.891
    # normal force F_z on the wheel, N (= m*g with g = 9.8)
    normal_force_n: 2695.0
    # brake gain K_b, N*m per bar
    brake_gain_nm_per_bar: 25.0
    # wheel viscous damping delta_w, N*m*s
    wheel_viscous_damping_nms: 0.0
    # actuator pressure limit P_max, bar
    pressure_max_bar: 200.0
    # actuator pressure-rate limit U_max, bar/s
    pressure_rate_max_bar_s: 2000.0
    tire:
      # LuGre lumped stiffness sigma0, 1/m
      sigma0_per_m: 181.54
      # LuGre lumped damping sigma1, s/m
      sigma1_s_per_m: 1.0
      # LuGre viscous damping sigma2, s/m
      sigma2_s_per_m: 0.0018
      # normalised Coulomb friction mu_c
      mu_coulomb: 0.6
      # normalised static friction mu_s
      mu_static: 1.55
      # Stribeck relative velocity v_s, m/s
      stribeck_speed_m_s: 12.5
      # lumped load-distribution constant kappa, 1/m
      kappa_per_m: 5.76
      # contact patch length L, m (distributed model only)
      patch_length_m: 0.25
